"""The reward-driven search of G2P, as a small state machine.

Exploration draws feature vectors uniformly in the bounds until an attempt's
reward crosses the threshold (or `max_explore` attempts, 100 as in the authors'
code, fail the run). Then
`exploit_attempts` attempts are drawn from N(F_best, σ²I), clipped to the bounds,
with σ = max(σ_min, (600 − R_best)/9000) — the authors' code; the printed
formula (b − R)/a is a typo. A better reward always replaces F_best, and the state remembers which inverse-map
version turned F_best into the activations that earned it (the best *controller*).

Randomness is explicit: `propose(rng)` takes the attempt's own generator, so a
resumed session that replays the same rewards draws exactly the same features.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from host_learner.cycle_shape import N_SPOKES
from host_learner.settings import SettingError, check, read, setting


@dataclass(frozen=True)
class SearchConfig:
    """Numbers of the search, defaults from the paper."""

    threshold_mm: float = setting(64.0, "reward that ends exploration, mm", flag="--threshold-mm",
                                  alias="--threshold")
    low: float = setting(0.1, "feature lower bound (treadmill task)", low=0.0, high=1.0,
                         low_open=True)
    high: float = setting(1.0, "feature upper bound", low=0.0, high=1.0, low_open=True)
    max_explore: int = setting(100, "exploration attempts before the run counts as failed "
                                    "(the authors' code)", low=1)
    exploit_attempts: int = setting(15, "exploitation attempts after the threshold is crossed",
                                    low=0, flag="--exploit")
    sigma_min: float = setting(0.03, "floor of the exploitation spread", low=0.0, low_open=True)
    sigma_a: float = setting(600.0, "σ = (a − R_best) / b: a, mm")
    sigma_b: float = setting(9000.0, "σ = (a − R_best) / b: b, mm", low=0.0, low_open=True)
    exploit: bool = setting(True, "exploit once the threshold is crossed; off (an ablation, the "
                                  "random-search baseline): keep exploring to max_explore",
                            flag="--exploitation")
    sigma_scale: float = setting(1.0, "factor on the exploitation spread σ (an ablation)", low=0.0,
                                 low_open=True)

    def __post_init__(self) -> None:
        check(self)
        if self.low >= self.high:
            raise SettingError("low", self.low, f"must lie below high ({self.high:g})")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SearchConfig:
        return read(cls, data)


def sigma(best_reward_mm: float, config: SearchConfig = SearchConfig()) -> float:
    """Exploitation spread for the best reward so far (× `sigma_scale`)."""
    return config.sigma_scale * max(config.sigma_min, (config.sigma_a - best_reward_mm) / config.sigma_b)


@dataclass
class SearchState:
    """Where the search is: phase, attempts so far, the best feature vector and reward."""

    phase: str = "explore"  #: explore, exploit, done (threshold run finished) or failed
    attempts: int = 0
    explore_attempts: int = 0
    exploit_done: int = 0
    best_reward_mm: float = float("-inf")
    best_features: list[float] | None = None
    best_map_version: int | None = None  #: map version that produced the best attempt's activations
    best_attempt: int | None = None  #: attempt number (1-based) of the best reward
    crossed_at: int | None = None  #: attempt number (1-based) that crossed the threshold

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SearchState:
        """Inverse of `to_dict`; states logged before the best controller was tracked read
        back with `best_map_version` and `best_attempt` unknown (None)."""
        return cls(**data)


@dataclass
class Search:
    """propose → (run the attempt) → record, until `finished`."""

    config: SearchConfig = field(default_factory=SearchConfig)
    state: SearchState = field(default_factory=SearchState)

    @property
    def finished(self) -> bool:
        return self.state.phase in ("done", "failed")

    def current_sigma(self) -> float | None:
        """σ of the next proposal (None while exploring)."""
        if self.state.phase != "exploit":
            return None
        return sigma(self.state.best_reward_mm, self.config)

    def propose(self, rng: np.random.Generator) -> np.ndarray:
        """The next feature vector (one length per spoke of the cycle, 10), drawn with the
        attempt's own generator."""
        cfg, st = self.config, self.state
        if self.finished:
            raise RuntimeError("the search has finished")
        if st.phase == "explore":
            return rng.uniform(cfg.low, cfg.high, N_SPOKES)
        assert st.best_features is not None
        centre = np.asarray(st.best_features)
        spread = sigma(st.best_reward_mm, cfg)
        return np.clip(centre + rng.normal(0.0, spread, N_SPOKES), cfg.low, cfg.high)

    def record(self, features: np.ndarray, reward_mm: float, map_version: int | None = None) -> None:
        """Account for one attempt's reward; may switch phase.

        Args:
            features: the attempt's feature vector (10,).
            reward_mm: its reward, mm.
            map_version: the inverse-map version that turned `features` into the attempt's
                activations (kept with the best, so the best controller can be replayed).
        """
        cfg, st = self.config, self.state
        st.attempts += 1
        if reward_mm > st.best_reward_mm:
            st.best_reward_mm = float(reward_mm)
            st.best_features = [float(f) for f in features]
            st.best_map_version = map_version
            st.best_attempt = st.attempts
        if st.phase == "explore":
            st.explore_attempts += 1
            crossed = reward_mm >= cfg.threshold_mm
            if crossed and st.crossed_at is None:
                st.crossed_at = st.attempts
            if crossed and cfg.exploit:
                st.phase = "exploit" if cfg.exploit_attempts > 0 else "done"
            elif st.explore_attempts >= cfg.max_explore:  # without exploiting: a crossing is done
                st.phase = "done" if st.crossed_at is not None else "failed"
        elif st.phase == "exploit":
            st.exploit_done += 1
            if st.exploit_done >= cfg.exploit_attempts:
                st.phase = "done"
