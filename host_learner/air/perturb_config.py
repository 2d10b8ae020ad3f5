"""Settings of the perturbation experiment (no numpy: the command line shows the defaults
without importing it)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from host_learner.settings import SettingError, check, read, setting

#: Cycles of the return-map analysis (the paper's: after the return around cycle 11).
DEFAULT_WINDOW = (12, 20)
#: Fewest (S_k, S_k+1) pairs for the 2-unknowns-per-row return-map regression to have a
#: residual.
MIN_PAIRS = 3


@dataclass(frozen=True)
class StrikePlan:
    """Where and how hard the limb is struck.

    The strike lands in the last `window_ticks` ticks of the cycle before `cycle` (1-based),
    at a tick drawn uniformly in that window; its direction is `direction_deg` ± a uniform
    `direction_spread_deg` (0° = backward along the belt, 90° = up, the rig's convention).
    """

    impulse_ns: float = setting(0.05, "impulse of the strike, N·s", low=0.0, low_open=True,
                                flag="--impulse-ns", alias="--impulse",
                                metavar="N_S")
    direction_deg: float = setting(0.0, "mean direction of the strike, degrees (0 = backward along "
                                        "the belt, 90 = up)", flag="--direction-deg",
                                   alias="--direction", metavar="DEG")
    direction_spread_deg: float = setting(45.0, "each run's direction is uniform within ± this, "
                                                "degrees", low=0.0, high=180.0,
                                          flag="--direction-spread-deg",
                                          alias="--direction-spread", metavar="DEG")
    cycle: int = setting(10, "the strike lands at the end of the cycle before this one", low=2,
                         flag="--strike-cycle")
    window_ticks: int = setting(8, "the strike's tick is uniform over this many last ticks of "
                                   "that cycle", low=1, flag="--strike-window-ticks",
                                   alias="--strike-window", metavar="TICKS")

    def __post_init__(self) -> None:
        check(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StrikePlan:
        return read(cls, data)

    def window(self, cycle_samples: int) -> tuple[int, int]:
        """First and last tick at which the strike may land."""
        end = (self.cycle - 1) * cycle_samples - 1
        return end - self.window_ticks + 1, end


@dataclass(frozen=True)
class PerturbSettings:
    """The experiment's size and its analysis."""

    runs: int = setting(50, "independent struck runs (the paper's 50); the multipliers' interval "
                            "bootstraps over them", low=2)
    refinements: int = setting(10, "Task A attempts, each refining the map, before the strikes",
                               low=1)
    strike: StrikePlan = field(default_factory=StrikePlan)
    analysis_window: tuple[int, int] = setting(DEFAULT_WINDOW, "first and last cycle of the "
                                                               "return-map analysis", low=1,
                                               flag="--window", metavar=("FIRST", "LAST"))
    tolerance_deg: float = setting(1.0, "a run has returned once every later cycle stays within "
                                        "this of its steady cycle, degrees", low=0.0,
                                   low_open=True)
    bootstrap: int = setting(1000, "resamplings of the runs for the multipliers' 95 % intervals",
                             low=100)

    def __post_init__(self) -> None:
        check(self)
        first, last = self.analysis_window
        if first >= last:
            raise SettingError("analysis_window", self.analysis_window,
                               "needs FIRST < LAST (two cycles make one pair of the return map)")
        if first <= self.strike.cycle:
            raise SettingError("analysis_window", self.analysis_window,
                               f"the analysis must start after the struck cycle "
                               f"{self.strike.cycle} (e.g. {self.strike.cycle + 2} {last})")
        if self.runs * (last - first) < MIN_PAIRS:
            raise SettingError("runs", self.runs,
                               f"too few pairs for the regression ({self.runs * (last - first)} "
                               f"with window {first} {last}); needs at least {MIN_PAIRS}")

    def check_against(self, cycles: int, cycle_samples: int) -> None:
        """Refuse a plan the attempt cannot hold: `cycles` per run of `cycle_samples` ticks.
        (The struck cycle lies before the analysis window, so within the run too.)"""
        first, last = self.analysis_window
        if cycles < last:
            raise SettingError("cycles", cycles, f"fewer cycles than the analysis window "
                                                 f"{first} {last} needs (at least {last})")
        if self.strike.window_ticks > cycle_samples:
            raise SettingError("strike.window_ticks", self.strike.window_ticks,
                               f"must be 1..{cycle_samples} ticks (one cycle)")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PerturbSettings:
        """Inverse of `to_dict` (through JSON: the window back to a tuple)."""
        return read(cls, data)


#: The perturbation options of `g2p perturb` (beside the strike's, `STRIKE_OPTIONS`).
PERTURB_OPTIONS = ("runs", "refinements", "analysis_window", "tolerance_deg", "bootstrap")
STRIKE_OPTIONS = ("impulse_ns", "direction_deg", "direction_spread_deg", "cycle", "window_ticks")
