"""INA219: the smbus2 adapter, adafruit's driver and our calibration against the register
fake, and the sampling thread's energy integration."""

from __future__ import annotations

import time

import pytest

from pi_controller.drivers.ina219 import (
    INA219Reading,
    INA219Sensor,
    PowerSampler,
    SMBusI2C,
)
from pi_controller.errors import DeviceError, SensorMissing
from sim_bridge.devices.ina219 import FakeINA219, FakeSMBus

# Hand-computed for R = 0.1 Ω, max 2 A: 0.2 V needs PGA ÷8 (0.32 V, 3.2 A full scale);
# Current_LSB = 3.2 A / 32768; Cal = trunc(0.04096 / (Current_LSB × 0.1)) = trunc(4194.3).
CAL_2A = 4194
CURRENT_LSB_2A = 0.04096 / (CAL_2A * 0.1)
POWER_LSB_2A = 20 * CURRENT_LSB_2A


def sensor_on(bus: FakeSMBus, address: int = 0x40, **kwargs: float) -> INA219Sensor:
    return INA219Sensor(SMBusI2C(bus), address, name="rig.power.m0", **kwargs)


@pytest.fixture
def bus() -> FakeSMBus:
    bus = FakeSMBus()
    bus.attach(0x40, FakeINA219(shunt_ohms=0.1, current_a=1.5, bus_voltage_v=12.0))
    return bus


def test_calibration_follows_the_datasheet(bus: FakeSMBus) -> None:
    sensor = sensor_on(bus, shunt_ohms=0.1, max_current_a=2.0)
    chip = bus.chips[0x40]
    assert sensor.calibration == CAL_2A
    assert chip.calibration == CAL_2A
    assert chip.gain == 3
    assert sensor.current_lsb_a == pytest.approx(CURRENT_LSB_2A)


def test_current_and_power_against_hand_computed_registers(bus: FakeSMBus) -> None:
    sensor = sensor_on(bus, shunt_ohms=0.1, max_current_a=2.0)
    # 1.5 A × 0.1 Ω = 150 mV = 15000 × 10 µV
    current_reg = 15000 * CAL_2A // 4096  # 15358
    bus_counts = 3000  # 12 V / 4 mV
    power_reg = current_reg * bus_counts // 5000  # 9214
    assert (current_reg, power_reg) == (15358, 9214)
    reading = sensor.read()
    assert reading.current_a == pytest.approx(current_reg * CURRENT_LSB_2A)
    assert reading.power_w == pytest.approx(power_reg * POWER_LSB_2A)
    assert reading.current_a == pytest.approx(1.5, rel=1e-3)
    assert reading.power_w == pytest.approx(18.0, rel=1e-3)
    assert sensor.bus_voltage_v() == pytest.approx(12.0)


def test_small_currents_use_the_narrowest_range() -> None:
    bus = FakeSMBus()
    bus.attach(0x45, FakeINA219(shunt_ohms=0.1, current_a=0.25, bus_voltage_v=5.0))
    sensor = sensor_on(bus, 0x45, shunt_ohms=0.1, max_current_a=0.3)
    # 0.03 V fits PGA ÷1 (40 mV, 0.4 A): Cal = trunc(0.04096 × 32768 / 0.04) = 33554
    assert bus.chips[0x45].gain == 0
    assert sensor.calibration == 33554
    current_reg = 2500 * 33554 // 4096  # 25 mV
    power_reg = current_reg * 1250 // 5000  # 5 V
    lsb = 0.04096 / (33554 * 0.1)
    reading = sensor.read()
    assert reading.current_a == pytest.approx(current_reg * lsb)
    assert reading.power_w == pytest.approx(power_reg * 20 * lsb)


def test_recovers_from_a_chip_reset(bus: FakeSMBus) -> None:
    sensor = sensor_on(bus)
    first = sensor.read()
    bus.chips[0x40].reset()  # a brown-out: calibration back to 0
    assert bus.chips[0x40].calibration == 0
    assert sensor.read() == first


def test_a_missing_chip_names_its_address(bus: FakeSMBus) -> None:
    with pytest.raises(SensorMissing, match=r"rig\.power\.m0: no INA219 .* 0x41") as info:
        sensor_on(bus, 0x41)
    assert isinstance(info.value, LookupError)


def test_a_chip_that_stops_answering_is_a_device_error(bus: FakeSMBus) -> None:
    sensor = sensor_on(bus)
    bus.detach(0x40)
    with pytest.raises(DeviceError, match=r"0x40.*Remote I/O"):
        sensor.read()


def test_adapter_scans_and_moves_real_i2c_messages(bus: FakeSMBus) -> None:
    bus.attach(0x44)
    i2c = SMBusI2C(bus)
    assert i2c.scan() == [0x40, 0x44]
    assert i2c.try_lock() and not i2c.try_lock()
    i2c.unlock()
    i2c.writeto(0x44, bytes([0x05, 0x12, 0x34]))  # calibration register
    out = bytearray(4)
    i2c.writeto_then_readfrom(0x44, b"\x05", out, in_start=1, in_end=3)
    assert out == bytearray([0, 0x12, 0x34, 0])
    i2c.readfrom_into(0x44, out)  # pointer still at 0x05
    assert out[:2] == b"\x12\x34"


