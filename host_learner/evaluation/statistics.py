"""The evaluation's statistics: medians with percentile-bootstrap intervals, and Spearman's
rank correlation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

RESAMPLES = 10_000  #: bootstrap resamples
CONFIDENCE = 0.95
MIN_FOR_INTERVAL = 3  #: fewest values given an interval


def median_ci(values: Sequence[float], *, resamples: int = RESAMPLES, seed: int = 0) -> dict[str, Any]:
    """Median of `values`, its 95 % percentile-bootstrap interval (`resamples` resamples
    with replacement, generator seed `seed`) and n; median None when empty, and the
    interval None below MIN_FOR_INTERVAL values (with 2 the bootstrap's "95 %" interval
    is the range, which covers the median half the time)."""
    data = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if len(data) == 0:
        return {"median": None, "ci95": None, "n": 0}
    if len(data) < MIN_FOR_INTERVAL:
        return {"median": float(np.median(data)), "ci95": None, "n": len(data)}
    rng = np.random.default_rng(seed)
    resampled = np.median(data[rng.integers(0, len(data), (resamples, len(data)))], axis=1)
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(resampled, [tail, 100 - tail])
    return {"median": float(np.median(data)), "ci95": [float(low), float(high)], "n": len(data)}


def spearman(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Spearman's rank correlation of x and y (ties get their mean rank); None when fewer
    than 3 pairs or either side is constant."""
    from scipy.stats import spearmanr

    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(a) != len(b):
        raise ValueError(f"{len(a)} x values against {len(b)} y values")
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    return float(spearmanr(a, b).statistic)
