"""Closed-loop runs from the host's side (docs/protocol.md §8.1): the `feedback` run option
built from an inverse map, the desired kinematics and the session's FeedbackSettings
(host_learner.feedback_config).

With feedback on, a run that would send the map's open-loop activations on desired
kinematics sends a feedback run instead: the same activations (clipped into [0, 1], the
protocol's `activations`, not driven), and the map, the desired rows, the gains and the
delay, so the daemon's loop commands map(desired + PID correction) every tick.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from host_learner.feedback_config import FeedbackSettings

if TYPE_CHECKING:
    from host_learner.inverse_map import InverseMap

#: The map's arrays in the order the option's digest takes them (`g2p export --format npz`'s names).
MAP_ARRAYS = ("w1", "w2", "x_min", "x_max", "y_min", "y_max")


@dataclass(frozen=True)
class FeedbackRun:
    """One feedback run's option: the map's arrays, the desired rows and the controller."""

    arrays: dict[str, np.ndarray]  #: MAP_ARRAYS, float64
    desired: np.ndarray  #: N×6 desired kinematics, deg, deg/s, deg/s²
    p: float  #: dimensionless
    i: float  #: 1/s
    d: float  #: s
    delay_ticks: int

    def option(self) -> dict[str, Any]:
        """`start_run.options.feedback`."""
        return {"map": dict(self.arrays), "desired": self.desired, "p": self.p, "i": self.i,
                "d": self.d, "delay_ticks": self.delay_ticks}

    def record(self) -> dict[str, Any]:
        """What the daemon's journal keeps of the option (docs/protocol.md §8.1) and the
        session records of the run: {sha256, hidden, p, i, d, delay_ticks}."""
        digest = hashlib.sha256()
        for array in (*(self.arrays[name] for name in MAP_ARRAYS), self.desired):
            digest.update(repr(array.shape).encode())
            digest.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
        digest.update(repr((self.p, self.i, self.d, self.delay_ticks)).encode())
        return {"sha256": digest.hexdigest(), "hidden": int(self.arrays["w1"].shape[0]),
                "p": self.p, "i": self.i, "d": self.d, "delay_ticks": self.delay_ticks}


def feedback_run(inverse_map: InverseMap, desired: np.ndarray, settings: FeedbackSettings,
                 rate_hz: float) -> FeedbackRun:
    """The feedback run of `inverse_map` on `desired` (N×6) under `settings` (feedback on)
    at `rate_hz` (Hz, for the delay's ticks)."""
    assert settings.pid is not None
    arrays = {"w1": inverse_map.w1, "w2": inverse_map.w2, **inverse_map.scalers}
    p, i, d = settings.pid
    return FeedbackRun({name: arrays[name].detach().numpy().astype(np.float64) for name in MAP_ARRAYS},
                       np.ascontiguousarray(desired, dtype=np.float64), p, i, d,
                       settings.ticks(rate_hz))
