"""The treadmill counter against quadrature edges on gpiozero mock pins."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from pi_controller.drivers.quadrature import TreadmillCounter
from pi_controller.errors import DeviceError
from sim_bridge.devices import MockRigFactory, mock_pin_factory
from sim_bridge.devices.quadrature import QuadratureSignal

PPR = 48
DRUM_MM = 50.0
MM_PER_COUNT = math.pi * DRUM_MM / PPR


@pytest.fixture
def factory() -> Iterator[MockRigFactory]:
    with mock_pin_factory() as f:
        yield f


@pytest.fixture
def counter(factory: MockRigFactory) -> Iterator[TreadmillCounter]:
    counter = TreadmillCounter(5, 6, ppr=PPR, drum_diameter_mm=DRUM_MM, pin_factory=factory)
    yield counter
    counter.close()


@pytest.fixture
def belt(factory: MockRigFactory, counter: TreadmillCounter) -> QuadratureSignal:
    return QuadratureSignal(factory, 5, 6)


@pytest.mark.parametrize("cycles", [1, 16, 17, 40, 250, -1, -16, -17, -90])
def test_counts_both_directions_beyond_16_steps(
    counter: TreadmillCounter, belt: QuadratureSignal, cycles: int
) -> None:
    belt.step(cycles)
    assert counter.counts == cycles
    assert counter.position_mm == pytest.approx(cycles * MM_PER_COUNT)


def test_back_and_forth_nets_out(counter: TreadmillCounter, belt: QuadratureSignal) -> None:
    belt.step(30)
    belt.step(-50)
    belt.step(5)
    assert counter.counts == -15


def test_counts_one_step_per_full_cycle(counter: TreadmillCounter, belt: QuadratureSignal) -> None:
    belt.edges(3)
    assert counter.counts == 0
    belt.edges(1)
    assert counter.counts == 1
    belt.edges(-4)
    assert counter.counts == 0


def test_direction_makes_the_other_sense_positive(
    factory: MockRigFactory, counter: TreadmillCounter
) -> None:
    counter.close()
    reversed_counter = TreadmillCounter(
        5, 6, ppr=PPR, drum_diameter_mm=DRUM_MM, direction=-1, pin_factory=factory
    )
    QuadratureSignal(factory, 5, 6).step(-20)
    assert reversed_counter.counts == 20
    assert reversed_counter.position_mm == pytest.approx(20 * MM_PER_COUNT)
    reversed_counter.close()


def test_reset_makes_the_current_position_zero(
    counter: TreadmillCounter, belt: QuadratureSignal
) -> None:
    belt.step(25)
    counter.reset()
    assert counter.counts == 0
    belt.step(-7)
    assert counter.position_mm == pytest.approx(-7 * MM_PER_COUNT)


def test_pins_in_use_are_a_device_error(factory: MockRigFactory, counter: TreadmillCounter) -> None:
    with pytest.raises(DeviceError, match=r"rig\.treadmill: cannot open GPIO 6/7"):
        TreadmillCounter(6, 7, ppr=PPR, drum_diameter_mm=DRUM_MM, pin_factory=factory,
                         name="rig.treadmill")


def test_close_twice_releases_the_pins(factory: MockRigFactory, counter: TreadmillCounter) -> None:
    counter.close()
    counter.close()
    with pytest.raises(DeviceError, match="closed"):
        counter.counts  # noqa: B018
    TreadmillCounter(5, 6, ppr=PPR, drum_diameter_mm=DRUM_MM, pin_factory=factory).close()
