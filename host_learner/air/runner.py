"""What every air experiment does on the rig: babble, train the babble-only map, run a
planned movement with a map and read back the angles it achieved, each step recorded once.

Each experiment is a session folder (host_learner.session). Its runs are asked of a run
source (`host_learner.run_sources`: the daemon, or a resumed session's recording first and
then the daemon), in an order the experiment's code fixes, so the n-th run of a resumed
session is the n-th run of the original: a recorded run answers from its file (its
activations checked against the recomputed ones), a map version the session has saved is
read back instead of trained, and a step's numbers already recorded are compared with the
recomputed ones instead of written. So a resumed experiment ends with exactly the numbers
of an uninterrupted one. Every random draw comes from a numpy SeedSequence of the
experiment's seed and a spawn key, so an experiment (or one replicate of Task A) is a
function of its seed and its run_ids.

Recorded per session (`events.jsonl`): `air_run` {step, run_id, options} for each run that
completed, `air_step` {step, ...numbers} for each step's result (a replicate, a training
or test trajectory), and the run sources' `fault`/`interrupted` events; maps are
`maps/map-NNNN.pt`, numbered in the order the experiment fits them.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from host_learner.air.config import AirConfig
from host_learner.air.log import AirLog
from host_learner.babble import babble_sequence
from host_learner.client import RigClient
from host_learner.dataset import Accumulator, kinematics_and_activations_from_log
from host_learner.operator import Operator
from host_learner.progress import Reporter
from host_learner.recording import Recording
from host_learner.run_sources import RunRequest, RunSource
from host_learner.seeds import BABBLE_KEY, FEATURE_KEY, TRAIN_KEY, derived_seed, generator
from host_learner.session import Session, SessionError
from host_learner.trajectory import JointRange

if TYPE_CHECKING:
    from host_learner.feedback import FeedbackRun
    from host_learner.inverse_map import InverseMap, TrainingRecord



def draw_features(seed: int, index: int, config: AirConfig) -> np.ndarray:
    """Feature vector `index` of an experiment: 10 values uniform in the configured bounds."""
    rng = generator(seed, FEATURE_KEY, index)
    return rng.uniform(config.feature_low, config.feature_high, size=10)


@dataclass
class Babbled:
    """The result of babbling: training data so far, the babble-only map and its record."""

    angles_deg: np.ndarray  #: (N, 2) hip and knee angles of the babble, degrees
    data: Accumulator
    inverse_map: InverseMap
    record: TrainingRecord
    joint_range: JointRange


@dataclass
class Executed:
    """One planned movement run on the rig, desired and achieved angles aligned."""

    desired_deg: np.ndarray  #: (M, 2) planned angles, degrees
    actual_deg: np.ndarray  #: (M, 2) achieved angles lag_ticks later, degrees
    pairs: tuple[np.ndarray, np.ndarray]  #: training pairs of the run (kinematics, activations)
    run_s: float  #: start, wait and fetch of the run, s (0 when answered by the recording)


class AirRunner:
    """Runs an air experiment's movements on one daemon and stores them in one session."""

    def __init__(self, session: Session, config: AirConfig, runs: RunSource, log: AirLog,
                 reporter: Reporter | None = None) -> None:
        """`runs` answers the runs, `log` writes or checks each step (host_learner.air.log:
        a `CheckingAirLog` for `g2p replay`)."""
        self.session = session
        self.config = config
        self.runs = runs
        self.log = log
        self.report = reporter or Reporter(quiet=True)
        self.hand_strike_s: tuple[float, float] | None = None
        self._bar: Any = None  # the tqdm bar of `steps`, while one runs
        self._last_postfix = 0.0
        self._runs = 0  #: runs asked for so far: the place of the next one is _runs + 1
        self._maps = 0  #: map versions fitted or refined so far
        self._shared: Babbled | None = None  #: the babble `shared_babble` made

    def steps(self, label: str, n: int) -> Iterator[int]:
        """1..n under a tqdm bar on a terminal (none when quiet or redirected); while it
        runs, each run's ticks and each fit's epochs show in its postfix."""
        from tqdm import tqdm

        with tqdm(range(1, n + 1), desc=label, unit="step", disable=self._hidden(),
                  file=self.report.out, leave=False, dynamic_ncols=True) as bar:
            self._bar = bar
            try:
                yield from bar
            finally:
                self._bar = None

    def note(self, text: str) -> None:
        """Print one line of progress (above the bar, if one is shown)."""
        if self.report.quiet:
            return
        if self._bar is not None and not self._hidden():
            self._bar.write(text, file=self.report.out)
        else:
            self.report.line(text)

    def training(self, label: str) -> Callable[[int, float], None]:
        """An `on_epoch` callback for map fits: the bar's postfix, or a status line."""
        if self._bar is None:
            return self.report.training(label)
        return lambda epoch, val_mse: self._postfix(f"{label}: epoch {epoch}")

    def _hidden(self) -> bool:
        return self.report.quiet or not self.report.out.isatty()

    def _postfix(self, text: str) -> None:
        now = time.monotonic()
        if self._bar is not None and now - self._last_postfix > 0.2:
            self._last_postfix = now
            self._bar.set_postfix_str(text)

    def babble(self, prefix: str, seed: int) -> Babbled:
        """Babble as run `<prefix>-babble` and train the babble-only map (training key 0).

        A session that reuses another's babble (`--babble-session`: its `babble_run` and
        `babble_map` events were imported) takes that run and map 0 instead, every time it
        is asked (each replicate starts from the same babble and map, as the authors'
        replicates did)."""
        imported = self.log.recording.babble_run
        if imported is not None:
            columns, _ = self.session.load_run(imported["run_id"])
            saved = self.session.saved_map(0)
            if saved is None:
                raise SessionError(f"{self.session.map_path(0)} does not exist")
            inverse_map, record = saved
            kin, act = self.pairs(columns)
            angles = self.angles(columns)
            joint_range = inverse_map.joint_range or JointRange.from_angles(angles[:, 0], angles[:, 1])
        else:
            acts = babble_sequence(generator(seed, BABBLE_KEY), duration_s=self.config.babble_s,
                                   rate_hz=self.config.rate_hz, start=self.config.babble_start)
            columns = self.run(f"{prefix}-babble", acts)
            kin, act = self.pairs(columns)
            angles = self.angles(columns)
            joint_range = JointRange.from_angles(angles[:, 0], angles[:, 1])
            inverse_map, record = self.fit(kin, act, seed=derived_seed(seed, TRAIN_KEY, 0),
                                           joint_range=joint_range)
        data = Accumulator(self.config.drop_fraction)
        data.add_babble(kin, act)
        return Babbled(angles, data, inverse_map, record, joint_range)

    def shared_babble(self) -> Babbled:
        """One babble and map 0 for every caller, as the authors' replicates shared one: made
        at the first call (run `<session>-babble`, the session's seed), each caller getting
        its own copy of the training data to add its attempts to."""
        if self._shared is None:
            self._shared = self.babble(self.session.name, self.session.seed)
        return replace(self._shared, data=copy.deepcopy(self._shared.data))

    def fit(self, kin: np.ndarray, act: np.ndarray, *, seed: int,
            joint_range: JointRange) -> tuple[InverseMap, TrainingRecord]:
        """A new map fitted to (kin, act), saved as the session's next map version (or, when
        the session has saved that version already, read back)."""
        from host_learner.inverse_map import InverseMap

        version = self._next_map()
        saved = self.log.saved_map(version)
        if saved is not None:
            return saved
        inverse_map, record = InverseMap.fit(kin, act, config=self.config.map, seed=seed,
                                             on_epoch=self.training(f"map {version}"))
        inverse_map.joint_range = joint_range
        self.log.keep_map(inverse_map, version)
        return inverse_map, record

    def refine(self, inverse_map: InverseMap, data: Accumulator, *, seed: int,
               label: str) -> tuple[InverseMap, TrainingRecord]:
        """`inverse_map` trained further on all of `data` (a new object: the one given is
        left as it is), saved as the next map version (or read back)."""
        version = self._next_map()
        saved = self.log.saved_map(version)
        if saved is not None:
            return saved
        refined = copy.deepcopy(inverse_map)
        record = refined.refine(data.kinematics, data.activations, seed=seed,
                                on_epoch=self.training(label))
        self.log.keep_map(refined, version)
        return refined, record

    def _next_map(self) -> int:
        version = self._maps
        self._maps += 1
        return version

    def execute(self, run_id: str, desired_kin: np.ndarray, inverse_map: InverseMap,
                options: dict[str, Any] | None = None) -> Executed:
        """Map planned kinematics (N×6) to activations (clipped to [0, 1]) and run them
        (`options`: run options beyond the scene, e.g. a perturbation); with the config's
        feedback on, as a feedback run of the map on those kinematics (those activations
        its open-loop ones, docs/protocol.md §8.1).

        The achieved angles are read lag_ticks after each planned sample, the pairing the
        map is trained on, so desired and actual have N − lag_ticks rows. The training
        pairs are the log's: the achieved kinematics with the activations applied, which in
        a feedback run are its controller's.
        """
        activations = np.clip(inverse_map.predict(desired_kin), 0.0, 1.0)
        feedback = None
        if self.config.feedback.pid is not None:
            from host_learner.feedback import feedback_run

            feedback = feedback_run(inverse_map, desired_kin, self.config.feedback,
                                    self.config.rate_hz)
        t0 = time.monotonic()
        columns = self.run(run_id, activations, options, feedback)
        run_s = time.monotonic() - t0
        lag = self.config.lag_ticks
        angles = self.angles(columns)
        n = len(desired_kin) - lag
        desired = desired_kin[:n][:, [0, 3]]
        return Executed(desired, angles[lag:lag + n], self.pairs(columns), run_s)

    def run(self, run_id: str, activations: np.ndarray, options: dict[str, Any] | None = None,
            feedback: FeedbackRun | None = None) -> dict[str, np.ndarray]:
        """Run activations (N×3) with the scene and any further `options`, or `feedback`'s
        feedback run, through the run source (retrying a fault as the treadmill does),
        store the log and its `air_run` event once (a feedback run's options recorded as
        the daemon journals them, with the option's sha256), and return the log. A strike
        by hand announced with `strike_by_hand` applies to this run."""
        self._runs += 1
        request = RunRequest(self._runs, run_id, activations, self.config.scene, options=options,
                             name=f"run {run_id}", retry=True, feedback=feedback,
                             strike_s=self.hand_strike_s)
        result = self.runs.run(request).result
        recorded = {**(options or {}), **({} if feedback is None else {"feedback": feedback.record()})}
        self.log.run(self._runs, result, recorded)
        return result.columns

    def strike_by_hand(self, window_s: tuple[float, float] | None) -> None:
        """The window, s after a run starts, in which the operator strikes the runs that
        follow (None: no strike by hand)."""
        self.hand_strike_s = window_s

    def record(self, step: str, **numbers: Any) -> None:
        """A step's numbers (`step` names it, e.g. "replicate 3"): written once, and compared
        with the recorded ones when the session already holds them (a resume)."""
        self.log.step(step, numbers)

    def pairs(self, columns: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Training pairs of a run log at the configured lag."""
        return kinematics_and_activations_from_log(columns, self.config.rate_hz,
                                                   lag_ticks=self.config.lag_ticks)

    def angles(self, columns: dict[str, np.ndarray]) -> np.ndarray:
        """(N, 2) hip and knee angles of a run log on the tick grid, degrees."""
        kin, _ = kinematics_and_activations_from_log(columns, self.config.rate_hz, lag_ticks=0)
        return kin[:, [0, 3]]


def drop_transient(desired: np.ndarray, actual: np.ndarray,
                   fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Both arrays without their first floor(fraction · N) samples (the attempt's transient)."""
    start = int(fraction * len(desired))
    return desired[start:], actual[start:]


def live_air_runner(client: RigClient, session: Session, config: AirConfig,
                    reporter: Reporter | None = None, operator: Operator | None = None) -> AirRunner:
    """An air experiment against a daemon, from wherever `session` is: the runs it has
    recorded answer from its files (activations within RESUME_ATOL of the recomputed ones),
    its saved maps are read back, the rest runs on the daemon and is written. (The opener,
    `commands.air_common.open_air_session`, has refused a session of format 1.)"""
    from host_learner.run_sources import RESUME_ATOL, LiveRuns, RecordedRuns, ResumingRuns

    reporter = reporter or Reporter(quiet=True)
    recording = Recording(session)
    live = LiveRuns(client, session, rate_hz=config.rate_hz,
                    max_fault_retries=config.max_fault_retries, reporter=reporter, operator=operator)
    return AirRunner(session, config, ResumingRuns(RecordedRuns(recording, atol=RESUME_ATOL), live),
                     AirLog(session, recording), reporter)


def format_1_air(session: Session, done: str) -> str:
    """Why an air session written in format 1 cannot be `done` ("resumed", "replayed")."""
    return (f"{session.root} is an air session written in format 1, which recorded its results "
            f"but not its runs as steps nor its maps: it cannot be {done} (rerun the experiment "
            "in a new folder; show and report read it)")
