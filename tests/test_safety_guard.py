"""The per-tick safety guard, reading by reading (the daemon tests cover it end to end)."""

from __future__ import annotations

import math

import pytest

from pi_controller.errors import RigFault
from pi_controller.rig import Sample
from pi_controller.safety import SafetyGuard, SafetyLimits
from protocol.columns import FLAG_HIP_INVALID, FLAG_KNEE_INVALID, FLAG_OVERCURRENT

LIMITS = SafetyLimits(hip_deg=(-90.0, 90.0), knee_deg=(-120.0, 120.0), max_encoder_failures=3,
                      max_jump_deg=20.0, max_power_w=10.0)


def sample(hip: float = 0.0, knee: float = 0.0, power: tuple[float, float, float] = (1.0, 1.0, 1.0),
           flags: int = 0) -> Sample:
    return Sample(hip, knee, 0.0, power, (0.0, 0.0, 0.0), flags)


def fault_of(guard: SafetyGuard, s: Sample, tick: int = 7) -> RigFault | None:
    try:
        guard.check(s, tick)
    except RigFault as exc:
        return exc
    return None


def test_good_readings_pass() -> None:
    guard = SafetyGuard(LIMITS)
    for k, hip in enumerate((0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)):
        assert fault_of(guard, sample(hip=hip, knee=-hip, power=(10.0, 0.0, 9.9)), k) is None


@pytest.mark.parametrize(("s", "code", "words"), [
    (sample(hip=90.5), "joint_limit", "hip at 90.5°"),
    (sample(knee=-121.0), "joint_limit", "knee at -121.0°"),
    (sample(power=(1.0, 1.0, 10.5)), "overcurrent", "m2 10.5 W"),
    (sample(power=(math.nan, 12.0, 1.0)), "overcurrent", "m1 12.0 W"),
    (sample(flags=FLAG_OVERCURRENT), "overcurrent", "flagged"),
])
def test_one_reading_over_a_limit_faults_naming_it(s: Sample, code: str, words: str) -> None:
    exc = fault_of(SafetyGuard(LIMITS), s)
    assert exc is not None and exc.code == code
    assert words in str(exc) and "tick 7" in str(exc)


def test_a_nan_power_alone_is_not_an_overcurrent() -> None:
    assert fault_of(SafetyGuard(LIMITS), sample(power=(math.nan, 1.0, 1.0))) is None


@pytest.mark.parametrize(("bad", "joint"), [
    (sample(flags=FLAG_HIP_INVALID), "hip"),
    (sample(flags=FLAG_KNEE_INVALID), "knee"),
    (sample(knee=math.nan), "knee"),
    (sample(hip=25.0), "hip"),  # a jump of 25° from the last good 0°
])
def test_consecutive_bad_reads_fault_at_the_limit_and_a_good_one_resets(bad: Sample,
                                                                        joint: str) -> None:
    guard = SafetyGuard(LIMITS)
    assert fault_of(guard, sample(), 0) is None
    assert fault_of(guard, bad, 1) is None and fault_of(guard, bad, 2) is None
    assert fault_of(guard, sample(), 3) is None  # the count starts again
    assert fault_of(guard, bad, 4) is None and fault_of(guard, bad, 5) is None
    exc = fault_of(guard, bad, 6)
    assert exc is not None and exc.code == "encoder_failure"
    assert str(exc) == f"{joint} encoder: 3 consecutive bad reads at tick 6"


def test_a_bad_read_is_not_checked_against_the_soft_limits() -> None:
    guard = SafetyGuard(LIMITS)
    assert fault_of(guard, sample(hip=200.0, flags=FLAG_HIP_INVALID)) is None
