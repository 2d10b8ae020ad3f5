"""The fixed-rate loop (docs/design.md §3): one activation sequence, one row per tick.

Ticks have absolute deadlines t0 + s·T on the injected clock, s the grid slot (tick k
normally sits in slot k). A late tick is recorded and the grid is kept: a tick whose
work runs past the next deadline is flagged as an overrun, and the next tick takes
the next free slot instead of running at once (no bunching to catch up). The loop writes each
row into a preallocated array and hands its index to a `RowSink` (the journal writer's
queue, or the loop process's progress reports); it never touches ZeroMQ or the disk.
A stop request ends the wait for the next deadline at once. Whatever happens — the
sequence ends, an abort, a fault, an exception — the outputs go back to idle tension.
"""

from __future__ import annotations

import gc
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pi_controller.clock import Clock, StopFlag
from pi_controller.errors import RigError, RigFault
from pi_controller.feedback import Controller
from pi_controller.rig import Rig, Sample
from pi_controller.run_plan import RunPlan
from pi_controller.safety import SafetyGuard
from protocol.columns import (
    APPLIED,
    DUTY,
    ENERGY,
    FEEDBACK_COLUMNS,
    FLAG_CLAMPED,
    FLAG_FAULT,
    FLAG_LATE,
    FLAG_OVERCURRENT,
    FLAG_OVERRUN,
    POWER,
    REQUESTED,
    ROW_STRUCT,
)

log = logging.getLogger("g2p.loop")

#: Sentinel put on the row queue when the loop has finished.
DONE = -1
#: The feedback columns of a row of an open-loop run (protocol.columns.FEEDBACK_COLUMNS).
OPEN_LOOP = (math.nan,) * len(FEEDBACK_COLUMNS)


class RowSink(Protocol):
    """Where the loop reports each finished row index (and DONE last): a queue."""

    def put(self, item: int) -> None: ...


@dataclass
class LoopResult:
    """How the loop ended. `state` is complete, aborted or faulted."""

    state: str
    n_rows: int  #: rows the loop logged
    fault_code: str | None = None
    message: str | None = None
    started_ns: int = 0
    timing: dict[str, float] = field(default_factory=dict)


def run_loop(
    rig: Rig,
    clock: Clock,
    plan: RunPlan,
    rows: np.ndarray,
    row_queue: RowSink,
    stop: StopFlag,
    guard: SafetyGuard,
) -> LoopResult:
    """Execute `plan` on `rig`, filling `rows` (a C-contiguous ROW_DTYPE array, len ≥ N)
    and queueing each finished index.

    `stop` aborts between ticks (its wait is the wait for the next deadline). Returns
    after idling the outputs; puts DONE last.
    """
    n = len(plan.applied)
    period_ns = 1e9 / plan.rate_hz
    late_ns = plan.late_tolerance_ms * 1e6
    done = slot = 0
    state, fault_code, message = "complete", None, None
    t0 = clock.now_ns()
    try:
        if plan.settle_ticks:
            # Hold idle tension without reading: the rig's tick count (fault and
            # perturbation ticks) starts at the first sequence tick. Waits tick by tick,
            # so an abort or e-stop ends the settle at once.
            rig.idle(plan.idle_tension)
            for k in range(1, plan.settle_ticks + 1):
                if stop.is_set() or clock.sleep_until(t0 + round(k * period_ns), stop):
                    break
            t0 += round(plan.settle_ticks * period_ns)
        requested, applied = plan.requested.tolist(), plan.applied.tolist()
        clamped = plan.clamped.tolist()
        control = (None if plan.feedback is None else
                   Controller(plan.feedback, plan.rate_hz, (plan.idle_tension, plan.activation_max)))
        # The per-tick path binds its calls to locals: every attribute lookup saved here is
        # saved 78 times a second, and on the virtual clock the loop's own work is what
        # separates the stack's speed from the physics' (bench/bench_stack.py).
        now_ns, sleep_until = clock.now_ns, clock.sleep_until
        read, drive, check, put = rig.read, rig.drive, guard.check, row_queue.put
        pack, row_bytes, size = ROW_STRUCT.pack_into, rows.data.cast("B"), ROW_STRUCT.size
        deadline = t0
        for k in range(n):
            if sleep_until(deadline, stop):  # True once a stop is requested
                state, message = "aborted", "aborted on request"
                break
            start = now_ns()
            sample = read()
            try:
                check(sample, k)
                if control is None:
                    req, fed, was_clamped = requested[k], OPEN_LOOP, clamped[k]
                    duty = drive(plan.applied[k]).tolist()
                else:
                    act, was_clamped = control.tick(k, sample.hip_deg, sample.knee_deg)
                    req, fed = control.request, control.columns
                    duty = drive(act).tolist()
            except RigFault as exc:
                # The reading that ended the run is part of its record: log it, flagged,
                # with the idle tension the outputs go to next and no duty written.
                if control is None:
                    req, fed, was_clamped = requested[k], OPEN_LOOP, clamped[k]
                elif control.at == k:  # the controller's own fault: what it computed
                    req, fed, was_clamped = control.request, control.columns, False
                else:  # the guard's, before the controller ran
                    req, fed, was_clamped = [math.nan] * 3, OPEN_LOOP, False
                fault_row(rows[k], k, plan, sample, (start - t0) / 1e9,
                          (now_ns() - t0) / 1e9, (start - deadline) / 1e6, exc.code,
                          req, fed, was_clamped)
                done, slot = k + 1, slot + 1
                put(k)
                raise
            end = now_ns()
            lateness = start - deadline
            flags = sample.flags
            if was_clamped:
                flags |= FLAG_CLAMPED
            if lateness > late_ns:
                flags |= FLAG_LATE
            slot += 1
            deadline = t0 + round(slot * period_ns)
            if end > deadline:
                # The work ran past the next deadline: the next tick takes the next free
                # slot of the grid (skipping the missed ones) instead of bunching.
                flags |= FLAG_OVERRUN
                slot = math.ceil((end - t0) / period_ns)
                deadline = t0 + round(slot * period_ns)
            # The whole record in one call, in protocol.columns.LOG_COLUMNS order (a
            # field-by-field fill costs ~10× more per tick; the duty as a list, not an
            # array, halves the cost of unpacking it). A feedback run's applied
            # activations are the duties' source, not the plan's.
            pack(row_bytes, k * size, k, (start - t0) / 1e9, (end - t0) / 1e9, *req,
                 *(applied[k] if control is None else act.tolist()), *duty, sample.hip_deg,
                 sample.knee_deg, sample.treadmill_mm, *sample.power_w, *sample.energy_j,
                 lateness / 1e6, flags, *fed)
            done = k + 1
            put(k)
    except RigFault as exc:
        state, fault_code, message = "faulted", exc.code, str(exc)
    except RigError as exc:
        state, fault_code, message = "faulted", "rig_error", f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # the outputs must go idle whatever broke
        state, fault_code, message = "faulted", "internal", f"{type(exc).__name__}: {exc}"
        log.exception("loop crashed in run %s", plan.run_id)
    finally:
        try:
            rig.idle(plan.idle_tension)
        except Exception as exc:  # idling failed: outputs off is the only safe state left
            state, fault_code = "faulted", "idle_failed"
            message = f"could not idle the outputs ({type(exc).__name__}: {exc}); set them off"
            log.exception("run %s: idle failed, setting outputs off", plan.run_id)
            try:
                rig.off()
            except Exception:
                log.exception("run %s: setting the outputs off failed too", plan.run_id)
        row_queue.put(DONE)
    timing = timing_stats(rows[:done], plan.rate_hz)
    if done:
        timing["skipped_slots"] = slot - done
    return LoopResult(state, done, fault_code, message, t0, timing)


