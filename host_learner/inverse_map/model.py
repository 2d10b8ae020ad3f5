"""`InverseMap`: kinematics → activations, its fit, refinement and prediction; its file
is `files`."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from host_learner.dataset import check_pair
from host_learner.errors import DataError
from host_learner.inverse_map.files import RECORDED_VERSIONS, read_map_file, write_map_file
from host_learner.inverse_map.gauss_newton import CurvatureSample
from host_learner.inverse_map.network import (
    NetShape,
    augment,
    forward,
    from_unit,
    nguyen_widrow,
    to_unit,
    unpack,
)
from host_learner.inverse_map.record import TrainingRecord
from host_learner.inverse_map.split import (
    CURVATURE_STREAM,
    INIT_STREAM,
    check_enough_samples,
    check_training_data,
    split_indices,
)
from host_learner.inverse_map.trainlm import EpochCallback, Split, trainlm
from host_learner.map_config import MapConfig
from host_learner.seeds import generator
from host_learner.trajectory import JointRange
from protocol.versions import software_versions


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    """Run the body with n torch intra-op threads, then restore the previous count."""
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


class InverseMap:
    """Kinematics rows (N × 6: q1, q̇1, q̈1, q2, q̇2, q̈2) → activations (N × k).

    Create with `InverseMap.fit` or `InverseMap.load`. Attributes:
        config: the settings it was trained with (refinements reuse them).
        history: one TrainingRecord per fit and refinement, oldest first.
        joint_range: centre and half-span of the babbling range for trajectories (set by
            the caller; saved with the map), or None.
    """

    def __init__(
        self,
        theta: torch.Tensor,
        scalers: dict[str, torch.Tensor],
        config: MapConfig,
        *,
        joint_range: JointRange | None = None,
        history: list[TrainingRecord] | None = None,
    ) -> None:
        self._x_min, self._x_max = scalers["x_min"], scalers["x_max"]
        self._y_min, self._y_max = scalers["y_min"], scalers["y_max"]
        self.shape = NetShape(len(self._x_min), config.hidden, len(self._y_min))
        if theta.shape != (self.shape.n_params,):
            raise DataError(f"expected {self.shape.n_params} parameters, got {tuple(theta.shape)}")
        self._theta = theta
        self.config = config
        self.joint_range = joint_range
        self.history: list[TrainingRecord] = list(history or [])

    @property
    def w1(self) -> torch.Tensor:
        """Hidden-layer weights (hidden × n_in + 1) for scaled inputs; last column bias."""
        return unpack(self._theta, self.shape)[0]

    @property
    def w2(self) -> torch.Tensor:
        """Output-layer weights (n_out × hidden + 1); last column bias."""
        return unpack(self._theta, self.shape)[1]

    @property
    def scalers(self) -> dict[str, torch.Tensor]:
        """Per-column ranges mapped to [−1, 1]: x_min, x_max (inputs), y_min, y_max (targets)."""
        return {"x_min": self._x_min, "x_max": self._x_max, "y_min": self._y_min, "y_max": self._y_max}

    @classmethod
    def fit(
        cls,
        kin: np.ndarray,
        act: np.ndarray,
        *,
        config: MapConfig | None = None,
        seed: int = 0,
        on_epoch: EpochCallback | None = None,
    ) -> tuple[InverseMap, TrainingRecord]:
        """Train a new map on (kin N×6, act N×k); the scalers come from this data's range.

        `seed` fixes the split and the Nguyen–Widrow initial hidden layer (the output
        layer is solved for it); `on_epoch(epoch, val_mse)` is called after every epoch
        (for progress display).
        """
        config = config or MapConfig()
        kin, act = check_training_data(kin, act, config.split)
        shape = NetShape(kin.shape[1], config.hidden, act.shape[1])
        w1 = nguyen_widrow(config.hidden, kin.shape[1], generator(seed, INIT_STREAM))
        theta = torch.cat([torch.from_numpy(w1).flatten(), torch.zeros(shape.n_params - w1.size)])
        scalers = {
            "x_min": torch.from_numpy(kin.min(axis=0)),
            "x_max": torch.from_numpy(kin.max(axis=0)),
            "y_min": torch.from_numpy(act.min(axis=0)),
            "y_max": torch.from_numpy(act.max(axis=0)),
        }
        model = cls(theta, scalers, config)
        return model, model._train(kin, act, seed, warm_start=False, on_epoch=on_epoch)

    def refine(self, kin: np.ndarray, act: np.ndarray, *, seed: int,
               on_epoch: EpochCallback | None = None) -> TrainingRecord:
        """Continue training from the current hidden layer on (kin, act), the cumulative
        data (epoch 0 solves the output layer for it on the new training split).

        The scalers stay those of the first fit: rescaling the inputs would only
        re-parametrise the same function, and rescaling the targets would change the
        function the warm start begins from. Inputs beyond the first fit's range scale
        beyond ±1, which tanh units take in their stride. mu restarts at config.mu.
        """
        kin, act = check_pair(kin, act)
        if act.shape[1] != self.shape.n_out:
            raise DataError(f"activations must have {self.shape.n_out} columns, got {act.shape[1]}")
        check_enough_samples(len(kin), self.config.split)
        return self._train(kin, act, seed, warm_start=True, on_epoch=on_epoch)

    def _scaled(self, kin: np.ndarray) -> torch.Tensor:
        """Inputs scaled to [−1, 1] with a row of ones, (n_in + 1, N)."""
        return augment(to_unit(torch.from_numpy(kin), self._x_min, self._x_max).T)

    def _train(self, kin: np.ndarray, act: np.ndarray, seed: int, *, warm_start: bool,
               on_epoch: EpochCallback | None) -> TrainingRecord:
        started = time.perf_counter()
        with _torch_threads(self.config.torch_threads):
            inputs = self._scaled(kin)
            target = to_unit(torch.from_numpy(act), self._y_min, self._y_max).T
            train_idx, val_idx, test_idx = split_indices(len(kin), self.config.split, seed)
            train, val, test = (
                Split(inputs[:, idx].contiguous(), target[:, idx].contiguous())
                for idx in (train_idx, val_idx, test_idx)
            )
            half_range = ((self._y_max - self._y_min) / 2)[:, None]

            def unit_mse(residual: torch.Tensor) -> float:
                return float(((residual * half_range) ** 2).mean())

            curvature = CurvatureSample(len(train_idx), self.config.curvature_samples,
                                        generator(seed, CURVATURE_STREAM))
            outcome = trainlm(self.w1, train, val, self.config, unit_mse, curvature, on_epoch)
            self._theta = torch.cat([outcome.w1.flatten(), outcome.w2.flatten()])
            test_mse = unit_mse(test.target - forward(self._theta, test.inputs, self.shape))
        record = TrainingRecord(
            epochs=outcome.epochs,
            best_epoch=outcome.best_epoch,
            train_mse_per_epoch=outcome.train_mse_per_epoch,
            val_mse_per_epoch=outcome.val_mse_per_epoch,
            train_mse=outcome.train_mse_per_epoch[outcome.best_epoch],
            val_mse=outcome.val_mse_per_epoch[outcome.best_epoch],
            test_mse=test_mse,
            stop_reason=outcome.stop_reason,
            wall_s=time.perf_counter() - started,
            n_samples=len(kin),
            n_train=len(train_idx),
            n_val=len(val_idx),
            n_test=len(test_idx),
            seed=seed,
            warm_start=warm_start,
            torch_threads=self.config.torch_threads,
            curvature_samples=curvature.size,
            trial_steps=outcome.trial_steps,
            versions=software_versions(RECORDED_VERSIONS),
        )
        self.history.append(record)
        return record

    def predict(self, kin: np.ndarray) -> np.ndarray:
        """Activations (N × k, the targets' units) for kinematics rows (N × 6)."""
        x = np.asarray(kin, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.shape.n_in:
            raise DataError(f"kinematics must have shape (N, {self.shape.n_in}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise DataError("kinematics contain NaN or inf")
        with _torch_threads(self.config.torch_threads), torch.no_grad():
            y = from_unit(forward(self._theta, self._scaled(x), self.shape).T, self._y_min, self._y_max)
        return y.numpy()

    # -- the file (host_learner.inverse_map.files) --------------------------------------

    def save(self, path: str | Path) -> None:
        """Write the map to one file: tensors plus a JSON document (no pickled objects)."""
        write_map_file(path, {"theta": self._theta, **self.scalers}, {
            "shape": list(self.shape),
            "config": asdict(self.config),
            "joint_range": None if self.joint_range is None else self.joint_range.to_dict(),
            "history": [record.to_dict() for record in self.history],
        })

    @classmethod
    def load(cls, path: str | Path) -> InverseMap:
        """Read a map written by `save`."""
        tensors, meta = read_map_file(path)
        joint_range = meta["joint_range"]
        return cls(
            tensors["theta"],
            {name: tensors[name] for name in ("x_min", "x_max", "y_min", "y_max")},
            MapConfig.from_dict(meta["config"]),
            joint_range=None if joint_range is None else JointRange.from_dict(joint_range),
            history=[TrainingRecord.from_dict(record) for record in meta["history"]],
        )
