"""Benchmark: the inverse map's fits on babbling that is not only our simulator's.

Data (`bench.map_data`): our MuJoCo rig's babble (bench_inverse_map's, 29,998 pairs), a
tendon-driven double pendulum's (`bench.plants`, 300 s at 100 Hz, 29,998 pairs) and the
same pendulum as a physical rig would log it (stiction and backlash in the tendons, 12-bit
encoders, the INA219's current readings as targets, a tick of sensor lag); all paired by
the host's pipeline at the host's lag.

On every set, fit seeds 0–4 (none of them used to choose a setting: docs/inverse_map.md),
each seed's fits in turn so that load on the shared machine hits them alike:
  default     InverseMap.fit with MapConfig();
  trainlm     MATLAB trainlm's damping and early stopping (map_config.TRAINLM_SETTINGS);
  exact       the default with curvature_samples=None (plain LM);
  stop_any    the default with trainlm's stopping rule (min_val_improvement 0: any new best
              validation MSE is progress), Nielsen's damping kept: what the default's
              progress threshold costs (docs/inverse_map.md, "Stopping");
  samples_2048_progress_01  2,048 curvature samples and a 0.1 % progress threshold, the
              candidate chosen on the tuning seeds, not the default (docs/inverse_map.md);
  sklearn     MLPRegressor(hidden_layer_sizes=15, activation="logistic", random_state=0)
              on the same training split, scored on the same test split.
A row per set and case: median test MSE (and its range), median time and its ratio to
scikit-learn's median time on that set (`over_sklearn`), the median test MSE over the
trainlm row's (`mse_over_trainlm`) and the same seed by seed (`paired_over_trainlm`, the
median of the per-seed ratios; `above_trainlm`, the seeds whose MSE exceeds the trainlm
fit's on the same split), epochs, and in how many seeds the kept weights were those of
the last epoch (`last_kept`: the fit stopped while the validation error was still
falling). The default's row carries the floor of issue #27
(`floor_met`): its median test MSE at most the trainlm row's, at most FIT_FLOOR ×
scikit-learn's time. Reported, never asserted.
Run directly (`python -m bench.bench_map_plants`) or through `python -m bench map_plants`.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor

from bench.common import row
from bench.map_data import LAG_TICKS, DataSet, data_sets
from host_learner.inverse_map import InverseMap, MapConfig, split_indices
from host_learner.map_config import TRAINLM_SETTINGS

BENCH = "map_plants"
SEEDS = (0, 1, 2, 3, 4)
FIT_FLOOR = 0.4  #: the default fit's time over scikit-learn's, at most (issue #27 §2)


@dataclass
class Fit:
    wall_s: float
    test_mse: float
    epochs: int
    best_epoch: int | None
    trial_steps: int | None
    stop_reason: str


def lm_fitter(config: MapConfig) -> Callable[[DataSet, int], Fit]:
    def fit(data: DataSet, seed: int) -> Fit:
        start = time.perf_counter()
        _, record = InverseMap.fit(data.kin, data.act, config=config, seed=seed)
        wall = time.perf_counter() - start
        return Fit(wall, record.test_mse, record.epochs, record.best_epoch, record.trial_steps,
                   record.stop_reason)
    return fit


def sklearn_fit(data: DataSet, seed: int) -> Fit:
    train, _, test = split_indices(len(data.kin), MapConfig().split, seed)
    peer = MLPRegressor(hidden_layer_sizes=15, activation="logistic", random_state=0)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        peer.fit(data.kin[train], data.act[train])
    wall = time.perf_counter() - start
    mse = float(np.mean((peer.predict(data.kin[test]) - data.act[test]) ** 2))
    stop = "converged" if peer.n_iter_ < peer.max_iter else "max_iter"
    return Fit(wall, mse, peer.n_iter_, None, None, stop)


def cases() -> dict[str, Callable[[DataSet, int], Fit]]:
    """The contenders, in the order each seed runs them."""
    default = MapConfig()
    return {
        "default": lm_fitter(default),
        "trainlm": lm_fitter(dataclasses.replace(default, **TRAINLM_SETTINGS)),
        "exact": lm_fitter(dataclasses.replace(default, curvature_samples=None)),
        "stop_any": lm_fitter(dataclasses.replace(default, min_val_improvement=0.0)),
        "samples_2048_progress_01": lm_fitter(dataclasses.replace(
            default, curvature_samples=2048, min_val_improvement=1e-3)),
        "sklearn": sklearn_fit,
    }


def set_rows(data: DataSet, fits: dict[str, list[Fit]]) -> list[dict]:
    """The rows of one data set (see the module docstring)."""
    sklearn_s = statistics.median(f.wall_s for f in fits["sklearn"])
    medians = {case: statistics.median(f.test_mse for f in results) for case, results in fits.items()}
    rows = []
    for case, results in fits.items():
        times = [f.wall_s for f in results]
        mse = [f.test_mse for f in results]
        ratio = statistics.median(times) / sklearn_s
        extra: dict[str, object] = {}
        if case == "default":
            met = medians["default"] <= medians["trainlm"] and ratio <= FIT_FLOOR
            extra = {
                "floor_met": met,
                "floor": (f"{data.name}: median test MSE ≤ the trainlm-rule fit's and ≤ {FIT_FLOOR}× "
                          f"scikit-learn's time (MSE {medians['default']:.5f} vs {medians['trainlm']:.5f}, "
                          f"time ratio {ratio:.2f})"),
                "data": data.source,
                "n_samples": len(data.kin),
                "lag_ticks": LAG_TICKS,
            }
        lm = results[0].best_epoch is not None
        paired = [f.test_mse / t.test_mse for f, t in zip(results, fits["trainlm"], strict=True)]
        rows.append(row(
            BENCH,
            f"{data.name}/{case}",
            times,
            **extra,
            test_mse=medians[case],
            test_mse_range=[min(mse), max(mse)],
            over_sklearn=ratio,
            mse_over_trainlm=medians[case] / medians["trainlm"],
            paired_over_trainlm=statistics.median(paired),
            paired_over_trainlm_range=[min(paired), max(paired)],
            above_trainlm=f"{sum(r > 1 for r in paired)}/{len(paired)}",
            epochs=statistics.median(f.epochs for f in results),
            **({"last_kept": f"{sum(f.best_epoch == f.epochs for f in results)}/{len(results)}"}
               if lm else {}),
            seeds=list(SEEDS),
            per_seed_test_mse=mse,
            per_seed_s=times,
            per_seed_epochs=[f.epochs for f in results],
            **({"per_seed_best_epoch": [f.best_epoch for f in results],
                "per_seed_trial_steps": [f.trial_steps for f in results]} if lm else {}),
            per_seed_stop=[f.stop_reason for f in results],
        ))
    return rows


def measure(sets: list[DataSet], seeds: tuple[int, ...],
            contenders: dict[str, Callable[[DataSet, int], Fit]]) -> dict[str, dict[str, list[Fit]]]:
    """Every contender on every set and seed; per seed the contenders run in turn."""
    out: dict[str, dict[str, list[Fit]]] = {}
    for data in sets:
        fits: dict[str, list[Fit]] = {case: [] for case in contenders}
        for seed in seeds:
            for case, fit in contenders.items():
                fits[case].append(fit(data, seed))
        out[data.name] = fits
    return out


def run() -> list[dict]:
    """The rows described in the module docstring."""
    sets = data_sets()
    measured = measure(sets, SEEDS, cases())
    return [r for data in sets for r in set_rows(data, measured[data.name])]


if __name__ == "__main__":
    for result in run():
        print(result)
