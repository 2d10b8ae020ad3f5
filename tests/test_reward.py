"""The G2P reward is defined on the host, from the belt travel the daemon measures."""

from __future__ import annotations

import numpy as np

from host_learner.client import RunResult
from host_learner.reward import reward_mm


def test_the_reward_is_the_belt_travel() -> None:
    summary = {"belt_travel_mm": 42.5, "reward_mm": 42.5, "mean_power_w": 1.0}
    assert reward_mm(summary) == 42.5
    result = RunResult("r", "complete", {"treadmill_mm": np.array([0.0, 42.5])}, summary)
    assert result.reward_mm == 42.5


def test_a_summary_journaled_before_belt_travel_mm_still_has_its_reward() -> None:
    assert reward_mm({"reward_mm": -3.0}) == -3.0


def test_a_version_2_summary_without_reward_mm_has_its_reward() -> None:
    assert reward_mm({"belt_travel_mm": 7.5, "mean_power_w": 1.0}) == 7.5
