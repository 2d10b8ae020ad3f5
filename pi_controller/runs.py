"""The run lifecycle (docs/design.md §2–§3): start, execute, finish, e-stop, outputs.

`RunLifecycle` owns the state shared between the daemon's threads, and says who writes it:

- main thread (the server's handlers and `poll`): `active`, `estop_reason`, `outputs`,
  `idle_since`, every `RunRecord` (created, finished) and the journal's index;
- the executing side (`Execution`): the run's `rows` and its row announcements, then its
  `result` and `ended` (see `pi_controller.executor`);
- the journal thread (`RowWriter`): `written`, the rows on disk, only ever growing.

The main thread learns that a run has ended from `Execution.ended` and then writes its
summary; while it runs, its row count is the writer's `written` (`n_rows`).

The lifecycle speaks in its own terms: it returns journal records and raises a
`LifecycleRefusal` (`pi_controller.errors`) when it refuses a request; the server
(`pi_controller.server`) turns both into replies and error codes.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

import protocol
from pi_controller.config import DaemonConfig
from pi_controller.errors import (
    Busy,
    EStopLatched,
    ExecutorDead,
    JournalUnwritable,
    NotRunning,
    OptionRefused,
    RigError,
    RunIdConflict,
    RunIdRetired,
    RunRefused,
    RunUnknown,
    SequenceRefused,
)
from pi_controller.executor import Execution, Executor
from pi_controller.feedback import with_feedback
from pi_controller.journal import Journal, JournalError, MemoryCopy, RowWriter, RunRecord, summarise
from pi_controller.logs import event
from pi_controller.loop import LoopResult
from pi_controller.rig import RigCapabilities
from pi_controller.run_plan import RunPlan, differences
from pi_controller.run_telemetry import RunStream, TelemetryPublisher
from protocol.columns import FLAG_CLAMPED

log = logging.getLogger("g2p.daemon")

#: Shortest time between two attempts to replace a dead executing side (loop process), s.
REPLACE_INTERVAL_S = 5.0


class Outputs(StrEnum):
    """The motor outputs' state (status `outputs` on the wire)."""

    OFF = "off"  #: duty 0
    IDLE = "idle"  #: idle tension, after a run, until the idle timeout
    RUNNING = "running"  #: a run drives them


