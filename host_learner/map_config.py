"""Settings of the inverse map, the pairing of its training data and its Levenberg–Marquardt
training (no torch or scipy here, so command lines can show the defaults without importing
them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from host_learner.errors import ConfigError
from host_learner.settings import check, read

#: Ticks by which each activation is paired with later kinematics (see
#: `kinematics_and_activations_from_log`). A log row holds the angles read at the start of
#: its tick and the activation applied during it, so that activation first shows in the
#: next row's angles, and the motors' tension lag delays it further. The value is the
#: simulated rig's, measured as docs/learner.md ("Pairing") describes; a real rig's lag
#: is measured the same way (`g2p lag-scan`).
DEFAULT_LAG_TICKS = 2
#: The damping rules `MapConfig.damping` takes (host_learner/inverse_map/damping.py).
DAMPING_RULES = ("trainlm", "nielsen")
#: MATLAB trainlm's damping and early stopping, where the defaults depart from them:
#: `dataclasses.replace(MapConfig(), **TRAINLM_SETTINGS)` trains with trainlm's rules.
#: Every map config recorded before these two settings existed trained so, and reads back
#: so (`MapConfig.from_dict`).
TRAINLM_SETTINGS: dict[str, Any] = {"damping": "trainlm", "min_val_improvement": 0.0}


@dataclass(frozen=True)
class MapConfig:
    """Network size and Levenberg–Marquardt settings (defaults: the paper's / MATLAB's;
    the measurements behind the others are in docs/inverse_map.md)."""

    hidden: int = 15
    """Number of tanh units in the hidden layer."""
    mu: float = 1e-3
    """Initial damping added to the diagonal of the hidden layer's Gauss–Newton matrix;
    reset to this at every fit or refine."""
    damping: str = "nielsen"
    """How mu moves between trial steps: "nielsen", Nielsen's gain-ratio rule, or
    "trainlm", MATLAB trainlm's fixed factors mu_up and mu_down (the rules:
    host_learner/inverse_map/damping.py; why "nielsen": docs/inverse_map.md)."""
    mu_up: float = 10.0
    """"trainlm" rule: factor applied to mu after a step that did not lower the training
    error."""
    mu_down: float = 0.1
    """"trainlm" rule: factor applied to mu after a step that lowered the training error."""
    mu_max: float = 1e10
    """Training stops ("mu_max") when mu would exceed this without finding a better step."""
    min_grad: float = 1e-7
    """Training stops ("min_grad") when the hidden layer's ‖J1ᵀe‖₂ (scaled units, summed over
    samples) drops below."""
    max_epochs: int = 1000
    """Training stops ("max_epochs") after this many accepted Levenberg–Marquardt steps."""
    max_fail: int = 6
    """Training stops ("validation") after this many consecutive epochs without progress
    in the validation MSE (`min_val_improvement`); the best-validation weights are kept in
    every case."""
    min_val_improvement: float = 2e-3
    """Relative drop of the validation MSE that counts as progress: an epoch progresses if
    its validation MSE is below (1 − this) × that of the last epoch that did (epoch 0 to
    begin with). 0: any new best counts (MATLAB trainlm), and near the end of a fit, where
    the validation MSE falls in the fifth digit for tens or hundreds of epochs, when the
    fit stops is a matter of chance (docs/inverse_map.md)."""
    split: tuple[float, float, float] = (0.7, 0.15, 0.15)
    """Fractions of the samples drawn at random for training, validation and test."""
    torch_threads: int = 1
    """torch intra-op threads while training and predicting (restored afterwards); fixed so
    that results reproduce bit for bit (at any fixed count; different counts differ in the
    last bits). 1: on a shared machine 2 threads were much slower whenever other jobs held
    a core."""
    curvature_samples: int | None = 512
    """Training samples the Gauss–Newton matrix is built from each epoch; None: all of them
    (plain Levenberg–Marquardt, which any value ≥ n_train also gives). Each epoch takes the
    next block of this many columns of a permutation of the training split seeded by the
    fit's seed (a new permutation after each pass) and scales the matrix by n_train /
    curvature_samples. The gradient, every accept/reject test and the validation stay on
    the whole splits, so an accepted step always lowers the true training loss (squared
    error plus the output layer's tiny ridge term): the sampled matrix + mu·I is positive
    definite, its step a descent direction, and raising mu eventually finds a step that
    descends."""

    def __post_init__(self) -> None:
        check(self)
        checks = (
            (self.hidden >= 1, f"hidden must be ≥ 1, got {self.hidden}"),
            (self.mu > 0, f"mu must be > 0, got {self.mu}"),
            (
                self.damping in DAMPING_RULES,
                f"damping must be one of {', '.join(DAMPING_RULES)}, got {self.damping!r}",
            ),
            (self.mu_up > 1, f"mu_up must be > 1, got {self.mu_up}"),
            (0 < self.mu_down < 1, f"mu_down must lie in (0, 1), got {self.mu_down}"),
            (self.mu_max > self.mu, f"mu_max must exceed mu, got {self.mu_max}"),
            (self.min_grad >= 0, f"min_grad must be ≥ 0, got {self.min_grad}"),
            (self.max_epochs >= 0, f"max_epochs must be ≥ 0, got {self.max_epochs}"),
            (self.max_fail >= 1, f"max_fail must be ≥ 1, got {self.max_fail}"),
            (
                0 <= self.min_val_improvement < 1,
                f"min_val_improvement must lie in [0, 1), got {self.min_val_improvement}",
            ),
            (self.torch_threads >= 1, f"torch_threads must be ≥ 1, got {self.torch_threads}"),
            (
                self.curvature_samples is None or self.curvature_samples >= 1,
                f"curvature_samples must be ≥ 1 or None, got {self.curvature_samples}",
            ),
            (
                len(self.split) == 3 and all(f > 0 for f in self.split) and abs(sum(self.split) - 1) < 1e-9,
                f"split must be three positive fractions summing to 1, got {self.split}",
            ),
        )
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MapConfig:
        """A config as stored in a session or map file (`dataclasses.asdict`, through
        JSON): the split back to a tuple, and a setting absent because the config was
        recorded before it existed read as what that config meant (`TRAINLM_SETTINGS`),
        so that the recorded training replays bit for bit."""
        return read(cls, {**TRAINLM_SETTINGS, **data})
