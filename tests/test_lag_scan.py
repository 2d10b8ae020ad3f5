"""The lag scan finds the delay of a plant whose angles follow its activations late."""

from __future__ import annotations

import numpy as np
import pytest

from host_learner.errors import DataError
from host_learner.lag_scan import LagFit, best_lag, scan_lags
from host_learner.map_config import MapConfig
from protocol.columns import empty_rows, rows_to_columns

RATE_HZ = 78.0
DELAY = 3  #: ticks from an activation to the angles it sets, in the synthetic plant


def delayed_plant_log(seed: int, n: int = 480, hold: int = 4) -> dict[str, np.ndarray]:
    """A log whose hip follows M0 and knee M1, DELAY ticks late; M2 mixes M0 and M1.

    M0 and M1 jump to a new random value every `hold` ticks, so the angles DELAY ticks
    later are the only thing that tells an activation apart from its neighbours.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    drive = np.repeat(rng.uniform(0.2, 0.9, (n // hold + 1, 2)), hold, axis=0)[:n]
    act = np.column_stack([drive, 1.15 - drive.mean(axis=1)])
    earlier = np.vstack([np.repeat(act[:1], DELAY, axis=0), act[:-DELAY]])
    rows = empty_rows(n)
    rows["t_start_s"] = t
    rows["hip_deg"] = 80 * (earlier[:, 0] - 0.55)
    rows["knee_deg"] = 80 * (earlier[:, 1] - 0.55) - 50
    for i in range(3):
        rows[f"act_m{i}"] = act[:, i]
    return rows_to_columns(rows)


def test_the_scan_finds_the_plants_delay() -> None:
    logs = [delayed_plant_log(seed) for seed in range(8)]
    fits = scan_lags(logs, RATE_HZ, range(6), config=MapConfig(max_epochs=60), seed=1)
    assert [fit.lag_ticks for fit in fits] == list(range(6))
    assert best_lag(fits).lag_ticks == DELAY
    mse = {fit.lag_ticks: fit.test_mse for fit in fits}
    assert all(mse[DELAY] < mse[lag] / 100 for lag in mse if lag != DELAY)


def test_best_lag_takes_the_largest_of_lags_that_score_alike() -> None:
    fits = [LagFit(lag, 1000, 0.01, r2, 10) for lag, r2 in enumerate([0.86, 0.93, 0.934, 0.89, 0.81])]
    assert best_lag(fits).lag_ticks == 2  # 1 and 2 within the tolerance: the larger
    assert best_lag(fits, tolerance=0.0).lag_ticks == 2
    assert best_lag(fits, tolerance=0.05).lag_ticks == 3


def test_every_lag_fits_the_same_samples() -> None:
    fits = scan_lags([delayed_plant_log(0)], RATE_HZ, [0, 2, 5], config=MapConfig(max_epochs=1))
    assert len({fit.n_samples for fit in fits}) == 1


@pytest.mark.parametrize(("logs", "lags", "message"), [
    ([], [0, 1], "no attempt logs"),
    (None, [], "non-empty"),
    (None, [-1, 0], "≥ 0"),
    ("constant", [0, 1], "never change"),
])
def test_bad_scans_are_refused(logs: list | str | None, lags: list[int], message: str) -> None:
    if logs is None:
        logs = [delayed_plant_log(0)]
    elif logs == "constant":
        log = delayed_plant_log(0)
        for i in range(3):
            log[f"act_m{i}"][:] = 0.5
        logs = [log]
    with pytest.raises(DataError, match=message):
        scan_lags(logs, RATE_HZ, lags)
