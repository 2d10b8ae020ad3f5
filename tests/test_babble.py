"""The babble sequence: step changes held about a second, and the authors' start at the
lowest level, which changes the first hold and nothing else."""

from __future__ import annotations

import numpy as np

from host_learner.babble import LOW, babble_sequence


def test_a_babble_holds_each_level_and_stays_in_its_band() -> None:
    acts = babble_sequence(np.random.default_rng(3), duration_s=60.0)
    assert acts.shape == (60 * 78, 3) and acts.min() >= LOW and acts.max() <= 1.0
    changes = (np.diff(acts, axis=0) != 0).sum(axis=0)
    assert np.all((changes > 30) & (changes < 90))  # about once a second per motor


def test_starting_at_the_lowest_level_changes_only_the_first_hold() -> None:
    drawn = babble_sequence(np.random.default_rng(3), duration_s=60.0)
    lowest = babble_sequence(np.random.default_rng(3), duration_s=60.0, start="lowest")
    for m in range(3):
        first_jump = int(np.argmax(drawn[:, m] != drawn[0, m]))
        assert np.all(lowest[:first_jump, m] == LOW) and drawn[0, m] != LOW
        assert np.array_equal(lowest[first_jump:, m], drawn[first_jump:, m])


def test_a_motor_that_would_never_jump_jumps_once_at_the_middle_and_the_rest_is_unchanged() -> None:
    n = 2 * 78
    for seed in range(200):  # the first seed whose 2-second draws leave a motor without a jump
        jumps = np.random.default_rng(seed).random((n, 3)) < 1.0 / 78
        quiet = ~jumps[1:].any(axis=0)
        if quiet.any():
            break
    assert quiet.any() and not quiet.all()
    acts = babble_sequence(np.random.default_rng(seed), duration_s=2.0)
    for m in range(3):
        changes = np.flatnonzero(np.diff(acts[:, m]) != 0) + 1
        if quiet[m]:
            assert changes.tolist() == [n // 2]
        else:
            assert set(changes) <= set(np.flatnonzero(jumps[:, m]))
