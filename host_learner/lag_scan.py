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

    Each log is a run log as per-column arrays (`protocol.columns` names). At every lag
    each log contributes the same activations (its first N − max(lags) grid samples),
    each paired with the kinematics `lag` samples later, so every lag fits the same
    number of samples on the same seeded 70/15/15 split and only the pairing differs.
    The first `drop_fraction` of each attempt is dropped as a transient, as in
    refinement. R² is 1 − test MSE / the variance of the activations (mean over motors).

    Raises:
        DataError: no logs, no lags, a negative lag, constant activations, or too few
            samples to fit.
    """
    if not logs:
        raise DataError("no attempt logs to measure the lag from")
    if not lags or min(lags) < 0:
        raise DataError(f"lags must be a non-empty list of integers ≥ 0, got {list(lags)}")
    longest = max(lags)
    fits = []
    for lag in lags:
        data = Accumulator(drop_fraction)
        for log in logs:
            kin, act = kinematics_and_activations_from_log(log, rate_hz, lag_ticks=lag)
            keep = len(act) - (longest - lag)  # the same activations at every lag
            data.add_attempt(kin[:keep], act[:keep])
        act = data.activations
        variance = float(act.var(axis=0).mean())
        if variance == 0:
            raise DataError("the attempts' activations never change: no lag can be measured")
        _, record = InverseMap.fit(data.kinematics, act, config=config, seed=seed)
        fit = LagFit(lag, len(act), record.test_mse, 1.0 - record.test_mse / variance, record.epochs)
        fits.append(fit)
        if on_lag is not None:
            on_lag(fit)
    return fits


#: Lags whose R² is within this of the best count as alike (see `best_lag`).
R2_TOLERANCE = 0.01


def best_lag(fits: Sequence[LagFit], tolerance: float = R2_TOLERANCE) -> LagFit:
    """The largest lag whose test R² is within `tolerance` of the best.

    Of lags that explain the pairs alike, the larger pairs each activation with its
    fully developed effect: on the simulated rig lags 1 and 2 scored 0.93 and 0.94, and
    refinement worked at 2 and 3 but not at 1.
    """
    top = max(fit.r2 for fit in fits)
    return max((fit for fit in fits if fit.r2 >= top - tolerance), key=lambda fit: fit.lag_ticks)
