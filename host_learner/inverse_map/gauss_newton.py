"""The Gauss–Newton algebra of the inverse map's training, in closed form, with its
derivation. Notation as in `network`: a = [x; 1] (n_in + 1 rows), h = tanh(W1 a),
h̃ = [h; 1], y = W2 h̃, targets T, residual e = T − y, all in scaled units, samples as
columns; w is W2 without its bias column, g = 1 − h² (the tanh's derivative).

Separable least squares. The outputs are linear in W2, so for a given hidden layer the
best output layer has a closed form,

    W2*(W1) = (T h̃ᵀ) (G + λI)⁻¹,   G = Σ_n h̃ h̃ᵀ   ((hidden + 1)²),

the minimiser of ‖T − W2 h̃‖² + λ‖W2‖², and training runs Levenberg–Marquardt on W1
alone, on the reduced problem: min over W1 of that loss at W2*(W1) (variable
projection, Golub and Pereyra 1973; the step below is Kaufman's 1975 variant).
`project` evaluates a hidden layer this way. The ridge λ is OUTPUT_RIDGE × G's mean
diagonal: without it, hidden units that saturate or coincide make G singular to
rounding, W2* noisy and the loss jump between trial steps; with it the loss is a smooth
function of W1, and λ‖W2‖² is far below the fit's error.

The Jacobian. For output k at one sample,

    ∂y_k/∂W1[i, m] = w[k, i] g_i a_m,      ∂y_k/∂W2[j, l] = δ_kj h̃_l,

so the blocks of JᵀJ, summed over samples and outputs, are

    J1ᵀJ1 [(i, m), (i', m')] = (wᵀw)[i, i'] · R[(i, m), (i', m')],  R = Σ_n g_i g_i' a_m a_m',
    J1ᵀJ2 [(i, m), (k, l)]   = w[k, i] · Q[(i, m), l],               Q = Σ_n g_i a_m h̃_l,
    J2ᵀJ2                    = I_k ⊗ G.

R, Q and G do not involve W2: one pass over the samples gives all three
(`curvature_sums`), and the output weights enter only as the small factors w.

The reduced step. At W2 = W2*(W1) the output layer's gradient of the loss,
J2ᵀe − λW2, is zero. The Gauss–Newton system of both layers (the ridge adds λI to the
output block), damped by mu on W1 only,

    [ J1ᵀJ1 + mu·I   J1ᵀJ2        ] [δ1]   [J1ᵀe]
    [ J2ᵀJ1          I ⊗ (G + λI) ] [δ2] = [ 0  ],

gives, with δ2 eliminated, (S + mu·I) δ1 = J1ᵀe for the Schur complement

    S = J1ᵀJ1 − J1ᵀJ2 (I ⊗ (G + λI))⁻¹ J2ᵀJ1 = (R − Q (G + λI)⁻¹ Qᵀ) ⊙ (wᵀw ⊗ 𝟙),

where 𝟙 is the (n_in + 1)² matrix of ones: block k of J1ᵀJ2 is Q with its rows scaled
by w[k, i], so the sum over k of those blocks' products factors the same way as J1ᵀJ1
(`reduced_matrix`). The system is 105 × 105 for 6 → 15 → 3 instead of 153 × 153, and
a trial step is W1 + δ1 with the output layer solved again, not W2 + δ2. The gradient
of the reduced problem is J1ᵀe at W2* (`hidden_gradient`).

Cost per sample: R from symmetric pair products, (hidden pairs) × (input pairs) =
120 × 28 multiply-adds, Q 105 × 16, G 16 × 16: about 5,300, computed in chunks of
samples so that the temporaries stay in cache.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
import torch

#: Samples per chunk when accumulating R and Q: bounds memory at a few MB whatever N is
#: and keeps the temporaries in cache.
CHUNK_SAMPLES = 2048
#: The output layer's ridge λ as a multiple of G's mean diagonal (module docstring): G + λI
#: has a condition number below about 1e10 whatever the hidden units do.
OUTPUT_RIDGE = 1e-10


class Projection(NamedTuple):
    """A hidden layer on the training split with its least-squares output layer."""

    w1: torch.Tensor
    """Hidden-layer weights (hidden × n_in + 1)."""
    w2: torch.Tensor
    """Output-layer weights W2*(W1) (n_out × hidden + 1)."""
    stack: torch.Tensor
    """h̃ on the training split with the targets below it, [h̃; T] (hidden + 1 + n_out, N):
    one product with h̃ᵀ gives both G and T h̃ᵀ."""
    residual: torch.Tensor
    """e = T − W2 h̃ (n_out, N)."""
    loss: float
    """‖e‖² + λ‖W2‖², the reduced problem's loss, scaled units."""

    @property
    def hidden(self) -> torch.Tensor:
        """h̃ (hidden + 1, N), a view into `stack`."""
        return self.stack[: len(self.stack) - len(self.residual)]


