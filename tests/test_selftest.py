"""`g2p-pi selftest` over the device fakes: a clean table, and injected faults reported."""

from __future__ import annotations

import errno
import io
import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import smbus2

from pi_controller.errors import ConfigError
from pi_controller.selftest import run_selftest
from tests.test_hardware_rig import Bench, make_bench

DEVICES = [
    "encoders.hip", "encoders.knee", "treadmill",
    "power.m0", "power.m1", "power.m2", "motors.m0", "motors.m1", "motors.m2",
]


@pytest.fixture
def bench(tmp_path: Path) -> Iterator[Bench]:
    with make_bench(tmp_path) as bench:
        yield bench


def selftest(bench: Bench, reads: int = 3) -> tuple[int, dict[str, str]]:
    """Exit code and the printed table as device → line."""
    out = io.StringIO()
    code = run_selftest(
        bench.config, reads=reads, out=out, pin_factory=bench.factory, smbus=bench.bus
    )
    header, *lines = out.getvalue().splitlines()
    assert header.split() == ["device", "address/pin", "value", "status"]
    return code, {line.split()[0]: line for line in lines}


def test_every_device_ok(bench: Bench) -> None:
    code, rows = selftest(bench)
    assert code == 0
    assert list(rows) == DEVICES
    assert all(line.endswith("  ok") for line in rows.values())
    assert "SPI0 CE0 (GPIO 8)" in rows["encoders.hip"] and "0.00 deg" in rows["encoders.hip"]  # duty 0
    assert "I2C1 0x44" in rows["power.m2"] and "12.00 V, 0.400 A, 4.80 W" in rows["power.m2"]
    assert "GPIO 5, 6" in rows["treadmill"]
    assert "duty 0.000 at 20000 Hz" in rows["motors.m0"] and "pwm0" in rows["motors.m0"]
    assert "GPIO 18 (gpiozero)" in rows["motors.m2"]


def test_reads_each_device_the_given_number_of_times(bench: Bench) -> None:
    selftest(bench, reads=4)
    assert bench.knee.frames == 4 * (1 + 2 + 1 + 2)  # command, 2 waits, echo, MSB, LSB


def test_injected_faults_are_reported_and_exit_non_zero(bench: Bench) -> None:
    bench.knee.dead = True
    bench.bus.detach(0x41)
    bench.pwmchip.joinpath("npwm").write_text("1\n")  # the overlay gives one channel only
    code, rows = selftest(bench)
    assert code == 1
    assert "fault: EncoderTimeout: rig.encoders.knee" in rows["encoders.knee"]
    assert "fault: SensorMissing: rig.power.m1: no INA219 answers at I2C address 0x41" in (
        rows["power.m1"]
    )
    assert "(answering: 0x40, 0x44)" in rows["power.m1"]
    assert "fault: DeviceError: rig.motors.m1" in rows["motors.m1"]
    for ok in ("encoders.hip", "treadmill", "power.m0", "power.m2", "motors.m0", "motors.m2"):
        assert rows[ok].endswith("  ok")


def test_json_lists_the_same_rows_with_their_faults(bench: Bench) -> None:
    bench.bus.detach(0x41)
    out = io.StringIO()
    code = run_selftest(bench.config, out=out, pin_factory=bench.factory, smbus=bench.bus,
                        as_json=True)
    rows = json.loads(out.getvalue())
    assert code == 1
    assert [r["device"] for r in rows] == DEVICES
    faulted = {r["device"] for r in rows if r["fault"] is not None}
    assert faulted == {"power.m1"} and "0x41" in rows[DEVICES.index("power.m1")]["fault"]
    assert rows[0]["where"].startswith("SPI") and rows[0]["value"].endswith("deg")


def test_every_device_is_released_afterwards(bench: Bench) -> None:
    selftest(bench)
    code, _ = selftest(bench)  # pins, SPI and PWM channels all free again
    assert code == 0
    assert not bench.bus.closed  # an injected bus belongs to the caller


def test_a_bad_config_raises_before_anything_is_read(bench: Bench) -> None:
    bench.config["power"]["m0"]["address"] = 0x70
    with pytest.raises(ConfigError, match=r"rig\.power\.m0\.address"):
        selftest(bench)


def test_no_i2c_bus_faults_every_power_sensor(
    bench: Bench, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_bus(bus: int) -> None:
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT))

    monkeypatch.setattr(smbus2, "SMBus", no_bus)
    out = io.StringIO()
    assert run_selftest(bench.config, out=out, pin_factory=bench.factory) == 1
    faults = [line for line in out.getvalue().splitlines() if "  fault: " in line]
    assert [line.split()[0] for line in faults] == ["power.m0", "power.m1", "power.m2"]
    assert all("cannot open /dev/i2c-1" in line for line in faults)
