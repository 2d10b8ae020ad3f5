"""Kinematics: resampling by timestamps, the 5-point derivative, the low-pass, row layout."""

from __future__ import annotations

import numpy as np
import pytest

from host_learner.dataset import Accumulator, kinematics_and_activations_from_log
from host_learner.errors import DataError
from host_learner.kinematics import (
    derivative_5pt,
    joint_kinematics,
    lowpass_zero_phase,
    resample_uniform,
)
from host_learner.map_config import DEFAULT_LAG_TICKS
from protocol.columns import empty_rows, rows_to_columns

RATE_HZ = 78.0
DT = 1 / RATE_HZ


def polynomial(coefficients: list[float], t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Values, first and third derivative of Σ c_k t^k."""
    p = np.polynomial.Polynomial(coefficients)
    return p(t), p.deriv(1)(t), p.deriv(3)(t)


@pytest.mark.parametrize("degree", [0, 1, 2])
def test_derivative_is_exact_for_quadratics_everywhere(degree: int) -> None:
    t = 0.3 + np.arange(40) * DT
    x, dx, _ = polynomial([1.5, -2.0, 7.0][: degree + 1], t)
    np.testing.assert_allclose(derivative_5pt(x, DT), dx, rtol=0, atol=1e-10)


def test_derivative_error_for_a_cubic_is_the_stated_one() -> None:
    t = -0.2 + np.arange(30) * DT
    x, dx, d3x = polynomial([0.5, 1.0, -3.0, 40.0], t)
    error = derivative_5pt(x, DT) - dx
    h2 = d3x * DT**2  # x‴ is constant for a cubic, so the stated errors are exact
    np.testing.assert_allclose(error[2:-2], 17 / 30 * h2[2:-2], rtol=1e-7)
    np.testing.assert_allclose(error[[0, -1]], -43 / 30 * h2[[0, -1]], rtol=1e-7)
    np.testing.assert_allclose(error[[1, -2]], 1 / 15 * h2[[1, -2]], rtol=1e-7)


def test_derivative_works_column_wise() -> None:
    t = np.arange(20) * DT
    x = np.stack([t**2, 3 * t], axis=1)
    np.testing.assert_allclose(derivative_5pt(x, DT), np.stack([2 * t, np.full_like(t, 3)], 1), atol=1e-10)


def test_circular_derivative_equals_the_interior_formula_on_the_repeated_signal() -> None:
    cycle = np.random.default_rng(0).normal(size=(12, 2))
    repeated = derivative_5pt(np.tile(cycle, (3, 1)), DT)
    np.testing.assert_allclose(derivative_5pt(cycle, DT, circular=True), repeated[12:24], rtol=1e-12)


def test_derivative_needs_five_samples() -> None:
    with pytest.raises(DataError, match="at least 5 samples"):
        derivative_5pt(np.zeros(4), DT)


def jittered_clock(n: int, seed: int) -> np.ndarray:
    """Tick times at 78 Hz with ±3 ms of uniform jitter (still strictly increasing)."""
    return 0.004 + np.arange(n) * DT + np.random.default_rng(seed).uniform(-0.003, 0.003, n)


def test_resampling_a_jittered_clock_lands_on_a_uniform_grid() -> None:
    t = jittered_clock(500, seed=1)
    linear = np.stack([2.0 * t - 1.0, -5.0 * t], axis=1)
    t_grid, on_grid = resample_uniform(t, linear, RATE_HZ)
    np.testing.assert_allclose(np.diff(t_grid), DT, rtol=1e-9)
    assert t_grid[0] == t[0] and t_grid[-1] <= t[-1] < t_grid[-1] + DT
    np.testing.assert_allclose(on_grid, np.stack([2.0 * t_grid - 1.0, -5.0 * t_grid], 1), atol=1e-12)


def test_resampling_error_of_a_sine_is_within_the_interpolation_bound() -> None:
    t = jittered_clock(800, seed=2)
    omega = 2 * np.pi * 1.3
    t_grid, on_grid = resample_uniform(t, np.sin(omega * t), RATE_HZ)
    max_gap = np.diff(t).max()
    assert np.abs(on_grid - np.sin(omega * t_grid)).max() <= omega**2 * max_gap**2 / 8


def test_resampling_a_uniform_log_is_a_no_op() -> None:
    t = 1.0 + np.arange(300) / RATE_HZ
    values = np.random.default_rng(3).normal(size=300)
    t_grid, on_grid = resample_uniform(t, values, RATE_HZ)
    assert len(t_grid) == 300
    np.testing.assert_allclose(on_grid, values, atol=1e-9)


@pytest.mark.parametrize(
    ("t", "message"),
    [
        (np.array([0.0, 0.02, 0.01, 0.03]), "not strictly increasing: sample 2"),
        (np.array([0.0, 0.01, 0.01, 0.03]), "not strictly increasing: sample 2"),
        (np.array([0.0, np.nan, 0.02, 0.03]), "timestamp 1 is nan"),
        (np.array([0.0]), "at least 2 timestamps"),
    ],
)
def test_resampling_rejects_bad_timestamps(t: np.ndarray, message: str) -> None:
    with pytest.raises(DataError, match=message):
        resample_uniform(t, np.zeros(len(t)), RATE_HZ)


def test_resampling_rejects_a_length_mismatch() -> None:
    with pytest.raises(DataError, match="different lengths: 3 vs 2"):
        resample_uniform(np.array([0.0, 0.1, 0.2]), np.zeros(2), RATE_HZ)


def test_lowpass_is_zero_phase_and_removes_high_frequencies() -> None:
    t = np.arange(2000) * DT
    slow, fast = np.sin(2 * np.pi * 1.0 * t), np.sin(2 * np.pi * 30.0 * t)
    filtered = lowpass_zero_phase(slow + fast, RATE_HZ, cutoff_hz=8.0)
    middle = slice(200, -200)
    assert np.abs(filtered[middle] - slow[middle]).max() < 1e-3  # no lag, fast part gone


def test_lowpass_rejects_a_cutoff_above_nyquist() -> None:
    with pytest.raises(DataError, match="cutoff must lie in"):
        lowpass_zero_phase(np.zeros(100), RATE_HZ, cutoff_hz=40.0)


def test_joint_kinematics_rows_are_q_qdot_qddot_per_joint() -> None:
    t = np.arange(50) * DT
    kin = joint_kinematics(3 * t**2 + 1, -4 * t, RATE_HZ)
    expected = np.stack([3 * t**2 + 1, 6 * t, np.full_like(t, 6), -4 * t, np.full_like(t, -4), 0 * t], 1)
    np.testing.assert_allclose(kin, expected, atol=1e-9)


def log_columns(t: np.ndarray, hip: np.ndarray, knee: np.ndarray, act: np.ndarray) -> dict[str, np.ndarray]:
    rows = empty_rows(len(t))
    rows["t_start_s"], rows["hip_deg"], rows["knee_deg"] = t, hip, knee
    for i in range(3):
        rows[f"act_m{i}"] = act[:, i]
    return rows_to_columns(rows)


def test_log_to_kinematics_resamples_angles_and_applied_activations() -> None:
    t = jittered_clock(400, seed=4)
    act = np.stack([0.2 + 0.1 * t, 0.5 - 0.05 * t, np.full_like(t, 0.7)], axis=1)
    columns = log_columns(t, 10 + 20 * t, 5 - 3 * t, act)
    columns["req_m0"][:] = 1.0  # requested values must not be used
    kin, applied = kinematics_and_activations_from_log(columns, RATE_HZ, lag_ticks=0)
    t_grid = t[0] + np.arange(len(kin)) * DT
    np.testing.assert_allclose(kin[:, 0], 10 + 20 * t_grid, atol=1e-9)
    np.testing.assert_allclose(kin[:, 1], 20.0, atol=1e-7)
    np.testing.assert_allclose(kin[:, 4], -3.0, atol=1e-7)
    np.testing.assert_allclose(applied[:, 0], 0.2 + 0.1 * t_grid, atol=1e-12)


def test_log_to_kinematics_takes_the_median_tick_rate_by_default() -> None:
    t = np.arange(200) / 50.0
    kin, _ = kinematics_and_activations_from_log(log_columns(t, t, -t, np.ones((200, 3))), None, lag_ticks=0)
    assert len(kin) == 200
    np.testing.assert_allclose(kin[:, 1], 1.0, atol=1e-9)  # d(hip)/dt with dt = 1/50 s


def test_log_pairs_each_activation_with_the_kinematics_lag_ticks_later() -> None:
    t = np.arange(100) * DT
    act = np.stack([np.arange(100.0), np.zeros(100), np.zeros(100)], axis=1)  # tick number
    columns = log_columns(t, 2 * np.arange(100.0), np.zeros(100), act)
    unlagged_kin, unlagged_act = kinematics_and_activations_from_log(columns, RATE_HZ, lag_ticks=0)
    kin, paired = kinematics_and_activations_from_log(columns, RATE_HZ, lag_ticks=3)
    assert len(kin) == len(paired) == len(unlagged_kin) - 3
    np.testing.assert_array_equal(kin, unlagged_kin[3:])
    np.testing.assert_array_equal(paired, unlagged_act[:-3])
    np.testing.assert_allclose(kin[:, 0], 2 * (paired[:, 0] + 3), atol=1e-9)  # hip = 2 × tick
    default_kin, _ = kinematics_and_activations_from_log(columns, RATE_HZ)
    assert len(default_kin) == len(unlagged_kin) - DEFAULT_LAG_TICKS
    numpy_lag, _ = kinematics_and_activations_from_log(columns, RATE_HZ, lag_ticks=np.int64(3))
    np.testing.assert_array_equal(numpy_lag, kin)


@pytest.mark.parametrize("lag", [-1, 1.5, True, 100])
def test_a_bad_lag_is_refused(lag: object) -> None:
    t = np.arange(100) * DT
    columns = log_columns(t, t, t, np.ones((100, 3)))
    with pytest.raises(DataError, match="lag"):
        kinematics_and_activations_from_log(columns, RATE_HZ, lag_ticks=lag)  # type: ignore[arg-type]


def test_log_to_kinematics_names_a_missing_or_bad_column() -> None:
    t = np.arange(20) * DT
    columns = log_columns(t, t, t, np.ones((20, 3)))
    columns["knee_deg"][7] = np.inf
    with pytest.raises(DataError, match="knee_deg has inf at row 7"):
        kinematics_and_activations_from_log(columns, RATE_HZ)
    del columns["act_m2"]
    with pytest.raises(DataError, match="missing column.*act_m2"):
        kinematics_and_activations_from_log(columns, RATE_HZ)


def test_accumulator_drops_the_start_of_attempts_and_records_it() -> None:
    acc = Accumulator(drop_fraction=0.25)
    acc.add_babble(np.zeros((100, 6)), np.zeros((100, 3)))
    attempt_kin = np.arange(80 * 6, dtype=float).reshape(80, 6)
    acc.add_attempt(attempt_kin, np.ones((80, 3)))
    assert acc.kinematics.shape == (160, 6) and acc.activations.shape == (160, 3)
    np.testing.assert_array_equal(acc.kinematics[100:], attempt_kin[20:])
    assert acc.record() == {
        "drop_fraction": 0.25,
        "n_samples": 160,
        "segments": [
            {"kind": "babble", "samples": 100, "dropped": 0},
            {"kind": "attempt", "samples": 60, "dropped": 20},
        ],
    }


def test_accumulator_rejects_inconsistent_data() -> None:
    acc = Accumulator()
    acc.add_babble(np.zeros((10, 6)), np.zeros((10, 3)))
    with pytest.raises(DataError, match="2 activation columns"):
        acc.add_attempt(np.zeros((10, 6)), np.zeros((10, 2)))
    with pytest.raises(DataError, match="kinematics must have 6 columns"):
        acc.add_attempt(np.zeros((10, 5)), np.zeros((10, 3)))
