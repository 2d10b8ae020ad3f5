"""Tracking errors and babbling coverage: small pure functions on joint-angle arrays.

Angles are degrees throughout, so a mean squared error is in deg² and an RMSE in degrees.
"""

from __future__ import annotations

import numpy as np

from host_learner.errors import DataError


def _pair(desired: np.ndarray, actual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(desired, dtype=np.float64)
    a = np.asarray(actual, dtype=np.float64)
    if d.shape != a.shape or d.ndim != 2 or len(d) == 0:
        raise DataError(f"desired and actual angles must be equal non-empty (N, joints) arrays, "
                        f"got {d.shape} and {a.shape}")
    return d, a


def tracking_mse(desired: np.ndarray, actual: np.ndarray) -> float:
    """Mean over samples and joints of (desired − actual)², deg² for (N, 2) arrays in degrees."""
    d, a = _pair(desired, actual)
    return float(np.mean((d - a) ** 2))


def second_half_summed_mse(desired: np.ndarray, actual: np.ndarray) -> float:
    """The authors' Task A error: each joint's mean squared error over the second half of
    the samples, summed over the joints, deg² for (N, joints) arrays in degrees."""
    d, a = _pair(desired, actual)
    half = len(d) // 2
    return float(np.sum(np.mean((d[half:] - a[half:]) ** 2, axis=0)))


def rmse_per_joint(desired: np.ndarray, actual: np.ndarray,
                   mask: np.ndarray | None = None) -> list[float]:
    """Root mean squared error of each joint (column), degrees; `mask` selects samples."""
    d, a = _pair(desired, actual)
    if mask is not None:
        keep = np.asarray(mask, dtype=bool)
        if keep.shape != (len(d),) or not keep.any():
            raise DataError(f"mask must select some of the {len(d)} samples")
        d, a = d[keep], a[keep]
    return [float(v) for v in np.sqrt(np.mean((d - a) ** 2, axis=0))]


def percent_difference(refined: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """100 · (refined − baseline) / baseline per entry: negative where `refined` is lower."""
    r = np.asarray(refined, dtype=np.float64)
    b = np.asarray(baseline, dtype=np.float64)
    if r.shape != b.shape or np.any(b <= 0):
        raise DataError("percent differences need equal shapes and positive baselines")
    return 100.0 * (r - b) / b


def near_limit_mask(angles: np.ndarray, limits: np.ndarray, fraction: float = 0.05) -> np.ndarray:
    """(N, joints) booleans: each sample's angle within `fraction` of its joint's range of a limit.

    Args:
        angles: (N, joints) joint angles, degrees.
        limits: (joints, 2) lower and upper limit of each joint, degrees.
        fraction: width of the band at each end, as a fraction of the joint's range.
    """
    q = np.asarray(angles, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    if q.ndim != 2 or lim.shape != (q.shape[1], 2) or np.any(lim[:, 1] <= lim[:, 0]):
        raise DataError(f"limits must be (joints, 2) with lower < upper, got {lim.tolist()}")
    band = fraction * (lim[:, 1] - lim[:, 0])
    return (q <= lim[:, 0] + band) | (q >= lim[:, 1] - band)


def share_near_limits(angles: np.ndarray, limits: np.ndarray, fraction: float = 0.05) -> float:
    """Fraction of samples with at least one joint within `fraction` of its range of a limit
    (the shaded border of the paper's Fig. 6)."""
    return float(near_limit_mask(angles, limits, fraction).any(axis=1).mean())
