"""Measure a rig's activation-to-kinematics lag from attempt logs (docs/learner.md).

The learner pairs each activation with the kinematics `lag_ticks` later. A rig's lag is
its sensing order plus its actuators' response time, so it must be measured on each
rig. Babbling cannot show it (each activation is held about a second); attempts can
(their activations change every tick). For each candidate lag, a fresh inverse map is
fitted to the attempt samples alone, paired at that lag, and scored by its test R²:
the lag whose pairs a map explains best is the rig's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from host_learner.dataset import Accumulator, kinematics_and_activations_from_log
from host_learner.errors import DataError
from host_learner.inverse_map import InverseMap
from host_learner.map_config import MapConfig


@dataclass(frozen=True)
class LagFit:
    """One candidate lag: its map's test MSE (activation units²) and test R²."""

    lag_ticks: int
    n_samples: int
    test_mse: float
    r2: float
    epochs: int


def scan_lags(
    logs: Sequence[dict[str, np.ndarray]],
    rate_hz: float,
    lags: Sequence[int],
    *,
    drop_fraction: float = 0.25,
    config: MapConfig | None = None,
    seed: int = 0,
    on_lag: Callable[[LagFit], None] | None = None,
) -> list[LagFit]:
    """Fit a map to the attempts `logs` paired at each lag in `lags`; one LagFit per lag.

    Each log is a run log as per-column arrays (`protocol.columns` names). The first
    `drop_fraction` of each attempt is dropped as a transient, as in refinement. R² is
    1 − test MSE / the variance of the activations (mean over motors), on the same
    seeded 70/15/15 split at every lag.

    Raises:
        DataError: no logs, no lags, a negative lag, or too few samples to fit.
    """
    if not logs:
        raise DataError("no attempt logs to measure the lag from")
    if not lags or min(lags) < 0:
        raise DataError(f"lags must be a non-empty list of integers ≥ 0, got {list(lags)}")
    fits = []
    for lag in lags:
        data = Accumulator(drop_fraction)
        for log in logs:
            data.add_attempt(*kinematics_and_activations_from_log(log, rate_hz, lag_ticks=lag))
        act = data.activations
        _, record = InverseMap.fit(data.kinematics, act, config=config, seed=seed)
        variance = float(act.var(axis=0).mean())
        fit = LagFit(lag, len(act), record.test_mse, 1.0 - record.test_mse / variance, record.epochs)
        fits.append(fit)
        if on_lag is not None:
            on_lag(fit)
    return fits


def best_lag(fits: Sequence[LagFit]) -> LagFit:
    """The fit with the highest test R² (the larger lag on a tie: on the simulated rig,
    of two lags that scored alike the larger one made refinement work)."""
    return max(fits, key=lambda fit: (fit.r2, fit.lag_ticks))
