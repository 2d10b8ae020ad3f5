"""The treadmill experiment of G2P: babble, fit the inverse map, then the reward-driven search.

    babble → map 0
    for k = 1, 2, … until the search has finished:
        decide   the search proposes features; their cycle, through the map, gives activations
        run      the rig runs the activations (with feedback on, a feedback run of the map on
                 the cycle's kinematics); its log gives the reward
        record   the reward goes into the search, the log's pairs into the training data
        refine   the map is trained further on all data so far (map version k)
    replay the best features through the map that earned them, and through the last map

The step is written once. What answers its runs (`run_sources`: the daemon, a recording,
or the recording and then the daemon), what it writes or checks (`experiment_log`), and
whether a map version is trained or read back (`MapMaker`) are handed in, so the live
experiment, its resume and `g2p replay` all run this code. Lines marked `# [log]` and
`# [time]` are bookkeeping, not the algorithm.

Every random draw comes from a stream of the session seed (`host_learner.seeds`): the
babble (key 0), attempt k's features (key 1, k) and map version k's split and start
weights (key 2, k), so a resumed or replayed session draws exactly what the original did.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from host_learner.attempt_table import AttemptRecord
from host_learner.babble import babble_sequence
from host_learner.client import RigClient
from host_learner.dataset import Accumulator, kinematics_and_activations_from_log
from host_learner.experiment_log import SessionLog
from host_learner.map_config import MapConfig
from host_learner.operator import Operator
from host_learner.progress import Reporter
from host_learner.recording import Recording
from host_learner.run_sources import RunRequest, RunSource
from host_learner.search import Search, SearchState
from host_learner.seeds import BABBLE_KEY, FEATURE_KEY, TRAIN_KEY, derived_seed, generator
from host_learner.session import Session
from host_learner.trajectory import JointRange, attempt_activations, attempt_kinematics
from host_learner.treadmill_config import TreadmillConfig
from host_learner.treadmill_session import babble_origin

if TYPE_CHECKING:
    from host_learner.inverse_map import InverseMap, TrainingRecord

#: Labels of the two replays of the best features: through the map that earned the best
#: reward, and through the last map of the session.
REPLAYS = ("best_map", "final_map")


def attempt_rng(seed: int, attempt: int) -> np.random.Generator:
    """The generator of attempt `attempt` (1-based) of a session."""
    return generator(seed, FEATURE_KEY, attempt)


def training_seed(seed: int, version: int) -> int:
    """The split/initialisation seed of map version `version`."""
    return derived_seed(seed, TRAIN_KEY, version)


def babble_activations(seed: int, config: TreadmillConfig) -> np.ndarray:
    """The babble's N×3 activations of a session seed."""
    return babble_sequence(generator(seed, BABBLE_KEY), duration_s=config.babble_s,
                           rate_hz=config.rate_hz, start=config.babble_start)


class MapMaker:
    """Trains map versions; with `stored`, a version that session has saved already is read
    back instead (a resume: the same weights, without the training time)."""

    def __init__(self, config: MapConfig, reporter: Reporter, stored: Session | None = None) -> None:
        self.config = config
        self.report = reporter
        self.stored = stored

    def first(self, kin: np.ndarray, act: np.ndarray, *, seed: int,
              joint_range: JointRange) -> tuple[InverseMap, TrainingRecord]:
        """Map 0, fitted to the babble's pairs."""
        saved = self._saved(0)
        if saved is not None:
            return saved
        from host_learner.inverse_map import InverseMap

        inverse_map, record = InverseMap.fit(kin, act, config=self.config, seed=seed,
                                             on_epoch=self.report.training("training map 0"))
        inverse_map.joint_range = joint_range
        return inverse_map, record

    def refine(self, current: InverseMap, version: int, data: Accumulator, *,
               seed: int) -> tuple[InverseMap, TrainingRecord]:
        """Map `version`: `current` trained further (warm start) on all the data."""
        saved = self._saved(version)
        if saved is not None:
            return saved
        record = current.refine(data.kinematics, data.activations, seed=seed,
                                on_epoch=self.report.training(f"refining map {version}"))
        return current, record

    def _saved(self, version: int) -> tuple[InverseMap, TrainingRecord] | None:
        return None if self.stored is None else self.stored.saved_map(version)


