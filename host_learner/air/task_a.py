"""Task A (the paper's Fig. 5a, Supplementary Figs. 3a,b and 4): one cyclical trajectory
in the air, attempted five times, the map refined after every attempt whatever its error.

A replicate is a function of its seed and run_id prefix: babble (spawn key 0), the babble-only
map (training key (2, 0)), the trajectory's features (key (1, 0)) and refinement k's split
(key (2, k)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from host_learner.air.metrics import second_half_summed_mse, tracking_mse
from host_learner.air.runner import AirRunner, draw_features, drop_transient
from host_learner.profiles import AUTHORS_TASK_A_FEATURES
from host_learner.seeds import TRAIN_KEY, derived_seed
from host_learner.trajectory import attempt_kinematics

ATTEMPTS = 5


@dataclass
class Replicate:
    """One replicate's numbers and, for its figures, the angles of every attempt."""

    index: int
    seed: int
    features: list[float]
    mse_deg2: list[float]  #: tracking m.s.e. of attempts 1..5 (transient dropped), deg²
    epochs: list[int]  #: LM iterations of the babble-only map, then of refinements 1..5
    best_epochs: list[int]  #: epoch whose weights were kept (0: a refinement changed nothing)
    stop_reasons: list[str]
    babble_angles_deg: np.ndarray  #: (N, 2) babble angles
    desired_deg: list[np.ndarray]  #: per attempt, (M, 2)
    actual_deg: list[np.ndarray]  #: per attempt, (M, 2)
    run_s: float  #: time spent in runs on the rig, s
    kinematics: np.ndarray  #: the attempt's planned kinematics rows, (M, 6)
    inverse_map: Any  #: the map after the last refinement (an InverseMap)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able numbers (no angle arrays)."""
        return {"index": self.index, "seed": self.seed, "features": self.features,
                "mse_deg2": self.mse_deg2, "epochs": self.epochs, "best_epochs": self.best_epochs,
                "stop_reasons": self.stop_reasons, "run_s": self.run_s}


def run_replicate(runner: AirRunner, index: int, seed: int, attempts: int = ATTEMPTS, *,
                  trajectory: str = "random", shared_babble: bool = False,
                  error: str = "mean") -> Replicate:
    """Babble (or, `shared_babble`, take the session's one babble), draw one trajectory
    (`trajectory` "authors": take the authors' fixed one), then `attempts` attempts each
    followed by a refinement; each attempt's error as `SingleSettings.error` says."""
    config = runner.config
    prefix = f"{runner.session.name}-r{index:02d}"
    babbled = runner.shared_babble() if shared_babble else runner.babble(prefix, seed)
    inverse_map, data = babbled.inverse_map, babbled.data
    features = (np.array(AUTHORS_TASK_A_FEATURES) if trajectory == "authors"
                else draw_features(seed, 0, config))
    kin = attempt_kinematics(features, babbled.joint_range, config.rate_hz, config.cycles,
                             shape=config.cycle)
    mse, epochs, reasons = [], [babbled.record.epochs], [babbled.record.stop_reason]
    best = [babbled.record.best_epoch]
    desired_all, actual_all, run_s = [], [], 0.0
    for k in range(1, attempts + 1):
        done = runner.execute(f"{prefix}-a{k}", kin, inverse_map)
        run_s += done.run_s
        if error == "authors":
            mse.append(second_half_summed_mse(done.desired_deg, done.actual_deg))
        else:
            mse.append(tracking_mse(*drop_transient(done.desired_deg, done.actual_deg,
                                                    config.drop_fraction)))
        desired_all.append(done.desired_deg)
        actual_all.append(done.actual_deg)
        data.add_attempt(*done.pairs)
        inverse_map, record = runner.refine(inverse_map, data, seed=derived_seed(seed, TRAIN_KEY, k),
                                            label=f"refine {k}")
        epochs.append(record.epochs)
        best.append(record.best_epoch)
        reasons.append(record.stop_reason)
    runner.record(f"replicate {index}", index=index, seed=seed, mse_deg2=mse, epochs=epochs,
                  best_epochs=best, stop_reasons=reasons, features=features)
    return Replicate(index, seed, [float(f) for f in features], mse, epochs, best, reasons,
                     babbled.angles_deg, desired_all, actual_all, run_s, kin, inverse_map)


def replicate_seed(seed: int, index: int) -> int:
    """The seed of replicate `index` of an experiment seeded `seed`."""
    return derived_seed(seed, 100 + index)


def summarise(replicates: list[Replicate]) -> dict[str, Any]:
    """Headline numbers over replicates: medians per attempt and per training."""
    mse = np.array([r.mse_deg2 for r in replicates])
    epochs = np.array([r.epochs for r in replicates])
    kept = np.array([r.best_epochs for r in replicates])[:, 1:] == 0
    falls = [bool(r.mse_deg2[-1] < r.mse_deg2[0]) for r in replicates]
    return {
        "replicates": len(replicates),
        "median_mse_deg2_per_attempt": np.median(mse, axis=0).tolist(),
        "median_epochs": np.median(epochs, axis=0).tolist(),
        "epochs_labels": ["babble"] + [f"refinement {k}" for k in range(1, epochs.shape[1])],
        "share_mse_last_below_first": float(np.mean(falls)),
        "share_refinements_keeping_weights": kept.mean(axis=0).tolist(),
        "median_mse_change_pct": float(np.median(100 * (mse[:, -1] - mse[:, 0]) / mse[:, 0])),
    }