def fault_row(row: np.void, k: int, plan: RunPlan, sample: Sample, t_start_s: float,
              t_end_s: float, lateness_ms: float, code: str, requested: Sequence[float],
              feedback: Sequence[float], was_clamped: bool) -> None:
    """Fill the log row of tick `k`, whose reading raised fault `code`: the sample as read,
    `requested` and the `feedback` columns as the tick had them, `act_*` the idle
    tension, `duty_*` NaN (the loop wrote none), FLAG_FAULT set (and FLAG_OVERCURRENT for
    an over-current)."""
    flags = sample.flags | FLAG_FAULT
    if code == "overcurrent":
        flags |= FLAG_OVERCURRENT
    if was_clamped:
        flags |= FLAG_CLAMPED
    row["tick"] = k
    row["t_start_s"] = t_start_s
    row["t_end_s"] = t_end_s
    for m in range(3):
        row[REQUESTED[m]] = requested[m]
        row[APPLIED[m]] = plan.idle_tension
        row[DUTY[m]] = math.nan
        row[POWER[m]] = sample.power_w[m]
        row[ENERGY[m]] = sample.energy_j[m]
    row["hip_deg"] = sample.hip_deg
    row["knee_deg"] = sample.knee_deg
    row["treadmill_mm"] = sample.treadmill_mm
    row["lateness_ms"] = lateness_ms
    row["flags"] = flags
    for name, value in zip(FEEDBACK_COLUMNS, feedback, strict=True):
        row[name] = value


def timing_stats(rows: np.ndarray, rate_hz: float) -> dict[str, float]:
    """Achieved rate, period jitter and lateness percentiles of a run's rows (ms, Hz)."""
    if len(rows) == 0:
        return {}
    late = rows["lateness_ms"]
    stats = {
        "lateness_p50_ms": float(np.percentile(late, 50)),
        "lateness_p99_ms": float(np.percentile(late, 99)),
        "lateness_max_ms": float(late.max()),
        "late_ticks": int(np.count_nonzero(rows["flags"] & FLAG_LATE)),
        "overruns": int(np.count_nonzero(rows["flags"] & FLAG_OVERRUN)),
        "target_rate_hz": rate_hz,
    }
    if len(rows) > 1:
        periods = np.diff(rows["t_start_s"]) * 1e3
        stats["period_mean_ms"] = float(periods.mean())
        stats["period_std_ms"] = float(periods.std())
        stats["achieved_rate_hz"] = float(1e3 / periods.mean())
    return stats


def apply_realtime(enable: bool, cpu: int | None = None, priority: int = 50) -> list[str]:
    """Best-effort real-time settings for the calling thread; returns what happened, one
    line per setting ("applied ..." or "refused ...") for the daemon's log."""
    report: list[str] = []
    if not enable:
        return ["real-time settings disabled by config"]
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        report.append(f"applied SCHED_FIFO priority {priority}")
    except (OSError, AttributeError) as exc:
        report.append(f"refused SCHED_FIFO: {exc}")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            report.append(f"applied CPU affinity {cpu}")
        except (OSError, AttributeError) as exc:
            report.append(f"refused CPU affinity {cpu}: {exc}")
    return report


class GcPaused:
    """Context manager: garbage collection off for the duration of a run (if enabled)."""

    def __init__(self, enable: bool) -> None:
        self.enable = enable
        self._was = gc.isenabled()

    def __enter__(self) -> None:
        if self.enable:
            gc.disable()

    def __exit__(self, *exc: object) -> None:
        if self.enable and self._was:
            gc.enable()
