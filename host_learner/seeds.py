"""Independent random streams of one experiment seed: every draw of a session comes from
numpy's SeedSequence of (seed, spawn key), so a resumed or replayed session draws exactly
what an uninterrupted one would, and two streams never overlap."""

from __future__ import annotations

import numpy as np

#: The spawn keys of an experiment's streams, the same in every kind of session.
BABBLE_KEY = 0  #: the babbling activations
FEATURE_KEY = 1  #: the feature draws (then the attempt's or trajectory's index)
TRAIN_KEY = 2  #: each map version's split and initialisation (then the version)


def derived_seed(seed: int, *key: int) -> int:
    """A 32-bit seed of the stream (seed, key), for code that takes an int seed (map fits)."""
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1)[0])


def generator(seed: int, *key: int) -> np.random.Generator:
    """A numpy generator of the stream (seed, key)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
