"""The boundary between a run's lifecycle and what executes its ticks (docs/design.md §3).

The run lifecycle (`pi_controller.runs`) asks an `Executor` for everything that touches
the plant: prepare a run (the rig may refuse a feature value), start it, stop it,
set the outputs off between runs, close. A started run is an `Execution`: the rows the
loop fills, the queue announcing each finished row, and an event set when it has ended.

`ThreadExecutor` runs the loop in a thread of the daemon's process. An executor that
runs the loop in its own process implements the same two classes (rows in shared memory,
announcements and stop requests over a pipe); the server and the lifecycle do not change.
"""

from __future__ import annotations

import abc
import logging
import queue
import threading

import numpy as np

from pi_controller.clock import Clock
from pi_controller.loop import GcPaused, LoopResult, apply_realtime, run_loop
from pi_controller.rig import Rig
from pi_controller.run_plan import RunPlan
from pi_controller.safety import SafetyGuard, SafetyLimits
from protocol.columns import empty_rows

log = logging.getLogger("g2p.daemon")


class Execution(abc.ABC):
    """One run's ticks being executed.

    Thread contract: the executing side writes `rows[k]`, then puts k on `row_queue`
    (and `loop.DONE` last), then sets `result` and only then `ended`. Any thread may
    call `request_stop`; readers of `result` wait for `ended` first.
    """

    rows: np.ndarray  #: ROW_DTYPE, one per tick; row k is final once k is on `row_queue`
    row_queue: queue.SimpleQueue[int]  #: finished row indices in order, then `loop.DONE`
    ended: threading.Event  #: set once the outputs are idle (or off) and `result` is set
    result: LoopResult | None  #: how the loop ended; None if the executor itself died

    @abc.abstractmethod
    def request_stop(self) -> None:
        """Stop between ticks (abort, e-stop, journal failure, shutdown). Idempotent."""

    def wait(self) -> None:
        """Block until the run has ended."""
        self.ended.wait()


class Executor(abc.ABC):
    """What the run lifecycle needs from the plant side. Called from the main thread."""

    @abc.abstractmethod
    def prepare(self, plan: RunPlan) -> None:
        """Have the rig prepare `plan` (`Rig.begin_run`); `RunRefused` names a refused
        feature. Nothing moves."""

    @abc.abstractmethod
    def cancel(self) -> None:
        """Undo `prepare` when the run cannot start after all (`Rig.end_run`)."""

    @abc.abstractmethod
    def start(self, plan: RunPlan) -> Execution:
        """Execute the prepared `plan`; returns at once."""

    @abc.abstractmethod
    def outputs_off(self) -> None:
        """Set every output off (between runs: e-stop, idle timeout, after a failed run)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Outputs off and the rig released. Idempotent."""


class ThreadExecution(Execution):
    """A run executed by a thread of this process."""

    def __init__(self, plan: RunPlan) -> None:
        self.rows = empty_rows(plan.n_ticks)
        self.row_queue = queue.SimpleQueue()
        self.ended = threading.Event()
        self.result = None
        self.stop = threading.Event()  #: read by the loop between ticks

    def request_stop(self) -> None:
        self.stop.set()


class ThreadExecutor(Executor):
    """Runs the loop in a thread, with the rig in this process.

    `rig_lock` is held by the run thread for a whole run and by the main thread for every
    rig call between runs, so the two never use the rig at once.
    """

    def __init__(self, rig: Rig, clock: Clock, safety: SafetyLimits, *, realtime: bool,
                 gc_off: bool, cpu: int | None = None) -> None:
        self.rig = rig
        self.clock = clock
        self.safety = safety
        self.realtime = realtime  #: try SCHED_FIFO (and pin to `cpu`) for the run thread
        self.gc_off = gc_off  #: garbage collection off during a run
        self.cpu = cpu
        self.rig_lock = threading.Lock()

    def prepare(self, plan: RunPlan) -> None:
        with self.rig_lock:
            self.rig.begin_run(plan.run_id, plan.applied, plan.options, plan.rate_hz)

    def cancel(self) -> None:
        with self.rig_lock:
            self.rig.end_run()

    def start(self, plan: RunPlan) -> Execution:
        execution = ThreadExecution(plan)
        threading.Thread(target=self._execute, args=(plan, execution),
                         name=f"run-{plan.run_id}", daemon=True).start()
        return execution

    def _execute(self, plan: RunPlan, execution: ThreadExecution) -> None:
        """The run thread: real-time settings, the loop, `end_run`, then `ended`."""
        try:
            for line in apply_realtime(self.realtime, self.cpu):
                log.info("run %s: %s", plan.run_id, line)
            with self.rig_lock, GcPaused(self.gc_off):
                try:
                    execution.result = run_loop(self.rig, self.clock, plan, execution.rows,
                                                execution.row_queue, execution.stop,
                                                SafetyGuard(self.safety))
                finally:
                    try:
                        self.rig.end_run()
                    except Exception:
                        log.exception("run %s: end_run failed", plan.run_id)
        finally:
            execution.ended.set()

    def outputs_off(self) -> None:
        with self.rig_lock:
            self.rig.off()

    def close(self) -> None:
        with self.rig_lock:
            self.rig.close()
