"""The G2P reward, the learner's notion (Marjaninejad et al. 2019): how far the leg moved
the treadmill belt backward over one run, mm. The daemon only measures the belt's travel
(the run summary's `belt_travel_mm`, docs/protocol.md §6.3)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def reward_mm(summary: Mapping[str, Any]) -> float:
    """The reward of a finished run from its summary: its belt travel, mm, backward positive.

    A summary journaled before `belt_travel_mm` existed holds the same value as `reward_mm`.
    """
    if "belt_travel_mm" in summary:  # version 2 sends no `reward_mm`
        return float(summary["belt_travel_mm"])
    return float(summary["reward_mm"])