class TreadmillExperiment:
    """One session's experiment: `run()` goes from wherever the session is to its end."""

    def __init__(self, session: Session, config: TreadmillConfig, runs: RunSource,
                 log: SessionLog, maps: MapMaker) -> None:
        self.session = session
        self.config = config
        self.runs = runs
        self.log = log
        self.maps = maps
        self.search = Search(config.search, SearchState())
        self.data = Accumulator(config.drop_fraction)
        self.map: InverseMap | None = None
        self.map_version = 0  #: version of `self.map`
        self.joint_range: JointRange | None = None

    # -- the whole experiment ----------------------------------------------------------

    def run(self) -> SearchState:
        """Babble, then attempts until the search has finished, then the replays of the best."""
        self.babble()
        while not self.search.finished:
            self.attempt(self.search.state.attempts + 1)
        self.replay_best()
        self.log.finished(self.search.state)
        return self.search.state

    # -- babbling ------------------------------------------------------------------------

    def babble(self) -> None:
        """Babble, and fit map 0 to the babble."""
        cfg = self.config
        seed, run_id = babble_origin(self.session, self.log.recording.babble_run)
        acts = babble_activations(seed, cfg)
        if self.log.recording.babble_run is None:
            self.log.report.line(f"babbling: {len(acts)} ticks ({cfg.babble_s:.0f} s at "
                                 f"{cfg.rate_hz:g} Hz) as run {run_id}")  # [log]
        answer = self.runs.run(RunRequest(0, run_id, acts, cfg.babble_scene))
        self.log.babble_run(answer.result, n_rows=len(acts), seed=seed, run_s=answer.run_s)  # [log]
        columns = answer.result.columns
        kin, act = self._pairs(columns)
        self.data.add_babble(kin, act)
        self.joint_range = JointRange.from_angles(columns["hip_deg"], columns["knee_deg"])
        t0 = time.monotonic()  # [time]
        self.map, record = self.maps.first(kin, act, seed=training_seed(seed, 0),
                                           joint_range=self.joint_range)
        if self.map.joint_range is None:  # maps saved before the range was stored with them
            self.map.joint_range = self.joint_range
        self.log.babble_map(self.map, record, self.joint_range, self.data,
                            time.monotonic() - t0)  # [log]

    # -- one attempt ---------------------------------------------------------------------

    def attempt(self, k: int) -> None:
        """The G2P step: decide → run → record → refine."""
        assert self.map is not None and self.joint_range is not None
        cfg = self.config
        t0 = time.monotonic()  # [time]
        # decide: features from the search (the run's activations come from the map)
        phase, sigma = self.search.state.phase, self.search.current_sigma()
        features = self.search.propose(attempt_rng(self.session.seed, k))
        controller = self.map_version
        self.log.decision(k, {"phase": phase, "sigma": sigma, "features": features,
                              "controller_map_version": controller})  # [log]
        # run
        answer = self.runs.run(self._request(k, f"{self.session.name}-a{k:03d}", features, self.map))
        result = answer.result
        self.log.run(result)  # [log]
        # record
        self.search.record(features, result.reward_mm, map_version=controller)
        self.data.add_attempt(*self._pairs(result.columns))
        # refine (unless the ablation keeps map 0 throughout)
        t_refine = time.monotonic()  # [time]
        if cfg.refine:
            self.map, fit = self.maps.refine(self.map, k, self.data,
                                             seed=training_seed(self.session.seed, k))
            self.map_version, epochs = k, fit.epochs
        else:
            fit, epochs = self.map.history[-1], 0
        now = time.monotonic()  # [time]
        st = self.search.state
        self.log.attempt(AttemptRecord(
            attempt=k, run_id=result.run_id, phase=phase, features=[float(f) for f in features],
            reward_mm=result.reward_mm, mean_power_w=result.mean_power_w,
            best_reward_mm=st.best_reward_mm, sigma=sigma, controller_map_version=controller,
            map_version=self.map_version, refine_epochs=epochs, val_mse=fit.val_mse,
            run_s=answer.run_s,
            refine_s=now - t_refine, turnaround_s=now - t0 - answer.run_s, faults=answer.faults),
            st, self.data, self.map)  # [log]

    # -- the best controller, replayed ---------------------------------------------------

    def replay_best(self) -> None:
        """Run the best features once through the map that earned the best reward and once
        through the final map (evaluation only: not added to the training data)."""
        st = self.search.state
        if st.best_features is None or st.best_map_version is None or self.joint_range is None:
            return
        for label, version in zip(REPLAYS, (st.best_map_version, self.map_version), strict=True):
            inverse_map = self.map if version == self.map_version else self.session.load_map(version)
            assert inverse_map is not None
            run_id = f"{self.session.name}-replay-{label.replace('_', '-')}"
            answer = self.runs.run(self._request(-1, run_id, np.asarray(st.best_features),
                                                 inverse_map, retry=False))
            self.log.replay(label, answer.result, map_version=version, state=st)  # [log]

    def _request(self, step: int, run_id: str, features: np.ndarray, inverse_map: InverseMap,
                 *, retry: bool = True) -> RunRequest:
        """The run of `features`' cycle through `inverse_map`: its activations, and with the
        config's feedback on, the feedback run of the map on the cycle's kinematics."""
        cfg = self.config
        assert self.joint_range is not None
        acts = attempt_activations(features, inverse_map, self.joint_range, cfg.rate_hz, cfg.cycles,
                                   cfg.cycle)
        feedback = None
        if cfg.feedback.pid is not None:
            from host_learner.feedback import feedback_run

            desired = attempt_kinematics(features, self.joint_range, cfg.rate_hz, cfg.cycles, cfg.cycle)
            feedback = feedback_run(inverse_map, desired, cfg.feedback, cfg.rate_hz)
        return RunRequest(step, run_id, acts, cfg.scene, retry=retry, feedback=feedback)

    def _pairs(self, columns: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(kinematics, activations) training pairs of one run log, with the session's lag."""
        return kinematics_and_activations_from_log(columns, self.config.rate_hz,
                                                   lag_ticks=self.config.lag_ticks)


def live_experiment(client: RigClient, session: Session, config: TreadmillConfig,
                    reporter: Reporter | None = None,
                    operator: Operator | None = None) -> TreadmillExperiment:
    """The experiment against a daemon, from wherever `session` is: the steps it has
    recorded are recomputed and checked (maps read back, runs from its files, activations
    within RESUME_ATOL), the rest run on the daemon and are written."""
    from host_learner.run_sources import RESUME_ATOL, LiveRuns, RecordedRuns, ResumingRuns

    reporter = reporter or Reporter(quiet=True)
    recording = Recording(session)
    live = LiveRuns(client, session, rate_hz=config.rate_hz,
                    max_fault_retries=config.max_fault_retries, reporter=reporter, operator=operator)
    runs = ResumingRuns(RecordedRuns(recording, atol=RESUME_ATOL), live)
    log = SessionLog(session, recording, reporter, threshold_mm=config.search.threshold_mm)
    return TreadmillExperiment(session, config, runs, log, MapMaker(config.map, reporter, session))
