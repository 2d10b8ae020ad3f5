"""The training data's checks and its seeded train/validation/test split."""

from __future__ import annotations

import numpy as np

from host_learner.dataset import check_pair, column_label
from host_learner.errors import DataError
from host_learner.seeds import generator

#: Smallest number of samples each of the train, validation and test splits may have.
MIN_SAMPLES_PER_SPLIT = 3
#: Independent random streams of a fit's seed (`host_learner.seeds`): the split, the
#: initial weights and the samples of the Gauss–Newton matrix.
SPLIT_STREAM, INIT_STREAM, CURVATURE_STREAM = 0, 1, 2


def check_training_data(
    kin: np.ndarray, act: np.ndarray, split: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Validate data for a first fit: `check_pair`, enough samples, no constant column."""
    kin, act = check_pair(kin, act)
    check_enough_samples(len(kin), split)
    for name, array in (("kinematics", kin), ("activations", act)):
        constant = np.flatnonzero(np.ptp(array, axis=0) == 0)
        if constant.size:
            column = int(constant[0])
            value = float(array[0, column])
            raise DataError(
                f"{column_label(name, column, array.shape[1])} is constant ({value!r}): "
                "scaling to [−1, 1] would divide by zero"
            )
    return kin, act


def check_enough_samples(n: int, split: tuple[float, float, float]) -> None:
    """DataError unless n samples give every split at least MIN_SAMPLES_PER_SPLIT."""
    needed = min_samples(split)
    if n < needed:
        percent = "/".join(f"{100 * f:g}" for f in split)
        raise DataError(f"need at least {needed} samples to split {percent}, got {n}")


def split_sizes(n: int, split: tuple[float, float, float]) -> tuple[int, int, int]:
    """Train, validation and test counts for n samples (validation and test rounded)."""
    n_val = round(n * split[1])
    n_test = round(n * split[2])
    return n - n_val - n_test, n_val, n_test


def min_samples(split: tuple[float, float, float]) -> int:
    """Fewest samples for which every split gets at least MIN_SAMPLES_PER_SPLIT."""
    n = 1
    while min(split_sizes(n, split)) < MIN_SAMPLES_PER_SPLIT:
        n += 1
    return n


def split_indices(
    n: int, split: tuple[float, float, float], seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeded random train/validation/test index arrays over n samples."""
    order = generator(seed, SPLIT_STREAM).permutation(n)
    n_train, n_val, _ = split_sizes(n, split)
    return order[:n_train], order[n_train : n_train + n_val], order[n_train + n_val :]
