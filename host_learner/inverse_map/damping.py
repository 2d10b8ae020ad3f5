"""How the Levenberg–Marquardt loop moves its damping mu after each trial step
(`MapConfig.damping`; measurements in docs/inverse_map.md).

"trainlm" is MATLAB trainlm's rule: ×mu_up after a rejected step, ×mu_down after an
accepted one. Its mu settles where about every other trial is rejected, each rejection
a full projection of the training split wasted.

"nielsen" is Nielsen's rule (H. B. Nielsen, "Damping parameter in Marquardt's method",
IMM-REP-1999-05, DTU; also K. Madsen, H. B. Nielsen and O. Tingleff, "Methods for
non-linear least squares problems", 2nd ed., 2004, §3.2): after an accepted step mu is
multiplied by max(1/3, 1 − (2ρ − 1)³), where the gain ratio ρ is the loss reduction
achieved over the one the Gauss–Newton model predicted; after a rejected step it is
multiplied by ν, which starts at 2 and doubles with each rejection in a row. mu thus
falls by up to 3× while the model predicts well (ρ near 1), stays put at ρ = ½ and
rises as ρ drops towards 0, before steps start failing.

The predicted reduction. For the loss ‖e‖² and a step δ solving (S + mu·I) δ = g
(g = J1ᵀe), the linear model e − Jδ predicts ‖e‖² − ‖e − Jδ‖² = 2δᵀg − δᵀSδ, and
Sδ = g − mu·δ makes that δᵀg + mu‖δ‖² (positive whenever g ≠ 0). With δ2 eliminated
(`gauss_newton`) the output layer's part vanishes, its gradient being zero at W2*.
"""

from __future__ import annotations

from typing import Protocol

import torch

from host_learner.map_config import MapConfig

#: Floor of mu after successful steps, so that it never underflows to 0 (and a rejection
#: can always raise it again).
MU_MIN = 1e-20
#: Nielsen's rule: the largest decrease of mu after one accepted step (÷3), and ν's start.
NIELSEN_MAX_DECREASE = 1 / 3
NIELSEN_NU_START = 2.0


class Damping(Protocol):
    """The damping mu of one training, moved after each trial step."""

    mu: float

    def rejected(self) -> None:
        """The trial at the current mu did not lower the loss (or S + mu·I was not
        positive definite): raise mu."""

    def accepted(self, gain: float) -> None:
        """The trial lowered the loss; `gain` is ρ, the reduction over the predicted one."""


class TrainlmDamping:
    """MATLAB trainlm's rule: ×mu_up on rejection, ×mu_down on acceptance."""

    def __init__(self, config: MapConfig) -> None:
        self.mu = config.mu
        self._up, self._down = config.mu_up, config.mu_down

    def rejected(self) -> None:
        self.mu *= self._up

    def accepted(self, gain: float) -> None:
        self.mu = max(self.mu * self._down, MU_MIN)


class NielsenDamping:
    """Nielsen's rule (module docstring)."""

    def __init__(self, config: MapConfig) -> None:
        self.mu = config.mu
        self._nu = NIELSEN_NU_START

    def rejected(self) -> None:
        self.mu *= self._nu
        self._nu *= 2

    def accepted(self, gain: float) -> None:
        self.mu = max(self.mu * max(NIELSEN_MAX_DECREASE, 1 - (2 * gain - 1) ** 3), MU_MIN)
        self._nu = NIELSEN_NU_START


def damping_for(config: MapConfig) -> Damping:
    """A fresh damping at config.mu with the rule config.damping names."""
    return NielsenDamping(config) if config.damping == "nielsen" else TrainlmDamping(config)


def predicted_reduction(delta: torch.Tensor, gradient: torch.Tensor, mu: float) -> float:
    """δᵀg + mu‖δ‖², the loss reduction the Gauss–Newton model predicts for the step δ
    (module docstring); both flat, scaled units."""
    return float(torch.dot(delta, gradient)) + mu * float(torch.dot(delta, delta))
