"""Safety owned by the daemon (docs/design.md §4): validation and clamping before anything moves,
and the per-tick guard that turns dangerous readings into a recorded fault."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pi_controller.errors import RigFault
from pi_controller.rig import N_MOTORS, Sample
from protocol.columns import FLAG_HIP_INVALID, FLAG_KNEE_INVALID, FLAG_OVERCURRENT
from protocol.errors import ErrorCode, ProtocolError


def validate_activations(activations: object, max_ticks: int) -> np.ndarray:
    """Return the sequence as float64 N×3 or raise ProtocolError naming the problem.

    Checks: a numeric array, shape N×3 with N ≥ 1, N ≤ max_ticks, finite, within [0, 1].
    """
    if not isinstance(activations, np.ndarray):
        raise ProtocolError(ErrorCode.BAD_ACTIVATIONS, "activations must be an array")
    if activations.dtype.kind not in "fiu":
        raise ProtocolError(
            ErrorCode.BAD_ACTIVATIONS, f"activations must be numeric, got dtype {activations.dtype}"
        )
    if activations.ndim != 2 or activations.shape[1] != N_MOTORS or activations.shape[0] == 0:
        raise ProtocolError(
            ErrorCode.BAD_ACTIVATIONS,
            f"activations must have shape N×{N_MOTORS} with N ≥ 1, got {activations.shape}",
        )
    if activations.shape[0] > max_ticks:
        raise ProtocolError(
            ErrorCode.TOO_LONG,
            f"{activations.shape[0]} ticks is over the maximum run length of {max_ticks}",
            {"n_ticks": int(activations.shape[0]), "max_ticks": max_ticks},
        )
    arr = activations.astype(np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ProtocolError(
            ErrorCode.BAD_ACTIVATIONS, f"activations[{row}, {col}] is not finite ({arr[row, col]})",
            {"row": int(row), "col": int(col)},
        )
    outside = (arr < 0.0) | (arr > 1.0)
    if outside.any():
        row, col = np.argwhere(outside)[0]
        raise ProtocolError(
            ErrorCode.BAD_ACTIVATIONS,
            f"activations[{row}, {col}] = {arr[row, col]} is outside [0, 1]",
            {"row": int(row), "col": int(col), "value": float(arr[row, col])},
        )
    return arr


def clamp(activations: np.ndarray, low: float, high: float) -> tuple[np.ndarray, np.ndarray]:
    """Clamp into the tension band; return (applied, per-tick clamped mask)."""
    applied = np.clip(activations, low, high)
    return applied, np.any(applied != activations, axis=1)


@dataclass(frozen=True)
class SafetyLimits:
    """Per-tick limits; a violation aborts the run with a fault."""

    hip_deg: tuple[float, float] = (-135.0, 135.0)  #: hip soft limits, degrees
    knee_deg: tuple[float, float] = (-160.0, 160.0)  #: knee soft limits, degrees
    max_encoder_failures: int = 5  #: consecutive bad reads of one joint before a fault
    max_jump_deg: float = 45.0  #: a larger change between ticks counts as a bad read, degrees
    max_power_w: float = 30.0  #: per-motor electrical power limit, W


class SafetyGuard:
    """Checks every sample of a run; raises RigFault on a violation."""

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self._failures = [0, 0]
        self._last: list[float | None] = [None, None]

    def check(self, sample: Sample, tick: int) -> None:
        """Raise RigFault if `sample` (the reading of tick `tick`) ends the run.

        Runs every tick, so it is written out joint by joint and motor by motor, building
        no tuples or lists on the common path (~0.5 µs a tick against ~0.9 µs in a loop).
        A NaN power reading is not over the limit; the other motors' still count.
        """
        lim = self.limits
        flags = sample.flags
        self._check_joint(0, "hip", sample.hip_deg, flags & FLAG_HIP_INVALID, lim.hip_deg, tick)
        self._check_joint(1, "knee", sample.knee_deg, flags & FLAG_KNEE_INVALID, lim.knee_deg,
                          tick)
        power, limit = sample.power_w, lim.max_power_w
        if flags & FLAG_OVERCURRENT or power[0] > limit or power[1] > limit or power[2] > limit:
            over = [m for m in range(N_MOTORS) if power[m] > limit]
            which = ", ".join(f"m{m} {power[m]:.1f} W" for m in over) or "flagged"
            raise RigFault("overcurrent", f"over-current at tick {tick}: {which}")

    def _check_joint(self, j: int, name: str, value: float, invalid: int,
                     limits: tuple[float, float], tick: int) -> None:
        """One joint's reading (degrees): a bad read (flagged, non-finite, or a jump of more
        than max_jump_deg from the last good one) counts towards the encoder fault; a good
        one resets the count and must lie within the soft `limits`."""
        last = self._last[j]
        if invalid or not math.isfinite(value) or (
                last is not None and abs(value - last) > self.limits.max_jump_deg):
            self._failures[j] += 1
            if self._failures[j] >= self.limits.max_encoder_failures:
                raise RigFault(
                    "encoder_failure",
                    f"{name} encoder: {self._failures[j]} consecutive bad reads at tick {tick}",
                )
            return
        self._failures[j] = 0
        self._last[j] = value
        lo, hi = limits
        if not lo <= value <= hi:
            raise RigFault(
                "joint_limit",
                f"{name} at {value:.1f}° is outside its soft limits [{lo}, {hi}] at tick {tick}",
            )