class CurvatureSums(NamedTuple):
    """The sample sums JᵀJ is made of (module docstring)."""

    r: torch.Tensor
    """R, (hidden·(n_in+1))², rows and columns (i, m) row-major."""
    q: torch.Tensor
    """Q, (hidden·(n_in+1)) × (hidden + 1)."""
    gram: torch.Tensor
    """G, (hidden + 1)²."""


def ridged_cholesky(gram: torch.Tensor) -> tuple[torch.Tensor, float]:
    """(lower Cholesky factor of G + λI, λ), λ = OUTPUT_RIDGE × G's mean diagonal."""
    ridge = OUTPUT_RIDGE * float(gram.diagonal().mean())
    return torch.linalg.cholesky(gram + ridge * torch.eye(len(gram), dtype=gram.dtype)), ridge


def project(
    w1: torch.Tensor, inputs: torch.Tensor, target: torch.Tensor, into: Projection | None = None
) -> Projection:
    """The hidden layer W1 on (inputs, target) with its least-squares output layer.

    The training-sized arrays are written into those of `into` (a projection on the same
    target, no longer needed) when given, so that a training loop does not allocate them
    at every trial.
    """
    n_hidden = w1.shape[0]
    if into is None:
        stack = torch.cat([torch.ones(n_hidden + 1, inputs.shape[1], dtype=inputs.dtype), target])
        residual = target.new_empty(target.shape)
    else:
        stack, residual = into.stack, into.residual
    hidden = stack[: n_hidden + 1]
    torch.mm(w1, inputs, out=stack[:n_hidden]).tanh_()
    products = stack @ hidden.T  # [G; T h̃ᵀ]
    factor, ridge = ridged_cholesky(products[: n_hidden + 1])
    w2 = torch.cholesky_solve(products[n_hidden + 1 :].T, factor).T
    torch.addmm(stack[n_hidden + 1 :], w2, hidden, alpha=-1, out=residual)
    flat = residual.view(-1)
    loss = float(torch.dot(flat, flat)) + ridge * float(torch.sum(w2 * w2))
    return Projection(w1, w2, stack, residual, loss)


def hidden_gradient(
    w2: torch.Tensor, inputs: torch.Tensor, hidden: torch.Tensor, residual: torch.Tensor
) -> torch.Tensor:
    """J1ᵀe, (hidden × n_in + 1): Σ_n ((wᵀ e) ⊙ g) aᵀ over the given samples, chunk by
    chunk so that the hidden × chunk temporaries stay in cache."""
    w_t = w2[:, :-1].T
    out = inputs.new_zeros(w_t.shape[0], inputs.shape[0])
    for start in range(0, inputs.shape[1], CHUNK_SAMPLES):
        h = hidden[:-1, start : start + CHUNK_SAMPLES]
        back = w_t @ residual[:, start : start + CHUNK_SAMPLES]
        back = torch.addcmul(back, back * h, h, value=-1)  # (wᵀe) ⊙ (1 − h²)
        out.addmm_(back, inputs[:, start : start + CHUNK_SAMPLES].T)
    return out


@lru_cache(maxsize=8)
def _symmetric_pairs(n: int) -> tuple[torch.Tensor, int]:
    """The number of the pair (min(i, j), max(i, j)) in the row-by-row order of the upper
    triangle of an n × n matrix, as an n × n matrix, and the count of pairs."""
    rows, cols = torch.triu_indices(n, n)
    number = torch.empty(n, n, dtype=torch.long)
    number[rows, cols] = torch.arange(len(rows))
    number[cols, rows] = torch.arange(len(rows))
    return number, len(rows)


