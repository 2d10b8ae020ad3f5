"""The lag scan finds the delay of a plant whose angles follow its activations late."""

from __future__ import annotations

import numpy as np
import pytest

from host_learner.errors import DataError
from host_learner.lag_scan import best_lag, scan_lags
from host_learner.map_config import MapConfig
from protocol.columns import empty_rows, rows_to_columns

RATE_HZ = 78.0
DELAY = 3  #: ticks from an activation to the angles it sets, in the synthetic plant


def delayed_plant_log(seed: int, n: int = 480) -> dict[str, np.ndarray]:
    """A log whose hip follows M0 and knee M1, DELAY ticks late; M2 mixes M0 and M1.

    The activations change within a few ticks (sines of 2–8 Hz, like an attempt's
    harmonics), so a wrong pairing visibly loses them.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    freqs = rng.uniform(2.0, 8.0, (2, 3))
    phases = rng.uniform(0, 2 * np.pi, (2, 3))
    drive = 0.55 + 0.12 * np.sin(2 * np.pi * freqs[None] * t[:, None, None] + phases[None]).sum(axis=2)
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
    # smooth sines are partly predictable from q̇ and q̈, so a wrong lag loses only part
    assert mse[DELAY] < mse[0] / 10 and mse[DELAY] < mse[5] / 3


def test_best_lag_prefers_the_larger_lag_on_a_tie() -> None:
    logs = [delayed_plant_log(0)]
    fits = scan_lags(logs, RATE_HZ, [2, 3], config=MapConfig(max_epochs=1), seed=0)
    tied = [type(fit)(fit.lag_ticks, fit.n_samples, 0.1, 0.5, 1) for fit in fits]
    assert best_lag(tied).lag_ticks == 3


@pytest.mark.parametrize(("logs", "lags", "message"), [
    ([], [0, 1], "no attempt logs"),
    (None, [], "non-empty"),
    (None, [-1, 0], "≥ 0"),
])
def test_bad_scans_are_refused(logs: list | None, lags: list[int], message: str) -> None:
    with pytest.raises(DataError, match=message):
        scan_lags([delayed_plant_log(0)] if logs is None else logs, RATE_HZ, lags)
