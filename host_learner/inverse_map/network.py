"""The network of the inverse map: 6 → hidden → k, tanh hidden units, linear outputs.

Samples are columns throughout the training code: inputs are scaled to [−1, 1] per
column and carry a row of ones (the bias input), (n_in + 1, N); the hidden layer is
kept with its row of ones too, h̃ = [h; 1], (hidden + 1, N), so that both layers are one
matrix product each: h = tanh(W1 a), y = W2 h̃. The flat parameter vector is
[W1 row-major, W2 row-major]; the last column of each matrix is its bias.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class NetShape(NamedTuple):
    """Layer sizes of the network."""

    n_in: int
    hidden: int
    n_out: int

    @property
    def n_hidden_params(self) -> int:
        """Weights and biases of the hidden layer, W1 (105 for 6 → 15 → 3)."""
        return self.hidden * (self.n_in + 1)

    @property
    def n_params(self) -> int:
        """Weights and biases of both layers (153 for 6 → 15 → 3)."""
        return self.n_hidden_params + self.n_out * (self.hidden + 1)


def nguyen_widrow(n_out: int, n_in: int, rng: np.random.Generator) -> np.ndarray:
    """Nguyen–Widrow weights of a tanh layer for inputs in [−1, 1], (n_out, n_in + 1).

    Each unit's weight vector has a random direction and length β = 0.7 · n_out^(1/n_in);
    its bias is uniform in [−β, β], so the units' active regions tile the input cube. The
    last column is the bias.
    """
    beta = 0.7 * n_out ** (1.0 / n_in)
    weights = rng.uniform(-0.5, 0.5, size=(n_out, n_in))
    weights *= beta / np.linalg.norm(weights, axis=1, keepdims=True)
    biases = rng.uniform(-beta, beta, size=(n_out, 1))
    return np.hstack([weights, biases])


def unpack(theta: torch.Tensor, shape: NetShape) -> tuple[torch.Tensor, torch.Tensor]:
    """Views of the flat parameters as W1 (hidden × n_in+1) and W2 (n_out × hidden+1)."""
    n1 = shape.n_hidden_params
    return (
        theta[:n1].view(shape.hidden, shape.n_in + 1),
        theta[n1:].view(shape.n_out, shape.hidden + 1),
    )


def augment(x: torch.Tensor) -> torch.Tensor:
    """Append a row of ones (the bias input) to a feature-major (features × N) array."""
    return torch.cat([x, torch.ones(1, x.shape[1], dtype=x.dtype)])


def forward(theta: torch.Tensor, inputs: torch.Tensor, shape: NetShape) -> torch.Tensor:
    """Network output in scaled units, (n_out, N), for scaled inputs with a row of ones
    appended, (n_in + 1, N); differentiable by autograd (no `out=` arrays)."""
    w1, w2 = unpack(theta, shape)
    return torch.addmm(w2[:, -1:], w2[:, :-1], torch.tanh(w1 @ inputs))


def to_unit(values: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Map [lo, hi] per column to [−1, 1]."""
    return 2 * (values - lo) / (hi - lo) - 1


def from_unit(values: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Map [−1, 1] per column back to [lo, hi]."""
    return (values + 1) * (hi - lo) / 2 + lo
