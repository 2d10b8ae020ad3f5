"""Motor babbling (docs/learner.md): per motor, each tick the activation jumps with
probability 1/rate (about once a second) to a uniform value in [low, 1]; else it holds.
The first level is drawn like the rest, or (`start="lowest"`, the authors' code) is `low`.

A motor whose draws give no jump after the first tick (chance about e^-T for T seconds:
1.8 % per motor at 4 s, never in practice at 300 s) jumps once at the middle tick instead,
so that a short babble still varies every motor and its map can scale every column."""

from __future__ import annotations

import numpy as np

BABBLE_S = 300.0  #: five minutes
LOW = 0.15  #: the paper's minimum tension
#: Values of the babble settings' `babble_start`: how the first level is chosen.
BABBLE_STARTS = ("drawn", "lowest")


def babble_sequence(rng: np.random.Generator, *, duration_s: float = BABBLE_S,
                    rate_hz: float = 78.0, low: float = LOW, high: float = 1.0,
                    start: str = "drawn") -> np.ndarray:
    """An N×3 step-change activation sequence, N = duration_s × rate_hz (23,400 by default);
    `start` "lowest" holds every motor at `low` until its first jump (the same draws
    otherwise, so only that first hold differs)."""
    n = int(round(duration_s * rate_hz))
    jumps = rng.random((n, 3)) < 1.0 / rate_hz
    jumps[0] = True
    jumps[n // 2, ~jumps[1:].any(axis=0)] = True
    values = rng.uniform(low, high, size=(n, 3))
    if start == "lowest":
        values[0] = low
    # each tick holds the value drawn at the latest jump at or before it
    last_jump = np.maximum.accumulate(np.where(jumps, np.arange(n)[:, None], 0), axis=0)
    return np.take_along_axis(values, last_jump, axis=0)