def config_hash(config: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of a rig's config (a session compares it on resume)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()


@dataclass
class ActiveRun:
    """The run in progress (main thread only, except the parts noted)."""

    record: RunRecord
    plan: RunPlan
    execution: Execution  #: filled by the executing side
    writer: RowWriter  #: `written` is the journal thread's
    stream: RunStream
    stop_reason: str = "aborted on request"  #: the message if it ends aborted


class RunLifecycle:
    """One run at a time on one executor, journaled, with its telemetry."""

    def __init__(self, config: DaemonConfig, caps: RigCapabilities, journal: Journal,
                 executor: Executor, telemetry: TelemetryPublisher) -> None:
        self.config = config
        self.caps = with_feedback(caps)  #: the rig's, and the loop's feedback runs
        self.rig_config_hash = config_hash(caps.config)
        self.journal = journal
        self.executor = executor
        self.telemetry = telemetry
        self.active: ActiveRun | None = None
        self.estop_reason: str | None = None  #: why the e-stop is latched; None: not latched
        self.outputs = Outputs.OFF
        self.idle_since = time.monotonic()  #: when the outputs went idle, monotonic s
        self.replaced_at = -REPLACE_INTERVAL_S  #: last attempt to replace the executor, monotonic s

    # -- records ----------------------------------------------------------------------------

    def record(self, run_id: str) -> RunRecord:
        """The journaled run of this id; RunUnknown if there is none."""
        record = self.journal.get(run_id)
        if record is None:
            raise RunUnknown(run_id)
        return record

    def n_rows(self, record: RunRecord) -> int:
        """Rows of `record` that can be fetched: those on disk while it runs."""
        active = self.active
        if active is not None and active.record is record:
            return active.writer.written
        return record.n_rows

    def read_rows(self, record: RunRecord, start: int, stop: int) -> np.ndarray:
        """Rows [start, stop) of a run (from memory while it runs)."""
        active = self.active
        if active is not None and active.record is record:
            return active.execution.rows[start:stop].copy()
        return self.journal.read_rows(record.run_id, start, stop)

    # -- starting ---------------------------------------------------------------------------

    def refuse_if_busy(self) -> None:
        """Busy while a run is in progress (one run at a time; nothing else while it runs)."""
        if self.active is not None:
            raise Busy(self.active.record.run_id)

    def start(self, plan: RunPlan) -> RunRecord:
        """Start `plan` (docs/protocol.md §4.3 steps 5–10), or return the known run of its
        run_id (idempotence). Raises a LifecycleRefusal: RunIdConflict, RunIdRetired,
        EStopLatched, Busy, JournalUnwritable, ExecutorDead, SequenceRefused or
        OptionRefused, in that order of checking."""
        run_id = plan.run_id
        known = self.journal.get(run_id)
        if known is not None:  # idempotence before busy
            differs = differences(plan, known.meta, self.caps)
            if differs:
                raise RunIdConflict(run_id, differs)
            return known
        if self.journal.is_retired(run_id):
            raise RunIdRetired(run_id)
        if self.estop_reason is not None:
            raise EStopLatched(self.estop_reason)
        self.refuse_if_busy()
        self._check_journal()
        self._check_executor()
        try:
            self.executor.prepare(plan)
        except RunRefused as exc:
            if exc.field == "activations":  # a replay rig without a recording of them
                raise SequenceRefused(str(exc)) from None
            raise OptionRefused(str(exc), exc.field) from None
        try:
            record = self.journal.create(run_id, self._meta(plan), plan.requested)
        except BaseException as exc:
            self.executor.cancel()
            if isinstance(exc, JournalError):
                raise JournalUnwritable(f"{exc}; nothing was run") from None
            raise
        execution = self.executor.start(plan)
        # the journal thread stops the run too: no motion without a record
        writer = RowWriter(self.journal, record, execution.rows, execution.row_queue,
                           lambda _: execution.request_stop())
        self.active = ActiveRun(record, plan, execution, writer, RunStream(run_id, plan.n_ticks))
        self.outputs = Outputs.RUNNING
        writer.start()
        event(log, "run started", event="run_start", run_id=run_id, ticks=plan.n_ticks,
              rate_hz=plan.rate_hz, clamped_ticks=int(plan.clamped.sum()), options=plan.options)
        return record

    def _meta(self, plan: RunPlan) -> dict[str, Any]:
        limits = self.config.run
        return {
            "run_id": plan.run_id,
            "created": time.time(),
            "activations_sha256": plan.activations_sha256,
            "n_ticks": plan.n_ticks,
            "rate_hz": plan.rate_hz,
            "options": plan.options,
            "rig": self.caps.name,
            "rig_config_hash": self.rig_config_hash,
            "activation_band": [limits.activation_min, limits.activation_max],
            "clock": self.config.clock,
            "software_version": protocol.__version__,
        }

    def _check_executor(self) -> None:
        """Refuse a new run while the loop process is dead and cannot be replaced."""
        if self.executor.death is not None:
            self._replace_executor()
        if self.executor.death is not None:
            raise ExecutorDead(self.executor.death, REPLACE_INTERVAL_S)

    def _replace_executor(self) -> None:
        """Start a new loop process in place of a dead one (at most every
        REPLACE_INTERVAL_S); its first act is to set the outputs off."""
        if time.monotonic() - self.replaced_at < REPLACE_INTERVAL_S:
            return
        self.replaced_at = time.monotonic()
        dead = self.executor.death
        try:
            self.executor.replace()
        except RigError as exc:
            log.error("the loop process (%s) could not be replaced: %s", dead, exc)
            return
        self.outputs = Outputs.OFF

    def _outputs_off(self) -> None:
        """Outputs off between runs; a dead loop process is replaced instead (its
        replacement sets them off as it starts)."""
        try:
            self.executor.outputs_off()
        except RigError as exc:
            log.error("outputs off: %s", exc)
            self._replace_executor()
        self.outputs = Outputs.OFF

    def _check_journal(self) -> None:
        """Refuse a new run while the journal cannot be written (never move the motors
        without a record); a successful probe also writes out runs held in memory."""
        if not self.journal.held_in_memory:
            return  # journal.create is the test
        try:
            self.journal.check_writable()
        except JournalError as exc:
            raise JournalUnwritable(f"{exc}; new runs are refused until it can be written") from None

    # -- stopping ---------------------------------------------------------------------------

    def abort(self, run_id: str) -> RunRecord:
        """Ask the run `run_id` to stop between ticks; NotRunning unless it is running."""
        record = self.record(run_id)
        active = self.active
        if active is None or active.record is not record:
            raise NotRunning(record.run_id, record.state)
        self._stop(active, "aborted on request")
        event(log, "abort requested", event="abort", run_id=record.run_id)
        return record

    def estop(self, reason: str) -> str | None:
        """Latch the e-stop; stop the run in progress (returns its run_id) or set the
        outputs off at once."""
        self.estop_reason = reason
        active = self.active
        if active is not None:  # the executing side sets the outputs off at its next tick
            self._stop(active, f"e-stop: {reason}", outputs_off=True)
            return active.record.run_id
        self._outputs_off()
        return None

    def clear_estop(self) -> str | None:
        """Unlatch the e-stop; returns the reason it was latched for (None: it was not)."""
        was, self.estop_reason = self.estop_reason, None
        return was

    @staticmethod
    def _stop(active: ActiveRun, reason: str, outputs_off: bool = False) -> None:
        active.stop_reason = reason
        active.execution.request_stop(outputs_off)

    # -- main-thread housekeeping -----------------------------------------------------------

    def poll(self) -> None:
        """Publish new rows, finish a run that has ended, apply the idle timeout."""
        active = self.active
        if active is not None:
            self.telemetry.progress(active.stream, active.execution.rows, active.writer.written)
            if active.execution.ended.is_set():
                self._finish(active)
        if self.active is not None:
            return
        if self.executor.death is not None:  # right after the run it ended, before a request
            self._replace_executor()
        elif (self.outputs is Outputs.IDLE
              and time.monotonic() - self.idle_since > self.config.run.idle_timeout_s):
            self._outputs_off()
            event(log, "outputs off after idle timeout", event="outputs", state="off")

    def _finish(self, active: ActiveRun) -> None:
        """After the run ended: wait for the journal, write the summary, publish the end."""
        active.writer.join()
        result = active.execution.result or LoopResult("faulted", 0, "internal",
                                                       "the run thread died")
        journal_error = active.writer.error
        if self.estop_reason is not None or journal_error is not None:
            # after an e-stop, or with no record being kept, the outputs go off
            self._outputs_off()
        state = result.state
        fault = None
        if result.fault_code:
            fault = {"code": result.fault_code, "message": result.message}
        message = active.stop_reason if state == "aborted" else result.message
        memory = None
        n_rows = min(result.n_rows, active.writer.written)  # what is on disk
        rows = active.execution.rows
        if journal_error is not None:
            message = f"journal write failed: {journal_error}"
            state, fault = "faulted", {"code": "journal_error", "message": message}
            n_rows = result.n_rows  # every row the loop logged is kept, in memory
            memory = MemoryCopy(active.plan.requested, rows[:n_rows].copy())  # rows are reused
        summary = summarise(rows[:n_rows], state, {
            "fault": fault,
            "message": message,
            "n_ticks": active.plan.n_ticks,
            "clamped_ticks": int(np.count_nonzero(rows[:n_rows]["flags"] & FLAG_CLAMPED)),
            "settle_ticks": active.plan.settle_ticks,
            "timing": result.timing,
            "ended_at": time.time(),
        })
        self.journal.finish(active.record, summary, memory)
        self.telemetry.final(active.stream, rows, n_rows, active.record.state)
        self.active = None
        off = (self.estop_reason is not None or journal_error is not None
               or result.fault_code in ("idle_failed", "loop_died"))
        self.outputs = Outputs.OFF if off else Outputs.IDLE
        self.idle_since = time.monotonic()
        event(log, "run ended", event="run_end", run_id=active.record.run_id, state=state,
              rows=n_rows, belt_travel_mm=summary["belt_travel_mm"], fault=fault,
              outputs=str(self.outputs), timing=result.timing, t0_monotonic_ns=result.started_ns,
              in_memory=active.record.memory is not None)
        try:
            self.journal.apply_retention()
        except OSError as exc:
            log.error("journal retention failed: %s", exc)

    def shutdown(self) -> None:
        """Stop the run in progress and finish it (outputs idle), then close the executor."""
        active = self.active
        try:
            if active is not None:
                self._stop(active, "aborted: daemon shutting down")
                active.execution.wait()
                self._finish(active)
        finally:
            self.executor.close()
            self.outputs = Outputs.OFF
