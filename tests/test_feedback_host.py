"""The host's half of feedback runs (docs/protocol.md §8.1): the settings `--feedback` and
`--delay-ms` stand for, and the option built from an inverse map, which the daemon accepts
and journals under the same record the session keeps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from host_learner.air.config import AirConfig
from host_learner.feedback import MAP_ARRAYS, FeedbackRun, feedback_run
from host_learner.feedback_config import FeedbackSettings, delay_ticks, parse_pid
from host_learner.inverse_map import InverseMap
from host_learner.map_config import MapConfig
from host_learner.settings import SettingError
from host_learner.treadmill_config import TreadmillConfig
from pi_controller.feedback import parse_feedback
from pi_controller.safety import SafetyLimits
from tests.feedback_option import desired_rows, map_arrays


def small_map(hidden: int = 4) -> InverseMap:
    """An inverse map with seeded weights on the scalers of tests/feedback_option."""
    arrays = map_arrays(hidden=hidden)
    theta = torch.from_numpy(np.concatenate([arrays["w1"].ravel(), arrays["w2"].ravel()]))
    scalers = {name: torch.from_numpy(arrays[name]) for name in ("x_min", "x_max", "y_min", "y_max")}
    return InverseMap(theta, scalers, MapConfig(hidden=hidden))


def test_pid_alone_is_the_authors_gains_and_pid_colon_sets_them() -> None:
    assert parse_pid("pid") == (4.0, 5.0, 0.05)
    assert parse_pid("pid:1,0,0.5") == (1.0, 0.0, 0.5)


@pytest.mark.parametrize(("ms", "rate", "ticks"), [(0, 78, 0), (50, 78, 4), (100, 78, 8),
                                                    (6.42, 78, 1), (6.41, 78, 0), (10, 100, 1)])
def test_the_delay_is_rounded_to_whole_ticks_at_the_rate(ms: float, rate: float, ticks: int) -> None:
    assert delay_ticks(ms, rate) == ticks


def test_off_by_default_and_recorded_settings_read_back() -> None:
    assert AirConfig().feedback.pid is None and TreadmillConfig().feedback.pid is None
    on = AirConfig(feedback=FeedbackSettings(pid=(4.0, 5.0, 0.05), delay_ms=50.0))
    assert AirConfig.from_dict(on.to_dict()) == on
    before = AirConfig().to_dict()
    del before["feedback"]  # a session recorded before feedback existed: open loop
    assert AirConfig.from_dict(before).feedback == FeedbackSettings()
    tread = TreadmillConfig(feedback=FeedbackSettings(pid=(1.0, 2.0, 0.0)))
    assert TreadmillConfig.from_dict(tread.to_dict()) == tread


@pytest.mark.parametrize(("settings", "field"), [
    ({"pid": (60.0, 5.0, 0.05)}, "pid"), ({"delay_ms": 10.0}, "delay_ms"),
    ({"pid": (4.0, 5.0, 0.05), "delay_ms": -1.0}, "delay_ms")])
def test_a_bad_recorded_setting_is_refused_naming_it(settings: dict, field: str) -> None:
    with pytest.raises(SettingError) as refused:
        FeedbackSettings(**settings)
    assert refused.value.name == field


def test_a_delay_over_the_protocols_ticks_is_refused_at_the_rate() -> None:
    with pytest.raises(SettingError, match="over the protocol's 1000"):
        AirConfig(feedback=FeedbackSettings(pid=(4.0, 5.0, 0.05), delay_ms=13_000.0))
    AirConfig(feedback=FeedbackSettings(pid=(4.0, 5.0, 0.05), delay_ms=12_800.0))


def test_the_option_carries_the_map_and_the_daemon_journals_the_sessions_record() -> None:
    inverse_map = small_map()
    desired = desired_rows(300)
    settings = FeedbackSettings(pid=(2.0, 1.0, 0.01), delay_ms=100.0)
    run = feedback_run(inverse_map, desired, settings, 78.0)
    option = run.option()
    for name, array in map_arrays().items():
        np.testing.assert_array_equal(option["map"][name], array)
    assert (option["p"], option["i"], option["d"], option["delay_ticks"]) == (2.0, 1.0, 0.01, 8)
    parsed = parse_feedback(option, len(desired), SafetyLimits())
    assert parsed.record() == run.record()
    # the map of the option is the InverseMap: the daemon's evaluation of it agrees
    np.testing.assert_allclose(parsed.weights.evaluate(desired), inverse_map.predict(desired),
                               rtol=0, atol=1e-12)


def test_the_record_changes_with_any_part_of_the_run() -> None:
    base = feedback_run(small_map(), desired_rows(50), FeedbackSettings(pid=(4.0, 5.0, 0.05)), 78.0)
    moved = base.desired.copy()
    moved[10, 3] += 1e-9
    arrays = {**base.arrays, "w2": base.arrays["w2"] * 1.0000001}
    others = [FeedbackRun(base.arrays, moved, base.p, base.i, base.d, base.delay_ticks),
              FeedbackRun(arrays, base.desired, base.p, base.i, base.d, base.delay_ticks),
              FeedbackRun(base.arrays, base.desired, base.p, base.i, 0.06, base.delay_ticks),
              FeedbackRun(base.arrays, base.desired, base.p, base.i, base.d, 1)]
    digests = {base.record()["sha256"], *(o.record()["sha256"] for o in others)}
    assert len(digests) == 5
    assert set(base.arrays) == set(MAP_ARRAYS)
