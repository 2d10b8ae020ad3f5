"""The treadmill experiment's settings, as session.json stores them (no torch here, so
command lines and sweeps can build and compare settings without importing it)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from host_learner.babble import BABBLE_STARTS
from host_learner.cycle_shape import CycleShape
from host_learner.feedback_config import FeedbackSettings
from host_learner.map_config import DEFAULT_LAG_TICKS, MapConfig
from host_learner.profiles import PROFILE_NAMES
from host_learner.search import SearchConfig
from host_learner.settings import check, read, setting

#: The cycle of sessions recorded before the cycle became a setting.
LEGACY_CYCLE = CycleShape(direction="hip_cos", range_fraction=(1.0, 1.0), smoothing_window=8)


@dataclass(frozen=True)
class TreadmillConfig:
    """The experiment's settings (stored in session.json)."""

    profile: str = setting("default", "settings profile: default (this project's) or authors (the "
                                      "choices of the authors' published code where ours depart; "
                                      "docs/departures.md)", choices=PROFILE_NAMES)
    babble_s: float = setting(300.0, "babbling duration, s", low=0.0, low_open=True)
    babble_start: str = setting("drawn", "the babble's first level: drawn like the rest, or "
                                         "lowest (every motor at the minimum tension until its "
                                         "first jump, as the authors' code)",
                                choices=BABBLE_STARTS)
    rate_hz: float = setting(78.0, "loop rate the activations are computed for, Hz", low=0.0,
                             low_open=True)
    cycles: int = setting(20, "cycles per attempt", low=1)
    drop_fraction: float = setting(0.25, "transient dropped from each attempt before refinement, "
                                         "a fraction of its rows", low=0.0, high=0.95)
    lag_ticks: int = setting(DEFAULT_LAG_TICKS, "ticks from an activation to the kinematics it is "
                                                "paired with for training", low=0, metavar="N")
    max_fault_retries: int = setting(2, "retries of a faulted attempt (same activations, new "
                                        "run_id)", low=0)
    scene: str | None = setting("treadmill", "run option `scene` of attempts, sent only if offered")
    babble_scene: str | None = setting("air", "scene of the babble (the paper babbled in the air)")
    refine: bool = setting(True, "refine the map after every attempt; off (an ablation): map 0 "
                                 "drives every attempt")
    cycle: CycleShape = field(default_factory=CycleShape)
    search: SearchConfig = field(default_factory=SearchConfig)
    map: MapConfig = field(default_factory=MapConfig)
    #: open loop (the default) or feedback runs for the attempts and the replays of the best
    feedback: FeedbackSettings = field(default_factory=FeedbackSettings)

    def __post_init__(self) -> None:
        check(self)
        self.feedback.check_rate(self.rate_hz)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "cycle": self.cycle.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TreadmillConfig:
        """The settings a session recorded. Sessions written before the lag existed paired
        each activation with the angles read at the start of its tick; resuming one must
        rebuild the same data (lag 0). Likewise sessions from before the cycle settings ran
        the cycle LEGACY_CYCLE describes. A babble-only session records its kind beside
        the same settings."""
        data = {"lag_ticks": 0, "cycle": LEGACY_CYCLE.to_dict(), **data}
        return read(cls, data, ignore=("kind",))
