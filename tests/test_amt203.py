"""The AMT203 driver against the byte-level SPI slave."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pi_controller.drivers.amt203 import AMT203
from pi_controller.errors import DeviceError, EncoderTimeout
from sim_bridge.devices import MockRigFactory, MockSPIHandle, mock_pin_factory
from sim_bridge.devices.amt203 import AMT203Slave

COUNT_DEG = 360.0 / 4096


def make(slave: AMT203Slave, **kwargs: Any) -> AMT203:
    """The driver on an open SPI handle to `slave`, no inter-byte gap (keeps tests fast)."""
    return AMT203(MockSPIHandle(slave), byte_gap_s=0.0, name="rig.encoders.hip", **kwargs)


@pytest.mark.parametrize("counts", [0, 1, 255, 256, 1024, 2047, 2048, 3071, 4095])
def test_reads_counts_at_several_positions(counts: int) -> None:
    slave = AMT203Slave(shaft_counts=counts)
    assert make(slave).read_counts() == counts


@given(counts=st.integers(0, 4095), wait_polls=st.integers(0, 19))
def test_reads_any_position_when_the_echo_comes_within_the_poll_budget(
    counts: int, wait_polls: int
) -> None:
    slave = AMT203Slave(shaft_counts=counts, wait_polls=wait_polls)
    assert make(slave, max_polls=20).read_counts() == counts


@pytest.mark.parametrize(
    ("deg", "offset_deg", "direction"),
    [(0.0, 0.0, 1), (45.0, 0.0, 1), (-90.0, 0.0, 1), (30.0, 12.5, 1), (30.0, 0.0, -1),
     (-120.0, -40.0, -1), (179.9, 0.0, 1)],
)
def test_degrees_with_offset_and_direction(deg: float, offset_deg: float, direction: int) -> None:
    slave = AMT203Slave()
    slave.set_position_deg(deg, offset_deg=offset_deg, direction=direction)
    encoder = make(slave, offset_deg=offset_deg, direction=direction)
    assert encoder.read_deg() == pytest.approx(deg, abs=COUNT_DEG / 2)


def test_direction_reverses_the_sense_of_rotation() -> None:
    slave = AMT203Slave(shaft_counts=512)  # 45° of shaft
    assert make(slave, direction=1).read_deg() == pytest.approx(45.0)
    assert make(slave, direction=-1).read_deg() == pytest.approx(-45.0)


def test_polls_through_the_wait_replies_one_byte_per_frame() -> None:
    slave = AMT203Slave(shaft_counts=100, wait_polls=5)
    make(slave).read_counts()
    # command, 5 × 0xA5, the echo, MSB, LSB: each in its own chip-select frame
    assert slave.frames == 1 + 5 + 1 + 2


def test_a_chip_that_keeps_waiting_times_out() -> None:
    slave = AMT203Slave(wait_polls=30)
    with pytest.raises(EncoderTimeout, match=r"rig\.encoders\.hip: .* within 20 polls .*0xA5"):
        make(slave, max_polls=20).read_counts()
    assert slave.frames == 1 + 20  # bounded


def test_a_dead_chip_times_out_with_a_typed_error() -> None:
    slave = AMT203Slave(dead=True)
    with pytest.raises(EncoderTimeout) as info:
        make(slave, max_polls=8).read_counts()
    assert isinstance(info.value, TimeoutError) and isinstance(info.value, DeviceError)
    assert "last reply 0x00" in str(info.value)


def test_reads_again_after_a_timeout() -> None:
    slave = AMT203Slave(shaft_counts=777, wait_polls=50)
    encoder = make(slave, max_polls=10)
    with pytest.raises(EncoderTimeout):
        encoder.read_counts()
    slave.wait_polls = 1
    assert encoder.read_counts() == 777


def test_zero_point_takes_effect_only_after_a_power_cycle() -> None:
    slave = AMT203Slave(shaft_counts=1000, wait_polls=2)
    encoder = make(slave)
    encoder.set_zero_point()
    assert encoder.read_counts() == 1000  # still against the old zero
    slave.power_cycle()
    assert encoder.read_counts() == 0
    slave.shaft_counts = 1100
    assert encoder.read_counts() == 100
    slave.shaft_counts = 900
    assert encoder.read_counts() == 4096 - 100


def test_zero_point_without_an_answer_times_out() -> None:
    with pytest.raises(EncoderTimeout, match="0x70"):
        make(AMT203Slave(dead=True)).set_zero_point()


def test_waits_the_gap_between_bytes() -> None:
    slave = AMT203Slave(shaft_counts=5, wait_polls=0)
    encoder = AMT203(MockSPIHandle(slave), byte_gap_s=500e-6)
    start = time.perf_counter()
    encoder.read_counts()  # 4 frames: 3 gaps
    assert time.perf_counter() - start >= 3 * 500e-6


def test_the_slave_refuses_frames_longer_than_a_byte() -> None:
    with pytest.raises(ValueError, match="chip select"):
        AMT203Slave().transfer([0x10, 0x00])


def test_close_twice_then_reads_fail() -> None:
    encoder = make(AMT203Slave())
    encoder.close()
    encoder.close()
    with pytest.raises(DeviceError, match="closed"):
        encoder.read_counts()


@pytest.fixture
def factory() -> Iterator[MockRigFactory]:
    with mock_pin_factory() as f:
        yield f


def test_opens_through_the_pin_factory_as_on_the_pi(factory: MockRigFactory) -> None:
    slave = factory.attach_spi(0, 1, AMT203Slave(shaft_counts=2222))
    spi = factory.spi(port=0, device=1)
    encoder = AMT203(spi, byte_gap_s=0.0)
    assert encoder.read_counts() == 2222
    encoder.close()
    assert slave.frames == 5
