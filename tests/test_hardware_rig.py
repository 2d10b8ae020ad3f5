"""The hardware rig assembled over the device fakes: only the buses are fake (SPI bytes,
I2C registers, GPIO edges, sysfs files); drivers, adafruit's INA219 code and gpiozero are real."""

from __future__ import annotations

import errno
import importlib
import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import smbus2

from pi_controller.drivers.quadrature import TreadmillCounter
from pi_controller.errors import ConfigError, DeviceError, RigFault, SensorMissing
from pi_controller.hardware_config import parse_config
from pi_controller.rig import Rig
from pi_controller.rigs import RIGS
from pi_controller.rigs.hardware import HardwareRig
from protocol.columns import (
    FLAG_HIP_INVALID,
    FLAG_KNEE_INVALID,
    FLAG_OVERCURRENT,
    FLAG_POWER_INVALID,
)
from sim_bridge.devices import MockRigFactory, mock_pin_factory
from sim_bridge.devices.amt203 import RD_POS, AMT203Slave
from sim_bridge.devices.ina219 import FakeINA219, FakeSMBus
from sim_bridge.devices.quadrature import QuadratureSignal
from tests.rig_contract import RATE_HZ, RigContract, babble
from tests.test_hardware_config import example
from tests.test_pwm import make_pwmchip

ADDRESSES = {"m0": 0x40, "m1": 0x41, "m2": 0x44}
MM_PER_COUNT = math.pi * 50.0 / 48  # the example's drum and PPR


class FollowingEncoder(AMT203Slave):
    """A joint encoder on a toy plant: at each rd_pos the shaft goes to `angle_deg()`."""

    def __init__(self, angle_deg: Callable[[], float]) -> None:
        super().__init__(wait_polls=2)
        self.angle_deg = angle_deg

    def transfer(self, data: list[int]) -> list[int]:
        if data == [RD_POS]:
            self.set_position_deg(self.angle_deg())
        return super().transfer(data)


def output_duties(factory: MockRigFactory, pwmchip: Path) -> tuple[float, float, float]:
    """The duties on the outputs: m0, m1 from the sysfs files, m2 from its mock pin."""

    def sysfs(channel: int) -> float:
        pwm = pwmchip / f"pwm{channel}"
        period = int((pwm / "period").read_text())
        return int((pwm / "duty_cycle").read_text()) / period if period else 0.0

    return sysfs(0), sysfs(1), float(factory.pin(18).state)


@dataclass
class Bench:
    """The example rig's devices as fakes, plus the config that points at them."""

    factory: MockRigFactory
    pwmchip: Path
    bus: FakeSMBus
    chips: dict[str, FakeINA219]
    hip: FollowingEncoder
    knee: FollowingEncoder
    belt: QuadratureSignal
    config: dict[str, Any]

    def duties(self) -> tuple[float, float, float]:
        return output_duties(self.factory, self.pwmchip)

    def rig(self) -> HardwareRig:
        return HardwareRig.from_config(self.config, pin_factory=self.factory, smbus=self.bus)


@contextmanager
def make_bench(tmp_path: Path, addresses: dict[str, int] = ADDRESSES) -> Iterator[Bench]:
    """Fakes for every device of deploy/rig.example.toml (INA219s only at `addresses`)."""
    with mock_pin_factory() as factory:
        pwmchip = make_pwmchip(tmp_path / "pwm", exported=(0, 1))
        config = example()
        for motor in ("m0", "m1"):
            config["motors"][motor]["pwmchip"] = str(pwmchip)
        bus = FakeSMBus()
        chips = {
            m: bus.attach(a, FakeINA219(shunt_ohms=0.1, current_a=0.4, bus_voltage_v=12.0))
            for m, a in addresses.items()
        }

        def duties() -> tuple[float, float, float]:
            return output_duties(factory, pwmchip)

        # a toy leg: m1 pulls the hip one way, m0 the other; m2 bends the knee
        hip = FollowingEncoder(lambda: 60.0 * (duties()[1] - duties()[0]))
        knee = FollowingEncoder(lambda: 60.0 * (duties()[2] - duties()[0]))
        factory.attach_spi(0, 0, hip)
        factory.attach_spi(0, 1, knee)
        belt = QuadratureSignal(factory, 5, 6)
        yield Bench(factory, pwmchip, bus, chips, hip, knee, belt, config)


@pytest.fixture
def bench(tmp_path: Path) -> Iterator[Bench]:
    with make_bench(tmp_path) as bench:
        yield bench


@pytest.fixture
def rig(bench: Bench) -> Iterator[Rig]:
    rig = bench.rig()
    yield rig
    rig.close()


class TestHardwareRigContract(RigContract):
    pass


def wait_for(condition: Callable[[], bool], timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.005)


def test_reads_every_device(bench: Bench, rig: HardwareRig) -> None:
    rig.begin_run("r", babble(3), {}, RATE_HZ)
    rig.drive(np.array([0.15, 0.65, 0.4]))
    time.sleep(0.02)  # a few power samples
    bench.belt.step(10)
    sample = rig.read()
    assert sample.flags == 0
    assert sample.hip_deg == pytest.approx(30.0, abs=0.1)
    assert sample.knee_deg == pytest.approx(15.0, abs=0.1)
    assert sample.treadmill_mm == pytest.approx(10 * MM_PER_COUNT)
    assert sample.power_w == pytest.approx((4.8, 4.8, 4.8), rel=1e-2)  # 0.4 A at 12 V
    assert all(e > 0 for e in sample.energy_j)


def test_treadmill_counts_from_the_start_of_the_run(bench: Bench, rig: HardwareRig) -> None:
    bench.belt.step(-25)
    rig.begin_run("r", babble(3), {}, RATE_HZ)
    assert rig.read().treadmill_mm == 0.0
    bench.belt.step(7)
    bench.belt.step(-2)
    assert rig.read().treadmill_mm == pytest.approx(5 * MM_PER_COUNT)