@lru_cache(maxsize=8)
def _r_index(n_hidden: int, n_aug: int) -> torch.Tensor:
    """For each entry ((i, m), (i', m')) of R, its position in the flattened (hidden pairs
    × input pairs) accumulator."""
    h_number, _ = _symmetric_pairs(n_hidden)
    a_number, a_pairs = _symmetric_pairs(n_aug)
    n1 = n_hidden * n_aug
    return (h_number[:, None, :, None] * a_pairs + a_number[None, :, None, :]).reshape(n1, n1)


def _pair_products(x: torch.Tensor) -> torch.Tensor:
    """Rows x_i ⊙ x_j for i ≤ j in the row-by-row order of `_symmetric_pairs`,
    (n(n+1)/2) × N: one broadcast product per row i into a slice of the result, faster
    than index gathers for wide x."""
    n = x.shape[0]
    out = x.new_empty(n * (n + 1) // 2, x.shape[1])
    row = 0
    for i in range(n):
        torch.mul(x[i : i + 1], x[i:], out=out[row : row + n - i])
        row += n - i
    return out


def curvature_sums(inputs: torch.Tensor, hidden: torch.Tensor) -> CurvatureSums:
    """R, Q and G over the given samples: inputs a (n_in + 1, N), hidden h̃ (hidden + 1, N)."""
    n_hidden, n_aug = hidden.shape[0] - 1, inputs.shape[0]
    r_pairs = inputs.new_zeros(n_hidden * (n_hidden + 1) // 2, n_aug * (n_aug + 1) // 2)
    q = inputs.new_zeros(n_hidden * n_aug, n_hidden + 1)
    for start in range(0, inputs.shape[1], CHUNK_SAMPLES):
        a = inputs[:, start : start + CHUNK_SAMPLES]
        h_aug = hidden[:, start : start + CHUNK_SAMPLES]
        h = h_aug[:-1]
        g = torch.addcmul(torch.ones(()), h, h, value=-1)
        r_pairs.addmm_(_pair_products(g), _pair_products(a).T)
        q.addmm_((g[:, None, :] * a[None]).view(-1, a.shape[1]), h_aug.T)
    return CurvatureSums(r_pairs.flatten()[_r_index(n_hidden, n_aug)], q, hidden @ hidden.T)


def reduced_matrix(w2: torch.Tensor, sums: CurvatureSums) -> torch.Tensor:
    """S = (R − Q (G + λI)⁻¹ Qᵀ) ⊙ (wᵀw ⊗ 𝟙), the Gauss–Newton matrix of the reduced
    problem (λ from these sums' G, as in `project`)."""
    w = w2[:, :-1]
    n_aug = len(sums.q) // w.shape[1]
    half = torch.linalg.solve_triangular(ridged_cholesky(sums.gram)[0], sums.q.T, upper=False)  # L⁻¹ Qᵀ
    weights = torch.kron(w.T @ w, torch.ones(n_aug, n_aug, dtype=w.dtype))
    return (sums.r - half.T @ half).mul_(weights)


class CurvatureSample:
    """The training columns the Gauss–Newton matrix is built from, epoch by epoch
    (`MapConfig.curvature_samples`).

    Consecutive blocks of `size` columns of a seeded permutation of the n training
    samples, a fresh permutation whenever fewer than `size` remain: every sample enters
    the estimate once per pass. With `size` None or ≥ n, every epoch uses all samples.
    """

    def __init__(self, n: int, size: int | None, rng: np.random.Generator) -> None:
        self.n = n
        self.size = n if size is None else min(size, n)
        self._rng = rng
        self._order = np.empty(0, dtype=np.int64)
        self._next = self.n  # the first block draws the first permutation

    def columns(self) -> torch.Tensor | None:
        """This epoch's training columns (sorted), or None for all of them."""
        if self.size == self.n:
            return None
        if self._next + self.size > self.n:
            self._order, self._next = self._rng.permutation(self.n), 0
        block = self._order[self._next : self._next + self.size]
        self._next += self.size
        return torch.from_numpy(np.sort(block))

    def matrix(self, at: Projection, inputs: torch.Tensor) -> torch.Tensor:
        """S at `at` over this epoch's columns, scaled by n/size (S is linear in the sums
        R, Q, G taken together, and λ scales with G)."""
        columns = self.columns()
        if columns is None:
            return reduced_matrix(at.w2, curvature_sums(inputs, at.hidden))
        sums = curvature_sums(inputs.index_select(1, columns), at.hidden.index_select(1, columns))
        return reduced_matrix(at.w2, sums).mul_(self.n / self.size)
