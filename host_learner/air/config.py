"""Settings shared by the air experiments (no numpy, scipy or torch: the command line shows
the defaults without importing them)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from host_learner.air.perturb_config import PerturbSettings
from host_learner.babble import BABBLE_STARTS
from host_learner.cycle_shape import CycleShape
from host_learner.feedback_config import FeedbackSettings
from host_learner.map_config import DEFAULT_LAG_TICKS, MapConfig
from host_learner.profiles import PROFILE_NAMES
from host_learner.settings import SettingError, check, read, setting

#: Hip and knee limits of the simulated rig (sim_bridge SimParams defaults), degrees; a real
#: rig's are given on the command line (`--joint-limits`).
SIM_JOINT_LIMITS_DEG = ((-60.0, 60.0), (-110.0, 10.0))
#: The cycle of the air experiments (see AirConfig.cycle): the treadmill's.
AIR_CYCLE = CycleShape()


@dataclass(frozen=True)
class AirConfig:
    """Settings every air experiment shares (stored in session.json)."""

    profile: str = setting("default", "settings profile: default (this project's) or authors (the "
                                      "choices of the authors' published code where ours depart; "
                                      "docs/departures.md)", choices=PROFILE_NAMES)
    babble_s: float = setting(300.0, "babbling duration, s", low=0.0, low_open=True)
    babble_start: str = setting("drawn", "the babble's first level: drawn like the rest, or "
                                         "lowest (every motor at the minimum tension until its "
                                         "first jump, as the authors' code)",
                                choices=BABBLE_STARTS)
    rate_hz: float = setting(78.0, "loop rate, Hz", low=0.0, low_open=True)
    cycles: int = setting(20, "cycles per attempt", low=1)
    feature_low: float = setting(0.2, "lower bound of the random features (the paper's free "
                                      "movements)", low=0.0, high=1.0, low_open=True)
    feature_high: float = setting(0.8, "upper bound of the random features", low=0.0, high=1.0,
                                  low_open=True)
    drop_fraction: float = setting(0.25, "transient dropped from each attempt, for training and "
                                         "the m.s.e., a fraction of its rows", low=0.0, high=0.95)
    lag_ticks: int = setting(DEFAULT_LAG_TICKS, "ticks from an activation to the kinematics it is "
                                                "paired with (measure a new rig with g2p lag-scan)",
                             low=0, metavar="N")
    scene: str = setting("air", "run option `scene`, sent if the rig offers scenes")
    max_fault_retries: int = setting(2, "retries of a run that faulted (same activations, new "
                                        "run_id)", low=0)
    cycle: CycleShape = field(default_factory=lambda: AIR_CYCLE)
    """How features become a cycle: the treadmill's, smoothing window 4 included (8 until
    the pinned evaluation of docs/results.md; sessions recorded before keep theirs)."""
    map: MapConfig = field(default_factory=MapConfig)
    #: open loop (the default) or a feedback run for every movement on desired kinematics
    feedback: FeedbackSettings = field(default_factory=FeedbackSettings)

    def __post_init__(self) -> None:
        check(self)
        self.feedback.check_rate(self.rate_hz)
        if self.feature_low >= self.feature_high:
            raise SettingError("feature_low", self.feature_low,
                               f"inverted or empty: must lie below feature_high "
                               f"({self.feature_high:g})")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AirConfig:
        """The settings a session recorded: its `config` holds these fields beside the
        experiment's own (kind, replicates, …; `ExperimentSettings`), which are left out
        here. A field the session lacks was recorded before it existed and takes its
        default."""
        return read(cls, data, ignore=set(data) - {f.name for f in fields(cls)})


#: The options every air command takes for the shared settings (and with trajectories of
#: random features, `FEATURE_OPTIONS`).
AIR_OPTIONS = ("profile", "babble_s", "babble_start", "lag_ticks")
FEATURE_OPTIONS = ("cycles",)
#: Fewest Task A replicates whose boxplots have quartiles worth drawing.
MIN_BOX_REPLICATES = 5


@dataclass(frozen=True)
class SingleSettings:
    """Task A: one random trajectory, refined after every attempt."""

    replicates: int = setting(1, f"independent replicates (1, or ≥ {MIN_BOX_REPLICATES} for "
                                 "boxplots; the paper used 50)", low=1)
    attempts: int = setting(5, "attempts, each followed by a refinement", low=2)
    trajectory: str = setting("random", "random: features drawn for each replicate within the "
                                        "feature bounds; authors: the fixed features of the "
                                        "authors' hardware code, in every replicate",
                              choices=("random", "authors"))
    shared_babble: bool = setting(False, "one babble and map 0 for every replicate, as the "
                                         "authors' replicates shared one (so does "
                                         "--babble-session)")
    error: str = setting("mean", "an attempt's error: mean: m.s.e. over both joints after the "
                                 "first quarter (the transient); authors: each joint's m.s.e. "
                                 "over the second half, summed over the joints, as the authors' "
                                 "hardware code measures it", choices=("mean", "authors"),
                         flag="--task-a-error")

    def __post_init__(self) -> None:
        check(self)
        if 1 < self.replicates < MIN_BOX_REPLICATES:
            raise SettingError("replicates", self.replicates,
                               f"boxplots need at least {MIN_BOX_REPLICATES} replicates (or use "
                               "1 for a single run)")


@dataclass(frozen=True)
class GeneralizeSettings:
    """Task B: refine over `train` trajectories, test on `test` unseen ones."""

    train: int = setting(30, "training trajectories (a map refined on none is the babble map)",
                         low=1)
    test: int = setting(30, "unseen test trajectories (two at least, for a histogram)", low=2)


@dataclass(frozen=True)
class CoverageSettings:
    """Where babbling went, against the rig's joint limits."""

    joint_limits_deg: tuple[tuple[float, float], tuple[float, float]] = setting(
        SIM_JOINT_LIMITS_DEG, "the rig's hip and knee limits, degrees")

    def __post_init__(self) -> None:
        check(self)
        check_limits(self.joint_limits_deg)


@dataclass(frozen=True)
class TrackSettings:
    """Trajectory files, each run `repeats` times through the babble-only map."""

    trajectories: tuple[str, ...] = setting((), "trajectory files (resolved paths)")
    repeats: int = setting(5, "runs of each trajectory", low=1)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class PerturbExperimentSettings:
    """The perturbation experiment: its plan, recorded under `perturb`."""

    perturb: PerturbSettings = field(default_factory=PerturbSettings)


def check_limits(limits: tuple[tuple[float, float], tuple[float, float]]) -> None:
    """Each joint's lower limit below its upper (SettingError)."""
    for joint, (low, high) in zip(("hip", "knee"), limits, strict=True):
        if not low < high:
            raise SettingError("joint_limits_deg", limits,
                               f"the {joint}'s lower limit {low:g} must be below its upper "
                               f"limit {high:g}")


