"""Levenberg–Marquardt training on the hidden layer of the separable problem
(`gauss_newton`): each epoch computes the gradient and the Gauss–Newton matrix at the
current weights, then solves (S + mu·I) δ = J1ᵀe for rising mu until a step lowers the
training loss; how mu moves is the damping rule (`damping`). Training stops, as MATLAB
trainlm's does, at max_epochs, when mu would pass mu_max, when the gradient falls below
min_grad, or after max_fail epochs without progress in the validation error (what counts
as progress: `MapConfig.min_val_improvement`); the best-validation weights are kept in
every case (settings: `MapConfig`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from host_learner.inverse_map.damping import damping_for, predicted_reduction
from host_learner.inverse_map.gauss_newton import CurvatureSample, Projection, hidden_gradient, project
from host_learner.inverse_map.network import NetShape, forward
from host_learner.map_config import MapConfig

#: Called after every epoch with (epoch, validation MSE in the targets' units).
EpochCallback = Callable[[int, float], None]


@dataclass
class Split:
    """Scaled inputs with a row of ones, (n_in + 1, N), and scaled targets, (n_out, N)."""

    inputs: torch.Tensor
    target: torch.Tensor


@dataclass
class Outcome:
    """The kept weights and what the training did."""

    w1: torch.Tensor
    w2: torch.Tensor
    epochs: int
    """Accepted steps."""
    trial_steps: int
    """Trial steps evaluated (accepted and rejected)."""
    best_epoch: int
    """Epoch whose weights were kept (0: the starting hidden layer)."""
    train_mse_per_epoch: list[float]
    val_mse_per_epoch: list[float]
    stop_reason: str
    """"validation", "max_epochs", "mu_max" or "min_grad"."""


def trainlm(
    w1: torch.Tensor,
    train: Split,
    val: Split,
    config: MapConfig,
    unit_mse: Callable[[torch.Tensor], float],
    curvature: CurvatureSample,
    on_epoch: EpochCallback | None = None,
) -> Outcome:
    """Train from the hidden layer `w1` (epoch 0: it with its least-squares output layer).

    `unit_mse(residual)` converts a scaled residual (n_out × N) to an MSE in target units;
    early stopping compares validation MSEs in those units. The gradient and every
    accept/reject test use the whole training split; `curvature` picks the samples of the
    Gauss–Newton matrix.
    """
    damping = damping_for(config)
    shape = NetShape(w1.shape[1] - 1, w1.shape[0], train.target.shape[0])
    now = project(w1, train.inputs, train.target)
    spare: Projection | None = None  # a projection whose arrays the next trial overwrites

    def validation_mse(at: Projection) -> float:
        theta = torch.cat([at.w1.flatten(), at.w2.flatten()])
        return unit_mse(val.target - forward(theta, val.inputs, shape))

    train_hist, val_hist = [unit_mse(now.residual)], [validation_mse(now)]
    best, best_epoch, progress_epoch, fails = now, 0, 0, 0
    stop_reason, epoch, trial_steps = "max_epochs", 0, 0
    while epoch < config.max_epochs:
        gradient = hidden_gradient(now.w2, train.inputs, now.hidden, now.residual).view(-1)
        if float(torch.linalg.vector_norm(gradient)) < config.min_grad:
            stop_reason = "min_grad"
            break
        jtj = curvature.matrix(now, train.inputs)
        trial = None
        while trial is None:
            damped = jtj.clone()
            damped.diagonal().add_(damping.mu)
            factor, info = torch.linalg.cholesky_ex(damped)
            if int(info) == 0:  # not positive definite at this mu: a failed step
                delta = torch.cholesky_solve(gradient[:, None], factor).view_as(now.w1)
                candidate = project(now.w1 + delta, train.inputs, train.target, into=spare)
                trial_steps += 1
                if candidate.loss < now.loss:
                    trial = candidate
                    damping.accepted((now.loss - candidate.loss)
                                     / predicted_reduction(delta.view(-1), gradient, damping.mu))
                    break
                spare = candidate
            damping.rejected()
            if damping.mu > config.mu_max:
                break
        if trial is None:
            stop_reason = "mu_max"
            break
        spare = now  # only the kept weights of `best` are read later, not its arrays
        now = trial
        epoch += 1
        train_hist.append(unit_mse(now.residual))
        val_hist.append(validation_mse(now))
        if on_epoch is not None:
            on_epoch(epoch, val_hist[-1])
        if val_hist[-1] < val_hist[best_epoch]:
            best, best_epoch = now, epoch
        if val_hist[-1] < (1 - config.min_val_improvement) * val_hist[progress_epoch]:
            progress_epoch, fails = epoch, 0
        else:
            fails += 1
            if fails >= config.max_fail:
                stop_reason = "validation"
                break
    return Outcome(best.w1, best.w2, epoch, trial_steps, best_epoch, train_hist, val_hist, stop_reason)