def test_encoder_timeout_flags_and_repeats_the_last_good_angle(
    bench: Bench, rig: HardwareRig
) -> None:
    rig.drive(np.array([0.0, 0.5, 0.0]))
    good = rig.read()
    bench.hip.dead = True
    rig.drive(np.array([0.0, 1.0, 0.5]))
    bad = rig.read()
    assert bad.flags & FLAG_HIP_INVALID and not bad.flags & FLAG_KNEE_INVALID
    assert not bad.hip_ok and bad.knee_ok
    assert bad.hip_deg == good.hip_deg == pytest.approx(30.0, abs=0.1)
    assert bad.knee_deg == pytest.approx(30.0, abs=0.1)
    bench.hip.dead = False
    assert rig.read().hip_deg == pytest.approx(60.0, abs=0.1)


def test_an_angle_never_read_is_nan(bench: Bench, rig: HardwareRig) -> None:
    bench.knee.dead = True
    sample = rig.read()
    assert sample.flags & FLAG_KNEE_INVALID
    assert math.isnan(sample.knee_deg)


def test_a_power_sensor_that_stops_answering_flags_power(bench: Bench, rig: HardwareRig) -> None:
    rig.read()
    bench.bus.detach(ADDRESSES["m1"])
    samples = []

    def flagged() -> bool:
        samples.append(rig.read())
        return bool(samples[-1].flags & FLAG_POWER_INVALID)

    wait_for(flagged)
    assert samples[-1].power_w[1] == 0.0 and samples[-1].energy_j[1] == 0.0
    assert samples[-1].power_w[0] > 0.0
    assert not samples[-1].power_ok


def test_a_motor_over_its_current_limit_flags_overcurrent(bench: Bench, rig: HardwareRig) -> None:
    assert not rig.read().flags & FLAG_OVERCURRENT
    bench.chips["m2"].current_a = 2.5  # limit 2 A
    samples = []

    def flagged() -> bool:
        samples.append(rig.read())
        return bool(samples[-1].flags & FLAG_OVERCURRENT)

    wait_for(flagged)
    bench.chips["m2"].current_a = 0.4
    wait_for(lambda: not rig.read().flags & FLAG_OVERCURRENT)


def test_a_dead_sampler_is_a_rig_fault(
    bench: Bench, rig: HardwareRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*msgs: object) -> None:
        raise RuntimeError("driver bug")

    monkeypatch.setattr(bench.bus, "i2c_rdwr", broken)
    with pytest.raises(RigFault) as info:
        wait_for(lambda: rig.read() is None)  # read() raises once the thread has died
    assert info.value.code == "power_sampler"


def test_drive_writes_the_calibrated_duty(bench: Bench) -> None:
    bench.config["motors"]["m2"].update(duty_min=0.2, duty_max=0.6)
    with bench.rig() as rig:
        duties = rig.drive(np.array([0.25, 1.0, 0.5]))
        assert duties == pytest.approx([0.25, 1.0, 0.4])
        assert bench.duties() == pytest.approx((0.25, 1.0, 0.4))
        rig.idle(0.15)
        assert bench.duties() == pytest.approx((0.15, 0.15, 0.2 + 0.15 * 0.4))
        rig.off()
        assert bench.duties() == (0.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="shape"):
            rig.drive(np.zeros(4))


def test_close_turns_off_and_releases_every_device(bench: Bench) -> None:
    rig = bench.rig()
    rig.drive(np.array([0.5, 0.5, 0.5]))
    rig.close()
    rig.close()
    assert (bench.pwmchip / "pwm1" / "enable").read_text() == "0"
    assert (bench.pwmchip / "pwm0" / "duty_cycle").read_text() == "0"
    assert bench.factory.pin(18).state == 0
    TreadmillCounter(5, 6, ppr=48, drum_diameter_mm=50.0, pin_factory=bench.factory).close()


def test_a_device_missing_at_start_closes_what_was_opened(tmp_path: Path) -> None:
    with make_bench(tmp_path, {"m0": 0x40, "m1": 0x41}) as bench:
        with pytest.raises(SensorMissing, match=r"rig\.power\.m2: no INA219 .* 0x44"):
            bench.rig()
        TreadmillCounter(5, 6, ppr=48, drum_diameter_mm=50.0, pin_factory=bench.factory).close()


def test_a_missing_i2c_bus_names_its_key(
    bench: Bench, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_bus(bus: int) -> None:
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT))

    monkeypatch.setattr(smbus2, "SMBus", no_bus)
    with pytest.raises(DeviceError, match=r"rig\.power\.i2c_bus: cannot open /dev/i2c-1"):
        HardwareRig.from_config(bench.config, pin_factory=bench.factory)


def test_a_bad_config_opens_nothing(bench: Bench) -> None:
    bench.config["motors"]["m1"]["pin"] = 12
    with pytest.raises(ConfigError, match=r"rig\.motors\.m1\.pin: GPIO 12"):
        bench.rig()
    assert bench.hip.frames == 0 and bench.bus.transactions == 0


def test_capabilities_carry_the_config(bench: Bench, rig: HardwareRig) -> None:
    caps = rig.capabilities()
    assert caps.name == "hardware"
    assert caps.config == parse_config(bench.config).to_dict()
    assert caps.features == {}
    assert caps.max_rate_hz == 250.0  # half the power sampling rate


def test_the_registry_names_this_rig() -> None:
    module, _, attr = RIGS["hardware"].partition(":")
    owner, method = attr.split(".")
    assert getattr(getattr(importlib.import_module(module), owner), method) == (
        HardwareRig.from_config
    )
