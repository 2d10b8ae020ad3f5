"""The fixed-rate loop with an injected clock: ticks, timestamps, lateness, settle, idle, abort."""

from __future__ import annotations

import queue
import threading

import numpy as np
import pytest

from pi_controller.clock import VirtualClock
from pi_controller.loop import DONE, run_loop
from pi_controller.rig import Rig
from pi_controller.rigs import create_rig
from pi_controller.rigs.fake import FakeRig
from pi_controller.run_plan import RunPlan
from pi_controller.safety import SafetyGuard, SafetyLimits, clamp
from protocol.columns import FLAG_CLAMPED, FLAG_FAULT, FLAG_LATE, FLAG_OVERCURRENT, FLAG_OVERRUN, empty_rows

RATE = 78.0
PERIOD_NS = 1e9 / RATE


class SlowRig(FakeRig):
    """A fake rig whose reads take virtual time: `slow` maps tick → nanoseconds spent."""

    def __init__(self, clock: VirtualClock, slow: dict[int, int]) -> None:
        super().__init__(FakeRig.from_config({})._params)
        self.clock, self.slow, self.reads = clock, slow, 0
        self.log: list[str] = []

    def read(self):  # type: ignore[no-untyped-def]
        self.clock.advance(self.slow.get(self.reads, 0))
        self.reads += 1
        return super().read()

    def idle(self, tension: float) -> None:
        self.log.append(f"idle {tension}")
        super().idle(tension)


def plan_for(acts: np.ndarray, **kw: object) -> RunPlan:
    applied, clamped = clamp(acts, 0.15, 1.0)
    return RunPlan("loop-test", acts, applied, clamped, RATE, 0.15, **kw)  # type: ignore[arg-type]


def execute(rig: Rig, clock: VirtualClock, plan: RunPlan, stop: threading.Event | None = None):
    rows = empty_rows(len(plan.applied))
    q: queue.SimpleQueue[int] = queue.SimpleQueue()
    rig.begin_run(plan.run_id, plan.applied, {}, plan.rate_hz)
    result = run_loop(rig, clock, plan, rows, q, stop or threading.Event(),
                      SafetyGuard(SafetyLimits()))
    items = []
    while not q.empty():
        items.append(q.get())
    return result, rows[: result.n_rows], items


def test_ticks_land_on_the_grid() -> None:
    clock = VirtualClock(start_ns=5_000)
    acts = np.full((100, 3), 0.5)
    result, rows, items = execute(create_rig("fake"), clock, plan_for(acts))
    assert result.state == "complete" and result.n_rows == 100
    assert items == [*range(100), DONE]
    expected = np.round(np.arange(100) * PERIOD_NS) / 1e9
    np.testing.assert_allclose(rows["t_start_s"], expected, atol=1e-12)
    assert np.all(rows["lateness_ms"] == 0)
    assert result.timing["achieved_rate_hz"] == pytest.approx(RATE, rel=1e-9)


def test_late_tick_is_recorded_and_the_grid_kept() -> None:
    clock = VirtualClock()
    rig = SlowRig(clock, {10: 5_000_000, 20: 20_000_000})  # a 5 ms read, then a 20 ms one
    result, rows, _ = execute(rig, clock, plan_for(np.full((40, 3), 0.5)))
    period_ms = PERIOD_NS / 1e6
    # tick 10's 5 ms read ends before the next deadline: no overrun, tick 11 on time
    assert not rows["flags"][10] & FLAG_OVERRUN
    assert rows["lateness_ms"][11] == 0
    # tick 20's 20 ms read runs past deadline 21: an overrun, and tick 21 takes slot 22
    assert rows["flags"][20] & FLAG_OVERRUN
    assert not rows["flags"][21] & FLAG_LATE
    assert rows["lateness_ms"][21] == 0
    assert rows["t_start_s"][21] == pytest.approx(round(22 * PERIOD_NS) / 1e9)
    # no bunching: every gap is at least one period; the skipped slot shows as one 2T gap
    gaps_ms = np.diff(rows["t_start_s"]) * 1e3
    assert gaps_ms.min() >= period_ms - 1e-6
    assert np.count_nonzero(gaps_ms > 1.5 * period_ms) == 1
    assert rows["t_start_s"][39] == pytest.approx(round(40 * PERIOD_NS) / 1e9)
    assert result.timing["overruns"] == 1
    assert result.timing["skipped_slots"] == 1
    assert result.timing["late_ticks"] == 0


def test_a_late_start_is_flagged() -> None:
    class LateWake(VirtualClock):
        def sleep_until(self, deadline_ns: int) -> None:
            late = 3_000_000 if deadline_ns == round(5 * PERIOD_NS) else 0  # wakes 3 ms late
            super().sleep_until(deadline_ns + late)

    clock = LateWake()
    result, rows, _ = execute(create_rig("fake"), clock, plan_for(np.full((10, 3), 0.5)))
    assert rows["flags"][5] & FLAG_LATE
    assert rows["lateness_ms"][5] == pytest.approx(3.0)
    assert rows["lateness_ms"][6] == 0
    assert result.timing["late_ticks"] == 1 and result.timing["overruns"] == 0


