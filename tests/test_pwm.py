"""Motor PWM: activation → duty, the gpiozero backend on MockPWMPin, the sysfs backend on a
temporary directory laid out like /sys/class/pwm/pwmchipN."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pi_controller.drivers.pwm import GpiozeroPWM, SysfsPWM, activation_to_duty, open_pwm
from pi_controller.errors import ConfigError, DeviceError
from sim_bridge.devices import MockRigFactory, mock_pin_factory


def make_pwmchip(root: Path, *, npwm: int = 2, exported: tuple[int, ...] = ()) -> Path:
    """A directory shaped like a sysfs PWM chip, with `exported` channels already present."""
    chip = root / "pwmchip0"
    chip.mkdir(parents=True)
    (chip / "npwm").write_text(f"{npwm}\n")
    (chip / "export").write_text("")
    (chip / "unexport").write_text("")
    for channel in exported:
        export_channel(chip, channel)
    return chip


def export_channel(chip: Path, channel: int) -> None:
    """What the kernel does on `echo N > export` (the directory appears with its files)."""
    staging = chip / f".pwm{channel}"
    staging.mkdir()
    for attribute, value in (("period", "0"), ("duty_cycle", "0"), ("enable", "0")):
        (staging / attribute).write_text(value)
    staging.rename(chip / f"pwm{channel}")


def test_activation_maps_onto_the_duty_band() -> None:
    assert activation_to_duty(0.0, 0.1, 0.9) == 0.1
    assert activation_to_duty(1.0, 0.1, 0.9) == pytest.approx(0.9)
    assert activation_to_duty(0.5, 0.1, 0.9) == pytest.approx(0.5)
    assert activation_to_duty(0.15, 0.0, 1.0) == 0.15


@given(a=st.floats(0.0, 1.0), lo=st.floats(0.0, 0.5), hi=st.floats(0.5, 1.0))
def test_duty_stays_in_its_band(a: float, lo: float, hi: float) -> None:
    assert lo <= activation_to_duty(a, lo, hi) <= hi


@pytest.mark.parametrize("bad", [-0.01, 1.01, float("nan")])
def test_activation_outside_unit_interval_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="activation"):
        activation_to_duty(bad, 0.0, 1.0)


@pytest.fixture
def factory() -> Iterator[MockRigFactory]:
    with mock_pin_factory() as f:
        yield f


def test_gpiozero_duty_reads_back_from_the_mock_pin(factory: MockRigFactory) -> None:
    pwm = GpiozeroPWM(18, frequency_hz=2000.0, pin_factory=factory)
    pin = factory.pin(18)
    assert pin.frequency == 2000.0
    assert pin.state == 0.0
    assert pwm.set_duty(0.37) == pytest.approx(0.37)
    assert pin.state == pytest.approx(0.37)
    with pytest.raises(ValueError, match="duty"):
        pwm.set_duty(1.2)
    assert pwm.read_duty() == pytest.approx(0.37)
    pwm.close()
    pwm.close()
    assert pin.state == 0.0 and pin.frequency is None
    with pytest.raises(DeviceError, match="closed"):
        pwm.set_duty(0.5)


def test_gpiozero_pin_in_use_is_a_device_error(factory: MockRigFactory) -> None:
    first = GpiozeroPWM(12, frequency_hz=1000.0, pin_factory=factory)
    with pytest.raises(DeviceError, match=r"rig\.motors\.m1: cannot open PWM on GPIO 12"):
        GpiozeroPWM(12, frequency_hz=1000.0, pin_factory=factory, name="rig.motors.m1")
    first.close()


def test_sysfs_writes_period_duty_and_enable(tmp_path: Path) -> None:
    chip = make_pwmchip(tmp_path, exported=(1,))
    pwm = SysfsPWM(chip, 1, frequency_hz=20_000.0)
    files = chip / "pwm1"
    assert (files / "period").read_text() == "50000"  # ns
    assert (files / "enable").read_text() == "1"
    assert pwm.set_duty(0.25) == 0.25
    assert (files / "duty_cycle").read_text() == "12500"
    assert pwm.read_duty() == 0.25
    assert pwm.set_duty(1 / 3) == pytest.approx(16667 / 50000)  # whole nanoseconds
    with pytest.raises(ValueError, match="duty"):
        pwm.set_duty(-0.1)
    pwm.close()
    pwm.close()
    assert (files / "duty_cycle").read_text() == "0"
    assert (files / "enable").read_text() == "0"
    assert (chip / "unexport").read_text() == "1"
    with pytest.raises(DeviceError, match="closed"):
        pwm.set_duty(0.1)


def test_sysfs_exports_the_channel_and_waits_for_it(tmp_path: Path) -> None:
    chip = make_pwmchip(tmp_path)

    def kernel() -> None:  # udev makes the files appear a little after the export
        deadline = time.monotonic() + 2.0
        while (chip / "export").read_text() != "0" and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(0.03)
        export_channel(chip, 0)

    thread = threading.Thread(target=kernel)
    thread.start()
    pwm = SysfsPWM(chip, 0, frequency_hz=1000.0)
    thread.join()
    assert (chip / "pwm0" / "period").read_text() == "1000000"
    pwm.close()


def test_sysfs_channel_that_never_appears_times_out(tmp_path: Path) -> None:
    chip = make_pwmchip(tmp_path)
    with pytest.raises(DeviceError, match=r"rig\.motors\.m0: .*pwm1 did not become writable"):
        SysfsPWM(chip, 1, frequency_hz=1000.0, name="rig.motors.m0", export_timeout_s=0.05)
    assert (chip / "export").read_text() == "1"


def test_sysfs_missing_chip_or_channel(tmp_path: Path) -> None:
    with pytest.raises(DeviceError, match="dtoverlay"):
        SysfsPWM(tmp_path / "pwmchip9", 0, frequency_hz=1000.0)
    chip = make_pwmchip(tmp_path, npwm=2)
    with pytest.raises(DeviceError, match="has 2 channels, no pwm3"):
        SysfsPWM(chip, 3, frequency_hz=1000.0)


def test_backend_is_chosen_by_name(factory: MockRigFactory, tmp_path: Path) -> None:
    chip = make_pwmchip(tmp_path, exported=(0,))
    hardware = open_pwm("sysfs", pin=12, frequency_hz=500.0, pwmchip=chip, channel=0)
    software = open_pwm("gpiozero", pin=18, frequency_hz=500.0, pin_factory=factory)
    assert isinstance(hardware, SysfsPWM) and isinstance(software, GpiozeroPWM)
    hardware.close()
    software.close()


def test_unknown_backend_or_missing_channel_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"rig\.motors\.m2\.backend: unknown PWM backend 'pigpio'"):
        open_pwm("pigpio", pin=18, frequency_hz=500.0, name="rig.motors.m2")
    with pytest.raises(ConfigError, match=r"rig\.motors\.m0\.channel"):
        open_pwm("sysfs", pin=12, frequency_hz=500.0, name="rig.motors.m0")
