"""The controller of a feedback run (docs/protocol.md §8.1): the inverse map in numpy, PID on
the joint angles, run by the loop every tick.

A feedback run carries, in `start_run.options.feedback`, the inverse map as `g2p export
--format npz` writes it (`w1`, `w2`, `x_min`, `x_max`, `y_min`, `y_max`), the desired
kinematics (N×6, the map's input rows q1, q̇1, q̈1, q2, q̇2, q̈2 in deg, deg/s, deg/s²), the
gains and an injected sensor delay. Each tick k the controller takes the joint angles read
`delay_ticks` ticks earlier, forms the error e = q_des[k] − q_seen (deg, per joint), its
integral ∫e (deg·s, clamped so that |I·∫e| ≤ FEEDBACK_INTEGRAL_LIMIT_DEG) and its
derivative ė (deg/s, backward difference), and adds

    P·e + I·∫e + D·ė        (P dimensionless, I in 1/s, D in s: degrees)

to the two angle inputs of the desired row; the velocities and accelerations go in as
desired. The map of that row is the commanded activation, which the loop clamps into the
tension band like any run's. Before the first delayed reading has arrived the error is 0:
the run is open loop for its first `delay_ticks` ticks.

`parse_feedback` is the check of the option before the run starts (one `bad_option` naming
the field); `Controller` is the per-tick state, which raises `RigFault("feedback_nonfinite")`
for a non-finite error or output.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from pi_controller.errors import RigFault
from pi_controller.rig import FeatureSpec, RigCapabilities
from pi_controller.safety import SafetyLimits
from protocol.errors import ErrorCode, ProtocolError
from protocol.limits import (
    FEEDBACK_D_MAX_S,
    FEEDBACK_I_MAX_PER_S,
    FEEDBACK_INTEGRAL_LIMIT_DEG,
    FEEDBACK_MAX_DELAY_TICKS,
    FEEDBACK_MAX_HIDDEN,
    FEEDBACK_P_MAX,
)

#: The option's name in start_run.options and hello.features.
OPTION = "feedback"
#: The map's arrays, as `g2p export --format npz` names them.
MAP_ARRAYS = ("w1", "w2", "x_min", "x_max", "y_min", "y_max")
N_INPUTS = 6  #: q1, q̇1, q̈1, q2, q̇2, q̈2
N_OUTPUTS = 3  #: activations of m0, m1, m2
#: Where the hip (q1) and knee (q2) angles sit in a map input row: what the PID adjusts.
HIP_INPUT, KNEE_INPUT = 0, 3
#: The authors' gains: P (dimensionless), I (1/s), D (s).
DEFAULT_GAINS = {"p": 4.0, "i": 5.0, "d": 0.05}
#: Upper bound of each gain (the lower bound is 0).
GAIN_MAX = {"p": FEEDBACK_P_MAX, "i": FEEDBACK_I_MAX_PER_S, "d": FEEDBACK_D_MAX_S}
KEYS = ("map", "desired", "p", "i", "d", "delay_ticks")

FEEDBACK_FEATURE = FeatureSpec(
    "map",
    "a feedback run: the loop commands map(desired + PID correction) every tick instead of "
    "the activations. {map: {w1, w2, x_min, x_max, y_min, y_max} as g2p export --format npz "
    "writes them, desired: N×6 (q1, q̇1, q̈1, q2, q̇2, q̈2 in deg, deg/s, deg/s²), "
    f"p (0..{FEEDBACK_P_MAX:g}, default 4), i (1/s, 0..{FEEDBACK_I_MAX_PER_S:g}, default 5), "
    f"d (s, 0..{FEEDBACK_D_MAX_S:g}, default 0.05), delay_ticks (0..{FEEDBACK_MAX_DELAY_TICKS}, "
    "default 0)}; the correction P·e + I·∫e + D·ė (deg) adjusts the two angle inputs "
    "(docs/protocol.md §8.1)")


def with_feedback(caps: RigCapabilities) -> RigCapabilities:
    """A rig's capabilities with the daemon's own run feature added: feedback runs are the
    loop's, so every rig has them."""
    return dataclasses.replace(caps, features={**caps.features, OPTION: FEEDBACK_FEATURE})


def _refuse(field: str, problem: str) -> ProtocolError:
    return ProtocolError(ErrorCode.BAD_OPTION, f"options.{field}: {problem}",
                         {"option": OPTION, "field": field})


@dataclass(frozen=True)
class MapWeights:
    """The inverse map: u = 2 (x − x_min)/(x_max − x_min) − 1, h = tanh(w1 · [u; 1]),
    v = w2 · [h; 1], activations = (v + 1)(y_max − y_min)/2 + y_min (docs/formats.md)."""

    w1: np.ndarray  #: hidden × 7, last column the bias
    w2: np.ndarray  #: 3 × hidden + 1, last column the bias
    x_min: np.ndarray  #: (6,) input range, deg, deg/s, deg/s²
    x_max: np.ndarray
    y_min: np.ndarray  #: (3,) output range, activation fractions
    y_max: np.ndarray

    def evaluate(self, rows: np.ndarray) -> np.ndarray:
        """Activations (N×3) of input rows (N×6)."""
        u = 2.0 * (rows - self.x_min) / (self.x_max - self.x_min) - 1.0
        h = np.tanh(u @ self.w1[:, :-1].T + self.w1[:, -1])
        v = h @ self.w2[:, :-1].T + self.w2[:, -1]
        return (v + 1.0) * (self.y_max - self.y_min) / 2.0 + self.y_min