def test_adapter_closes_the_bus_only_when_it_owns_it() -> None:
    shared, owned = FakeSMBus(), FakeSMBus()
    SMBusI2C(shared).close()
    adapter = SMBusI2C(owned, owns_bus=True)
    adapter.close()
    adapter.close()
    assert not shared.closed and owned.closed


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def sampler_on(bus: FakeSMBus, addresses: tuple[int, ...]) -> tuple[PowerSampler, Clock]:
    clock = Clock()
    i2c = SMBusI2C(bus)
    sensors = [INA219Sensor(i2c, a, name=f"m{i}") for i, a in enumerate(addresses)]
    return PowerSampler(sensors, rate_hz=500.0, clock=clock), clock


def test_energy_is_integrated_between_takes(bus: FakeSMBus) -> None:
    bus.attach(0x41, FakeINA219(current_a=0.5, bus_voltage_v=12.0))
    sampler, clock = sampler_on(bus, (0x40, 0x41))
    p0 = (15000 * CAL_2A // 4096) * 3000 // 5000 * POWER_LSB_2A  # 1.5 A at 12 V
    p1 = (5000 * CAL_2A // 4096) * 3000 // 5000 * POWER_LSB_2A  # 0.5 A at 12 V
    for t in (0.0, 0.002, 0.004, 0.010):
        clock.t = t
        sampler.poll()
    taken = sampler.take()
    assert taken.rounds == 4
    assert taken.ok == (True, True)
    assert taken.energy_j == pytest.approx((p0 * 0.010, p1 * 0.010))
    assert taken.power_w == pytest.approx((p0, p1))
    assert taken.peak_current_a[0] == pytest.approx(1.5, rel=1e-3)

    # the segment across the take boundary counts once, in the next interval (trapezoid)
    bus.chips[0x40].current_a = 0.0
    clock.t = 0.020
    sampler.poll()
    taken = sampler.take()
    assert taken.energy_j[0] == pytest.approx(0.5 * p0 * 0.010)
    assert taken.power_w[0] == pytest.approx(0.5 * p0)
    assert taken.peak_current_a[0] == 0.0


def test_without_new_samples_power_holds_and_energy_is_zero(bus: FakeSMBus) -> None:
    sampler, clock = sampler_on(bus, (0x40,))
    sampler.poll()
    first = sampler.take()
    again = sampler.take()
    assert again.rounds == 0 and again.energy_j == (0.0,)
    assert again.power_w == first.power_w


def test_a_failed_read_flags_the_sensor_and_breaks_the_integration(bus: FakeSMBus) -> None:
    bus.attach(0x41, FakeINA219(current_a=0.5, bus_voltage_v=12.0))
    sampler, clock = sampler_on(bus, (0x40, 0x41))
    sampler.poll()
    chip = bus.chips[0x41]
    bus.detach(0x41)
    clock.t = 1.0
    sampler.poll()
    taken = sampler.take()
    assert taken.ok == (True, False)
    bus.attach(0x41, chip)
    clock.t = 2.0
    sampler.poll()
    clock.t = 2.5
    sampler.poll()
    taken = sampler.take()
    assert taken.ok == (True, True)
    p1 = taken.power_w[1]
    assert taken.energy_j[1] == pytest.approx(p1 * 0.5)  # not across the 1 s gap


def test_the_thread_samples_at_its_rate_and_sleeps(bus: FakeSMBus) -> None:
    """It samples (however loaded the machine, within 10 s), never faster than its rate,
    and integrates energy only over the time it covered (the fake's power is constant)."""
    i2c = SMBusI2C(bus)
    sampler = PowerSampler([INA219Sensor(i2c, 0x40)], rate_hz=200.0)
    start = time.perf_counter()
    sampler.start()
    rounds, energy_j, power_w = 0, 0.0, 0.0
    while rounds < 20 and time.perf_counter() - start < 10.0:
        time.sleep(0.05)
        taken = sampler.take()
        rounds += taken.rounds
        energy_j += taken.energy_j[0]
        power_w = taken.power_w[0] or power_w
    elapsed = time.perf_counter() - start
    sampler.close()
    sampler.close()
    assert 20 <= rounds <= 200.0 * elapsed + 2
    assert power_w > 0 and 0 < energy_j <= power_w * elapsed * 1.001


class Exploding:
    name = "m0"

    def read(self) -> INA219Reading:
        raise RuntimeError("bug")


def test_a_dead_thread_is_reported_by_take() -> None:
    sampler = PowerSampler([Exploding()], rate_hz=100.0)
    sampler.start()
    deadline = time.monotonic() + 2.0
    with pytest.raises(DeviceError, match="sampling thread died: RuntimeError"):
        while time.monotonic() < deadline:
            sampler.take()
            time.sleep(0.005)
    sampler.close()


def test_bad_ranges_are_refused(bus: FakeSMBus) -> None:
    with pytest.raises(ValueError, match="0.32 V"):
        sensor_on(bus, shunt_ohms=0.1, max_current_a=4.0)
