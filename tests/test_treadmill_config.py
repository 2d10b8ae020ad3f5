"""TreadmillConfig: what session.json stores, and how older sessions read back."""

from __future__ import annotations

from host_learner.map_config import DEFAULT_LAG_TICKS
from host_learner.treadmill import TreadmillConfig


def test_config_round_trips_through_session_json_form() -> None:
    config = TreadmillConfig(babble_s=30.0, lag_ticks=3)
    assert TreadmillConfig.from_dict(config.to_dict()) == config
    assert TreadmillConfig().lag_ticks == DEFAULT_LAG_TICKS


def test_a_session_from_before_the_lag_resumes_without_one() -> None:
    stored = TreadmillConfig().to_dict()
    del stored["lag_ticks"]
    assert TreadmillConfig.from_dict(stored).lag_ticks == 0