@dataclass(frozen=True)
class Feedback:
    """A checked feedback option: the map, the desired rows and the controller's settings."""

    weights: MapWeights
    desired: np.ndarray  #: N×6, deg, deg/s, deg/s²
    p: float  #: proportional gain, dimensionless
    i: float  #: integral gain, 1/s
    d: float  #: derivative gain, s
    delay_ticks: int  #: ticks between a reading and its use by the controller

    def record(self) -> dict[str, Any]:
        """What the journal keeps in place of the arrays (meta.json `options.feedback`),
        the key by which a re-sent run is recognised: a sha256 over every array's shape
        and float64 bytes, the gains and the delay."""
        digest = hashlib.sha256()
        for array in (*(getattr(self.weights, name) for name in MAP_ARRAYS), self.desired):
            digest.update(repr(array.shape).encode())
            digest.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
        digest.update(repr((self.p, self.i, self.d, self.delay_ticks)).encode())
        return {"sha256": digest.hexdigest(), "hidden": int(self.weights.w1.shape[0]),
                "p": self.p, "i": self.i, "d": self.d, "delay_ticks": self.delay_ticks}


def _array(value: object, field: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A finite float64 array of `shape` (None: any length), or a refusal naming `field`."""
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiu":
        raise _refuse(field, "must be a numeric array")
    if value.ndim != len(shape) or any(want is not None and got != want
                                       for got, want in zip(value.shape, shape, strict=True)):
        wanted = "×".join("N" if n is None else str(n) for n in shape)
        raise _refuse(field, f"must have shape {wanted}, got {value.shape}")
    array = value.astype(np.float64)
    bad = np.argwhere(~np.isfinite(array))
    if len(bad):
        raise _refuse(field, f"is not finite at {tuple(int(i) for i in bad[0])}")
    return array


def _map(value: object) -> MapWeights:
    if not isinstance(value, dict):
        raise _refuse("feedback.map", "must be a map of the arrays " + ", ".join(MAP_ARRAYS))
    for name in [*MAP_ARRAYS, *value]:
        if name not in value or name not in MAP_ARRAYS:
            problem = "is missing" if name not in value else "is not one of " + ", ".join(MAP_ARRAYS)
            raise _refuse(f"feedback.map.{name}", problem)
    w1 = _array(value["w1"], "feedback.map.w1", (None, N_INPUTS + 1))
    hidden = w1.shape[0]
    if not 1 <= hidden <= FEEDBACK_MAX_HIDDEN:
        raise _refuse("feedback.map.w1", f"has {hidden} hidden units, outside 1..{FEEDBACK_MAX_HIDDEN}")
    w2 = _array(value["w2"], "feedback.map.w2", (N_OUTPUTS, hidden + 1))
    ranges = {name: _array(value[name], f"feedback.map.{name}", (n,)) for name, n in
              (("x_min", N_INPUTS), ("x_max", N_INPUTS), ("y_min", N_OUTPUTS), ("y_max", N_OUTPUTS))}
    flat = np.flatnonzero(ranges["x_max"] <= ranges["x_min"])
    if len(flat):
        raise _refuse("feedback.map.x_max", f"must be above x_min in every column (column {flat[0]})")
    return MapWeights(w1, w2, **ranges)


def _number(value: object, field: str, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _refuse(field, f"must be a number, got {type(value).__name__}")
    if not (math.isfinite(value) and 0.0 <= value <= high):
        raise _refuse(field, f"{value} is outside 0..{high:g}")
    return float(value)


def parse_feedback(value: object, n_ticks: int, joints: SafetyLimits) -> Feedback:
    """Check `options.feedback` of a run of `n_ticks` ticks: a ProtocolError (`bad_option`,
    `details.field` naming the part at fault) for a wrong key, a map of the wrong shape or
    with a non-finite weight, desired rows of the wrong shape, non-finite or with angles
    outside the soft limits `joints`, a gain or delay out of bounds, or a map whose output
    on the desired rows is not finite."""
    if not isinstance(value, dict):
        raise _refuse("feedback", "must be a map")
    for name in value:
        if name not in KEYS:
            raise _refuse(f"feedback.{name}", "is not one of " + ", ".join(KEYS))
    if "map" not in value or "desired" not in value:
        raise _refuse("feedback.map" if "map" not in value else "feedback.desired", "is missing")
    weights = _map(value["map"])
    desired = _array(value["desired"], "feedback.desired", (None, N_INPUTS))
    if len(desired) != n_ticks:
        raise _refuse("feedback.desired", f"has {len(desired)} rows; the activations have {n_ticks}")
    for column, name, (low, high) in ((HIP_INPUT, "hip", joints.hip_deg),
                                      (KNEE_INPUT, "knee", joints.knee_deg)):
        outside = np.flatnonzero((desired[:, column] < low) | (desired[:, column] > high))
        if len(outside):
            row = int(outside[0])
            raise _refuse("feedback.desired", f"row {row}: {name} {desired[row, column]:g}° is "
                          f"outside the rig's soft limits [{low:g}, {high:g}]")
    gains = {name: _number(value.get(name, default), f"feedback.{name}", GAIN_MAX[name])
             for name, default in DEFAULT_GAINS.items()}
    delay = value.get("delay_ticks", 0)
    if isinstance(delay, bool) or not isinstance(delay, int) \
            or not 0 <= delay <= FEEDBACK_MAX_DELAY_TICKS:
        raise _refuse("feedback.delay_ticks",
                      f"must be a whole number in 0..{FEEDBACK_MAX_DELAY_TICKS}, got {delay!r}")
    with np.errstate(all="ignore"):
        bad = np.flatnonzero(~np.isfinite(weights.evaluate(desired)).all(axis=1))
    if len(bad):
        raise _refuse("feedback.map", f"gives a non-finite output for desired row {int(bad[0])}")
    return Feedback(weights, desired, delay_ticks=delay, **gains)


class Controller:
    """One feedback run's per-tick state: `tick` is called once per tick, in order.

    The map is folded for one row at a time: the input scaling into the hidden layer
    (h = tanh(W x + b)) and the output scaling into the output layer (a = V h + c).
    """

    def __init__(self, feedback: Feedback, rate_hz: float, band: tuple[float, float]) -> None:
        m = feedback.weights
        scale = 2.0 / (m.x_max - m.x_min)
        self._w = m.w1[:, :-1] * scale
        self._b = m.w1[:, -1] + m.w1[:, :-1] @ (-m.x_min * scale - 1.0)
        half = (m.y_max - m.y_min) / 2.0
        self._v = m.w2[:, :-1] * half[:, None]
        self._c = m.w2[:, -1] * half + half + m.y_min
        self._desired = feedback.desired
        self._p, self._i, self._d = feedback.p, feedback.i, feedback.d
        self._dt = 1.0 / rate_hz
        self._low, self._high = band
        #: |∫e| bound per joint, deg·s: |I·∫e| ≤ FEEDBACK_INTEGRAL_LIMIT_DEG
        self._windup = FEEDBACK_INTEGRAL_LIMIT_DEG / feedback.i if feedback.i > 0 else 0.0
        self._readings: deque[tuple[float, float]] = deque(maxlen=feedback.delay_ticks + 1)
        self._integral = [0.0, 0.0]
        self._last_error: list[float] | None = None
        self.at = -1  #: the last tick `tick` was called for
        #: that tick's requested activations and feedback columns, also when it faulted
        self.request: list[float] = [math.nan] * N_OUTPUTS
        self.columns: tuple[float, float, float, float] = (math.nan,) * 4

    def tick(self, k: int, hip_deg: float, knee_deg: float) -> tuple[np.ndarray, bool]:
        """Take tick k's reading (deg); return the clamped activations to drive and whether
        the clamp changed them. `request` and `columns` hold the map's output and the
        log's feedback columns (desired hip, knee; the angles used). RigFault
        `feedback_nonfinite` for a non-finite error or output."""
        self.at = k
        row = self._desired[k]
        des_hip, des_knee = float(row[HIP_INPUT]), float(row[KNEE_INPUT])
        self._readings.append((hip_deg, knee_deg))
        x = row.copy()
        seen_hip = seen_knee = math.nan
        if len(self._readings) == self._readings.maxlen:
            seen_hip, seen_knee = self._readings[0]
            error = [des_hip - seen_hip, des_knee - seen_knee]
            last = self._last_error or error
            integral, limit = self._integral, self._windup
            for j, column in enumerate((HIP_INPUT, KNEE_INPUT)):
                integral[j] = min(limit, max(-limit, integral[j] + error[j] * self._dt))
                x[column] += (self._p * error[j] + self._i * integral[j]
                              + self._d * (error[j] - last[j]) / self._dt)
            self._last_error = error
        activations = self._v @ np.tanh(self._w @ x + self._b) + self._c
        self.request = activations.tolist()
        self.columns = (des_hip, des_knee, seen_hip, seen_knee)
        if not all(map(math.isfinite, self.request)) or not math.isfinite(x[HIP_INPUT] + x[KNEE_INPUT]):
            raise RigFault("feedback_nonfinite",
                           f"feedback: non-finite map input or output at tick {k} "
                           f"(angles used {seen_hip}, {seen_knee}°; output {self.request})")
        applied = np.clip(activations, self._low, self._high)
        return applied, bool((applied != activations).any())