def test_settle_phase_runs_before_the_sequence_unlogged() -> None:
    clock = VirtualClock()
    rig = SlowRig(clock, {})
    result, rows, _ = execute(rig, clock, plan_for(np.full((10, 3), 0.5), settle_ticks=39))
    assert rig.reads == 10
    assert rig.log[0] == "idle 0.15"  # held at idle tension first
    assert result.n_rows == 10
    assert rows["t_start_s"][0] == 0.0  # times count from the first sequence tick
    assert result.started_ns == round(39 * PERIOD_NS)


def test_clamp_flag_and_requested_vs_applied() -> None:
    acts = np.array([[0.0, 0.5, 1.0], [0.5, 0.5, 0.5]])
    _, rows, _ = execute(create_rig("fake"), VirtualClock(), plan_for(acts))
    assert rows["req_m0"][0] == 0.0 and rows["act_m0"][0] == 0.15
    assert rows["flags"][0] & FLAG_CLAMPED
    assert not rows["flags"][1] & FLAG_CLAMPED


def test_abort_mid_run_stops_between_ticks_and_idles() -> None:
    clock = VirtualClock()
    rig = SlowRig(clock, {})
    stop = threading.Event()
    original = rig.drive

    def drive(a: np.ndarray) -> np.ndarray:
        if rig.reads == 25:
            stop.set()
        return original(a)

    rig.drive = drive  # type: ignore[method-assign]
    result, rows, items = execute(rig, clock, plan_for(np.full((100, 3), 0.7)), stop)
    assert result.state == "aborted"
    assert result.n_rows == 25
    assert items[-1] == DONE
    assert rig.log == ["idle 0.15"]
    np.testing.assert_array_equal(rig.duties, [0.15, 0.15, 0.15])


def test_fault_aborts_and_idles() -> None:
    clock = VirtualClock()
    rig = SlowRig(clock, {})
    acts = np.full((50, 3), 0.5)
    applied, clamped = clamp(acts, 0.15, 1.0)
    plan = RunPlan("f", acts, applied, clamped, RATE, 0.15)
    rig.begin_run("f", applied, {"fault": {"kind": "overcurrent", "device": "m1", "from_tick": 7}}, RATE)
    rows = empty_rows(50)
    result = run_loop(rig, clock, plan, rows, queue.SimpleQueue(), threading.Event(),
                      SafetyGuard(SafetyLimits()))
    assert result.state == "faulted" and result.fault_code == "overcurrent"
    assert result.n_rows == 8  # ticks 0-6, then tick 7, whose reading caused the fault
    assert rig.log == ["idle 0.15"]
    last = rows[7]
    assert last["tick"] == 7 and last["flags"] & FLAG_FAULT and last["flags"] & FLAG_OVERCURRENT
    assert last["power_m1_w"] == pytest.approx(40.0)
    assert [last[f"act_m{m}"] for m in range(3)] == [0.15, 0.15, 0.15]
    assert all(np.isnan(last[f"duty_m{m}"]) for m in range(3))
    assert not rows[6]["flags"] & FLAG_FAULT
    assert result.timing["skipped_slots"] == 0


def test_exception_in_the_rig_still_idles() -> None:
    clock = VirtualClock()
    rig = SlowRig(clock, {})

    def broken_drive(a: np.ndarray) -> np.ndarray:
        raise ZeroDivisionError("driver bug")

    rig.drive = broken_drive  # type: ignore[method-assign]
    result, _, items = execute(rig, clock, plan_for(np.full((5, 3), 0.5)))
    assert result.state == "faulted" and result.fault_code == "internal"
    assert "driver bug" in (result.message or "")
    assert rig.log == ["idle 0.15"]
    assert items == [DONE]


def test_a_failing_idle_faults_the_run_and_sets_outputs_off() -> None:
    clock = VirtualClock()
    rig = SlowRig(clock, {})
    offs: list[bool] = []

    def broken_idle(tension: float) -> None:
        raise OSError("PWM chip gone")

    rig.idle = broken_idle  # type: ignore[method-assign]
    original_off = rig.off
    rig.off = lambda: (offs.append(True), original_off())[1]  # type: ignore[method-assign]
    result, _, items = execute(rig, clock, plan_for(np.full((5, 3), 0.5)))
    assert result.state == "faulted" and result.fault_code == "idle_failed"
    assert "PWM chip gone" in (result.message or "")
    assert offs == [True] and items[-1] == DONE
    np.testing.assert_array_equal(rig.duties, [0.0, 0.0, 0.0])
