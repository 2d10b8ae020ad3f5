"""Tracking errors, coverage shares and the trajectory file format, against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from host_learner.air.metrics import (
    near_limit_mask,
    percent_difference,
    rmse_per_joint,
    second_half_summed_mse,
    share_near_limits,
    tracking_mse,
)
from host_learner.air.waypoints import TrajectoryFileError, check_within, parse
from host_learner.errors import DataError


def test_mse_averages_over_samples_and_joints() -> None:
    desired = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0]])
    actual = np.array([[1.0, 0.0], [1.0, 0.0], [2.0, 1.0]])
    # squared errors 1, 0, 0, 4, 0, 9 → 14 / 6
    assert tracking_mse(desired, actual) == pytest.approx(14 / 6)


def test_the_authors_error_sums_each_joint_s_mse_over_the_second_half() -> None:
    desired = np.zeros((4, 2))
    actual = np.array([[9.0, 9.0], [9.0, 9.0], [1.0, 2.0], [3.0, 0.0]])
    # second half: hip errors 1, 3 → m.s.e. 5; knee 2, 0 → 2; summed 7 (the first half unseen)
    assert second_half_summed_mse(desired, actual) == pytest.approx(7.0)


def test_rmse_per_joint_and_masked() -> None:
    desired = np.zeros((4, 2))
    actual = np.array([[3.0, 1.0], [4.0, 1.0], [0.0, 1.0], [0.0, 5.0]])
    hip = np.sqrt((9 + 16) / 4)
    knee = np.sqrt((1 + 1 + 1 + 25) / 4)
    assert rmse_per_joint(desired, actual) == pytest.approx([hip, knee])
    mask = np.array([True, True, False, False])
    assert rmse_per_joint(desired, actual, mask) == pytest.approx([np.sqrt(12.5), 1.0])


def test_metrics_refuse_mismatched_or_empty_input() -> None:
    with pytest.raises(DataError):
        tracking_mse(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(DataError):
        rmse_per_joint(np.zeros((2, 2)), np.zeros((2, 2)), np.array([False, False]))


def test_percent_difference_is_negative_where_refined_is_lower() -> None:
    assert percent_difference(np.array([50.0, 150.0]), np.array([100.0, 100.0])).tolist() == [-50.0, 50.0]
    with pytest.raises(DataError):
        percent_difference(np.array([1.0]), np.array([0.0]))


def test_share_near_limits_counts_a_sample_once() -> None:
    limits = np.array([[-60.0, 60.0], [-110.0, 10.0]])  # bands 6° wide on both joints
    angles = np.array([
        [-55.0, -50.0],  # hip near its lower limit
        [0.0, 5.0],  # knee near its upper limit
        [58.0, -108.0],  # both near: counted once
        [0.0, -50.0],  # neither
        [-53.9, -103.9],  # just outside both bands
    ])
    mask = near_limit_mask(angles, limits)
    assert mask.tolist() == [[True, False], [False, True], [True, True], [False, False], [False, False]]
    assert share_near_limits(angles, limits) == pytest.approx(3 / 5)
    with pytest.raises(DataError):
        near_limit_mask(angles, np.array([[60.0, -60.0], [-110.0, 10.0]]))


POINTS = """
# a comment line
start  0 -40
hold   2.0        # 156 ticks at 78 Hz
ramp   20 -  1.0
smooth -  -80 0.5
"""


def test_a_trajectory_file_samples_holds_ramps_and_smooth_moves() -> None:
    path = parse(POINTS, "p.g2pt").sample(78.0)
    assert len(path.angles_deg) == 1 + 156 + 78 + 39
    hold = path.angles_deg[1:157]
    assert np.all(hold == [0.0, -40.0])
    ramp = path.angles_deg[157:235]
    assert np.allclose(np.diff(ramp[:, 0]), 20 / 78) and np.all(ramp[:, 1] == -40.0)
    smooth = path.angles_deg[235:]
    assert smooth[-1].tolist() == [20.0, -80.0] and np.all(smooth[:, 0] == 20.0)
    steps = np.diff(np.concatenate([[-40.0], smooth[:, 1]]))
    assert abs(steps[0]) < abs(steps[len(steps) // 2])  # eases in: slow at the start
    halves = path.hold_second_halves()
    assert halves.sum() == 78 and np.flatnonzero(halves).tolist() == list(range(79, 157))
    assert path.kinematics().shape == (len(path.angles_deg), 6)


@pytest.mark.parametrize(("text", "message"), [
    ("hold 1\n", "p.g2pt:1: field 1: the first segment must be `start`"),
    ("start 0 -40\nramp 10 x 1\n", "p.g2pt:2: field 3 (knee_deg): 'x' is not a number"),
    ("start 0 -40\nramp 10 -20 0\n", "p.g2pt:2: field 4 (seconds): must be > 0"),
    ("start 0 -40\n\nwiggle 1\n", "p.g2pt:3: field 1: unknown segment 'wiggle'"),
    ("start 0 -40\nramp 10 -20\n", "p.g2pt:2: ramp takes 3 values, got 2"),
    ("start 0 -\nhold 1\n", "p.g2pt:1: field 3 (knee_deg): `start` needs both angles"),
    ("start 0 -40\nhold inf\n", "p.g2pt:2: field 2 (seconds): must be finite"),
    ("start 0 -40\n", "needs a `start` line and at least one segment"),
])
def test_a_malformed_file_names_its_line_and_field(text: str, message: str) -> None:
    with pytest.raises(TrajectoryFileError) as err:
        parse(text, "p.g2pt")
    assert message in str(err.value)


def test_postures_outside_a_range_are_named_with_the_distance() -> None:
    waypoints = parse("start 0 -40\nramp 65 - 1\nramp - -112.5 1\n", "p.g2pt")
    problems = check_within(waypoints, np.array([-60.0, -110.0]), np.array([60.0, 10.0]), "outside")
    assert problems == [
        "p.g2pt:2: hip 65° is 5.0° above outside [-60.0°, 60.0°]",
        "p.g2pt:3: knee -112.5° is 2.5° below outside [-110.0°, 10.0°]",
    ]
