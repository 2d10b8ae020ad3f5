"""Run sources: where an experiment step's runs are answered, by the daemon (`LiveRuns`),
by a session's recorded run logs (`RecordedRuns`), or by the recording as far as it goes
and then the daemon (`ResumingRuns`, the resume of a session). On the host "rig" is only
ever the daemon's plant; what answers a run here is its run source.

The step asks one thing: run these activations (or this feedback run) under this run_id
and give back the log. The live source retries a run that did not complete under
`<run_id>-r1`, `-r2`, … with the same activations and logs each fault in the session; the
recorded source answers with the run that completed in the recording, after checking that
its requested activations are exactly the ones asked for (a feedback run's are its
controller's: there the logged desired angles must be the asked ones and the angles its
controller used the logged ones, `delay_ticks` earlier).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from host_learner.client import RigClient, RunResult, scene_option
from host_learner.errors import LearnerError
from host_learner.operator import Operator
from host_learner.progress import Reporter
from host_learner.recording import Divergence, Recording, RecordingEnds, step_name
from host_learner.session import Session
from protocol.columns import REQUESTED

if TYPE_CHECKING:
    from host_learner.feedback import FeedbackRun


@dataclass(frozen=True)
class RunRequest:
    """One run the step asks for."""

    step: int  #: treadmill: 0 the babble, k attempt k, -1 a replay of the best; air: the run's place
    run_id: str  #: the run_id of the first try
    activations: np.ndarray  #: N×3, [0, 1]
    scene: str | None  #: the rig scene to run in, if the rig offers scenes
    retry: bool = True  #: retry a run that does not complete (replays of the best do not)
    options: Mapping[str, Any] | None = None  #: run options beyond the scene (a perturbation)
    name: str | None = None  #: how messages name the step (default: from `step`)
    strike_s: tuple[float, float] | None = None
    """A strike by hand is due (the rig has no perturbation option): its window, s after
    the run starts; the operator is counted down to it before each try."""
    #: a feedback run: sent as the `feedback` option; `activations` are then its open-loop ones
    feedback: FeedbackRun | None = None

    @property
    def label(self) -> str:
        if self.name is not None:
            return self.name
        return "replay" if self.step < 0 else step_name(self.step)


@dataclass(frozen=True)
class Answer:
    """A run's outcome: the run that completed (or the one try's outcome when not retried)."""

    result: RunResult
    faults: int  #: runs of this step that did not complete before this one
    run_s: float  #: start, wait and fetch, s (0 when read from a recording)


class RunSource(Protocol):
    """What the G2P step runs on."""

    def run(self, request: RunRequest) -> Answer: ...


def describe_end(end: dict[str, Any]) -> str:
    """'ended <state>: <why>' of a run summary or fault event, naming the fault code."""
    fault = end.get("fault") or {}
    why = end.get("message") or fault.get("message") or "no reason recorded"
    code = f"{fault['code']}: " if fault.get("code") else ""
    return f"ended {end.get('state')}: {code}{why}"


class LiveRuns:
    """The daemon behind `client`; faults and interruptions are logged in `session`."""

    def __init__(self, client: RigClient, session: Session, *, rate_hz: float,
                 max_fault_retries: int, reporter: Reporter, operator: Operator | None = None) -> None:
        self.client = client
        self.session = session
        self.rate_hz = rate_hz
        self.max_fault_retries = max_fault_retries
        self.report = reporter
        self.offered = session.meta["hello"].get("features", {})
        #: asks for a scene or a strike the rig cannot give (default: says so, asks nothing)
        self.operator = operator or Operator(self.offered, yes=True)

    def run(self, request: RunRequest) -> Answer:
        """Run until a run of the step completes (or once, without `retry`: a replay of the
        best is evaluated as it ends, under its one run_id).

        Faults count against max_fault_retries (a resume adds none). A run this host
        aborted on Ctrl-C/SIGTERM (an `interrupted` event) is re-sent first — it may have
        completed — and, if it did not, replaced without counting as a fault.
        """
        t0 = time.monotonic()
        if not request.retry:
            return Answer(self._once(request, request.run_id), 0, time.monotonic() - t0)
        tries = [e for e in self.session.events()
                 if e["kind"] in ("fault", "interrupted") and e.get("attempt") == request.step]
        faults = [e for e in tries if e["kind"] == "fault"]
        resend = bool(tries) and tries[-1]["kind"] == "interrupted"
        suffix = len(tries) - resend
        while True:
            if len(faults) > self.max_fault_retries:  # checked first: a resume adds no retry
                raise LearnerError(f"{request.label} failed {len(faults)} times; last run "
                                   f"{faults[-1]['run_id']} {describe_end(faults[-1])}")
            run_id = request.run_id if suffix == 0 else f"{request.run_id}-r{suffix}"
            try:
                result = self._once(request, run_id)
            except KeyboardInterrupt:
                self.session.append_event("interrupted", attempt=request.step, run_id=run_id)
                raise
            if result.state == "complete":
                return Answer(result, len(faults), time.monotonic() - t0)
            fault = result.summary.get("fault") or {}
            event = {"state": result.state, "fault": fault, "message": result.summary.get("message")}
            if not (resend and suffix == len(tries) - 1):  # not the run this host interrupted
                faults.append(self.session.append_event("fault", attempt=request.step,
                                                        run_id=run_id, **event))
            self.report.line(f"{request.label}: run {run_id} {describe_end(event)}; retrying")
            suffix += 1

    def _once(self, request: RunRequest, run_id: str) -> RunResult:
        """One run of the request under `run_id` (re-sent, the daemon answers a run it has),
        after the operator has done what the rig cannot (host_learner/operator.py)."""
        self.operator.place(request.scene)
        if request.strike_s is not None:
            self.operator.strike(f"run {run_id}", request.strike_s)
        noise = ({"noise_seed": noise_seed(self.session, request.run_id)}
                 if "noise_seed" in self.offered else {})
        feedback = {} if request.feedback is None else {"feedback": request.feedback.option()}
        return self.client.run(run_id, request.activations,
                               options={**scene_option(self.offered, request.scene),
                                        **(request.options or {}), **noise, **feedback},
                               rate_hz=self.rate_hz,
                               progress=lambda d, n: self.report.bar(request.label, d, n),
                               say=self.report.notice)


#: Spawn key of the simulated rig's noise streams (then the run's place; the experiments'
#: own streams use 0 to 3).
NOISE_KEY = 9


def noise_seed(session: Session, run_id: str) -> int:
    """The `noise_seed` of a run on a rig that simulates its noise: a 63-bit draw of the
    session's seed and the run's place, its (first try's) run_id without the session's name.
    So a session is a function of its seed and settings whatever its folder is called (a
    sweep's run k equals the session of seed S + k), and a retried run (`-r1`, …) draws the
    noise its first try did."""
    place = run_id.removeprefix(session.name)
    key = int.from_bytes(hashlib.sha256(place.encode()).digest()[:8], "little")
    state = np.random.SeedSequence(session.seed, spawn_key=(NOISE_KEY, key)).generate_state(1, np.uint64)
    return int(state[0]) >> 1


#: Largest difference between recomputed and recorded activations a resume accepts: the
#: map's output, recomputed through a stored map by another torch or BLAS build, may round
#: differently in the last bits, some 1e-16; 1e-9 is far below any step a motor driver
#: resolves. `g2p replay` accepts none.
RESUME_ATOL = 1e-9


class RecordedRuns:
    """A session's recorded runs answer: the one that completed for the asked run_id, if its
    requested activations are the asked ones, exactly or within `atol` (else a Divergence)."""

    def __init__(self, recording: Recording, *, atol: float = 0.0) -> None:
        self.recording = recording
        self.atol = atol
        self.runs = recording.completed_runs()

    def run(self, request: RunRequest) -> Answer:
        if request.run_id not in self.runs:
            raise RecordingEnds(f"{request.label}: no recorded run of {request.run_id}")
        step, event = self.runs[request.run_id]
        run_id = event["run_id"]
        state = event.get("state", "complete")
        if state != "complete":  # a replay of the best that did not complete
            return Answer(RunResult(run_id, state, {}, {}), 0, 0.0)
        columns, summary = self.recording.run_log(request.label, run_id)
        if request.feedback is not None:
            _check_feedback(request.label, columns, request.feedback)
        else:
            requested = np.stack([columns[name] for name in REQUESTED], axis=1)
            asked = np.asarray(request.activations, dtype=np.float64)
            if requested.shape != asked.shape or not (
                    np.array_equal(requested, asked) if self.atol == 0
                    else np.allclose(requested, asked, rtol=0.0, atol=self.atol)):
                raise Divergence(request.label, "activations", _digest(requested), _digest(asked))
        faults = self.recording.faults(step) if step >= 0 else 0
        return Answer(RunResult(run_id, state, columns, summary), faults, 0.0)


class ResumingRuns:
    """The recording answers as far as it goes, then the daemon."""

    def __init__(self, recorded: RecordedRuns, live: LiveRuns) -> None:
        self.recorded = recorded
        self.live = live

    def run(self, request: RunRequest) -> Answer:
        if request.run_id in self.recorded.runs:
            return self.recorded.run(request)
        return self.live.run(request)


def _check_feedback(label: str, columns: dict[str, np.ndarray], feedback: FeedbackRun) -> None:
    """A recorded feedback run answers the asked one: its logged desired angles
    (`des_*_deg`) are the asked rows' angles exactly, and the angles its controller used
    (`fb_*_deg`) the logged ones `delay_ticks` earlier (NaN before the first arrived). The
    map and gains are checked by the step's record of the run (the option's sha256)."""
    n, delay = len(feedback.desired), feedback.delay_ticks
    for joint, column in (("hip", 0), ("knee", 3)):
        logged = columns[f"des_{joint}_deg"]
        asked = feedback.desired[:, column]
        if logged.shape != asked.shape or not np.array_equal(logged, asked):
            raise Divergence(label, f"desired {joint} angles", _digest(logged[:, None]),
                             _digest(asked[:, None]))
        used = columns[f"fb_{joint}_deg"]
        expected = np.concatenate([np.full(min(delay, n), np.nan),
                                   columns[f"{joint}_deg"][:max(n - delay, 0)]])
        if not np.array_equal(used, expected, equal_nan=True):
            raise Divergence(label, f"feedback {joint} angles (delay)", f"{delay} ticks",
                             "other angles than the logged ones that many ticks earlier")


def _digest(activations: np.ndarray) -> str:
    """A short description of an activation array for a divergence message."""
    if activations.ndim != 2 or not len(activations):
        return f"shape {activations.shape}"
    return (f"{activations.shape[0]}×{activations.shape[1]}, first row "
            f"{[round(float(v), 6) for v in activations[0]]}, sum {float(activations.sum())!r}")
