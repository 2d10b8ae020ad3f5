"""What one fit or refinement of the inverse map did (kept in the map's history)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any


@dataclass
class TrainingRecord:
    """What one fit or refinement did. MSEs are in the targets' units (squared)."""

    epochs: int
    """Accepted Levenberg–Marquardt steps."""
    best_epoch: int
    """Epoch whose weights were kept (0: the starting hidden layer)."""
    train_mse_per_epoch: list[float]
    """Training MSE after each epoch; index 0 is the starting weights."""
    val_mse_per_epoch: list[float]
    """Validation MSE after each epoch; index 0 is the starting weights."""
    train_mse: float
    """Training MSE of the kept weights."""
    val_mse: float
    """Validation MSE of the kept weights."""
    test_mse: float
    """Test MSE of the kept weights."""
    stop_reason: str
    """"validation", "max_epochs", "mu_max" or "min_grad" (see MapConfig)."""
    wall_s: float
    """Wall-clock time of the whole fit or refinement, s."""
    n_samples: int
    n_train: int
    n_val: int
    n_test: int
    seed: int
    """Seed of the split (and, for a fit, of the initial weights)."""
    warm_start: bool
    """True for a refinement (started from the current weights)."""
    torch_threads: int
    """torch intra-op threads the training ran with."""
    versions: dict[str, str] = field(default_factory=dict)
    """Python and library versions the training ran with."""
    curvature_samples: int | None = None
    """Training samples the Gauss–Newton matrix was built from each epoch (n_train: all
    of them, exact LM)."""
    trial_steps: int | None = None
    """Trial steps evaluated, accepted and rejected, each a projection of the training
    split (None: recorded before they were counted)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainingRecord:
        """Inverse of `to_dict`; unknown keys are ignored."""
        names = {f.name for f in fields(cls)}
        return cls(**{key: value for key, value in data.items() if key in names})
