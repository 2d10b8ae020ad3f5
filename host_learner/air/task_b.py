"""Task B (the paper's Fig. 5b and Supplementary Fig. 3c): refine the map over random
training trajectories, freeze it, then run unseen trajectories with it and with the
babble-only map, which is never refined.

Training trajectory i (1-based) draws its features from key (1, i); test trajectory j
from key (1, 1000 + j), so training and test sets never share a draw.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from host_learner.air.metrics import percent_difference, tracking_mse
from host_learner.air.runner import AirRunner, Babbled, draw_features, drop_transient
from host_learner.seeds import TRAIN_KEY, derived_seed
from host_learner.trajectory import attempt_kinematics

if TYPE_CHECKING:
    from host_learner.inverse_map import InverseMap

TEST_OFFSET = 1000  #: feature stream of test trajectory j is (1, TEST_OFFSET + j)


def weights_digest(inverse_map: InverseMap) -> str:
    """sha256 of a map's weights and scalers (changes if any parameter changes)."""
    digest = hashlib.sha256()
    for tensor in (inverse_map.w1, inverse_map.w2, *inverse_map.scalers.values()):
        digest.update(tensor.detach().numpy().tobytes())
    return digest.hexdigest()


@dataclass
class TaskBResult:
    """Numbers of one Task B experiment."""

    train_mse_deg2: list[float] = field(default_factory=list)  #: each training attempt, deg²
    train_epochs: list[int] = field(default_factory=list)  #: LM iterations of each refinement
    train_best_epochs: list[int] = field(default_factory=list)  #: 0: that refinement kept the weights
    refined_mse_deg2: list[float] = field(default_factory=list)  #: test trajectories, refined map
    babble_mse_deg2: list[float] = field(default_factory=list)  #: test trajectories, babble-only
    babble_digest_start: str = ""
    babble_digest_end: str = ""
    refined_digest: str = ""
    babble_epochs: int = 0
    example: dict[str, np.ndarray] = field(default_factory=dict)  #: angles of test trajectory 1

    def summary(self) -> dict[str, Any]:
        refined = np.array(self.refined_mse_deg2)
        babble = np.array(self.babble_mse_deg2)
        pct = percent_difference(refined, babble)
        return {
            "training_trajectories": len(self.train_mse_deg2),
            "test_trajectories": len(refined),
            "train_mse_deg2": self.train_mse_deg2,
            "train_epochs": self.train_epochs,
            "train_best_epochs": self.train_best_epochs,
            "babble_epochs": self.babble_epochs,
            "refined_mse_deg2": self.refined_mse_deg2,
            "babble_mse_deg2": self.babble_mse_deg2,
            "percent_difference": pct.tolist(),
            "share_refined_better": float(np.mean(refined < babble)),
            "median_percent_difference": float(np.median(pct)),
            "median_refined_mse_deg2": float(np.median(refined)),
            "median_babble_mse_deg2": float(np.median(babble)),
            "babble_map_unchanged": self.babble_digest_start == self.babble_digest_end,
            "babble_map_sha256": self.babble_digest_end,
            "refined_map_sha256": self.refined_digest,
        }


def run_task_b(runner: AirRunner, seed: int, n_train: int, n_test: int) -> TaskBResult:
    """Babble, refine over `n_train` trajectories, then test both maps on `n_test` unseen ones."""
    config = runner.config
    prefix = runner.session.name
    babbled: Babbled = runner.babble(prefix, seed)
    babble_map = babbled.inverse_map
    result = TaskBResult(babble_epochs=babbled.record.epochs)
    result.babble_digest_start = weights_digest(babble_map)
    refined = babble_map
    data = babbled.data
    for i in runner.steps("training", n_train):
        kin = attempt_kinematics(draw_features(seed, i, config), babbled.joint_range,
                                 config.rate_hz, config.cycles, shape=config.cycle)
        done = runner.execute(f"{prefix}-t{i:02d}", kin, refined)
        result.train_mse_deg2.append(_mse(done.desired_deg, done.actual_deg, config.drop_fraction))
        data.add_attempt(*done.pairs)
        refined, record = runner.refine(refined, data, seed=derived_seed(seed, TRAIN_KEY, i),
                                        label=f"refine {i}")
        result.train_epochs.append(record.epochs)
        result.train_best_epochs.append(record.best_epoch)
        runner.record(f"training trajectory {i}", index=i, mse_deg2=result.train_mse_deg2[-1],
                      epochs=record.epochs, stop_reason=record.stop_reason)
    result.refined_digest = weights_digest(refined)
    for j in runner.steps("test", n_test):
        kin = attempt_kinematics(draw_features(seed, TEST_OFFSET + j, config), babbled.joint_range,
                                 config.rate_hz, config.cycles, shape=config.cycle)
        pair = {}
        for label, inverse_map in (("refined", refined), ("babble", babble_map)):
            done = runner.execute(f"{prefix}-x{j:02d}-{label}", kin, inverse_map)
            pair[label] = _mse(done.desired_deg, done.actual_deg, config.drop_fraction)
            if j == 1:
                result.example[f"{label}_actual"] = done.actual_deg
                result.example["desired"] = done.desired_deg
        result.refined_mse_deg2.append(pair["refined"])
        result.babble_mse_deg2.append(pair["babble"])
        runner.record(f"test trajectory {j}", index=j, refined_mse_deg2=pair["refined"],
                      babble_mse_deg2=pair["babble"])
    result.babble_digest_end = weights_digest(babble_map)
    return result


def _mse(desired: np.ndarray, actual: np.ndarray, drop: float) -> float:
    return tracking_mse(*drop_transient(desired, actual, drop))
