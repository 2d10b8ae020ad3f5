"""The hardware rig's config: the example file, and clear errors naming the key."""

from __future__ import annotations

import copy
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest

from pi_controller.errors import ConfigError
from pi_controller.hardware_config import (
    EncoderConfig,
    HardwareConfig,
    MotorConfig,
    load_hardware_config,
    parse_config,
)

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "rig.example.toml"


def example() -> dict[str, Any]:
    """The example file's [rig] table as a plain dict."""
    with open(EXAMPLE, "rb") as f:
        return tomllib.load(f)["rig"]


def edited(path: str, value: Any) -> dict[str, Any]:
    """The example with `value` at the dotted `path` (None deletes the key)."""
    raw = copy.deepcopy(example())
    *parents, last = path.split(".")
    table = raw
    for key in parents:
        table = table[key]
    if value is None:
        del table[last]
    else:
        table[last] = value
    return raw


def test_example_is_the_paper_rig() -> None:
    cfg = load_hardware_config(EXAMPLE)
    assert isinstance(cfg, HardwareConfig)
    assert cfg.encoders["hip"] == EncoderConfig(spi_device=0)
    assert cfg.encoders["knee"].spi_device == 1
    assert [cfg.power.sensors[m].address for m in ("m0", "m1", "m2")] == [0x40, 0x41, 0x44]
    assert cfg.power.rate_hz == 500.0
    assert [(m.backend, m.pin) for m in cfg.motors.values()] == [
        ("sysfs", 12), ("sysfs", 13), ("gpiozero", 18)
    ]
    assert cfg.motors["m1"] == MotorConfig(
        backend="sysfs", pin=13, frequency_hz=20000.0, channel=1
    )


def test_to_dict_round_trips_as_plain_data() -> None:
    cfg = load_hardware_config(EXAMPLE)
    plain = cfg.to_dict()
    assert parse_config(plain) == cfg
    assert "name" not in plain and plain["power"]["m2"]["address"] == 0x44


def test_name_is_optional_but_must_be_hardware() -> None:
    assert parse_config(edited("name", None)) == load_hardware_config(EXAMPLE)
    with pytest.raises(ConfigError, match=r"^rig\.name: .*'fake'"):
        parse_config(edited("name", "fake"))


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        # missing or unknown devices
        ("encoders.knee", None, "rig.encoders.knee: missing"),
        ("motors.m2", None, "rig.motors.m2: missing"),
        ("power.m1", None, "rig.power.m1: missing"),
        ("treadmill", None, "rig.treadmill: missing"),
        ("motors.m3", {"backend": "gpiozero", "pin": 21}, "rig.motors.m3: unknown device"),
        ("encoders.ankle", {"spi_device": 1}, "rig.encoders.ankle: unknown device"),
        # pins and buses used twice
        ("motors.m1.pin", 12, "rig.motors.m1.pin: GPIO 12 is already used by rig.motors.m0.pin"),
        ("treadmill.pin_a", 8,
         "rig.treadmill.pin_a: GPIO 8 is already used by rig.encoders.hip.spi_device (SPI0 CE0)"),
        ("treadmill.pin_b", 11,
         "rig.treadmill.pin_b: GPIO 11 is already used by rig.encoders (SPI0 SCLK)"),
        ("motors.m2.pin", 3,
         "rig.motors.m2.pin: GPIO 3 is already used by rig.power.i2c_bus (I2C1 SCL)"),
        ("motors.m2.pin", 5, "rig.motors.m2.pin: GPIO 5 is already used by rig.treadmill.pin_a"),
        ("encoders.knee.spi_device", 0,
         "rig.encoders.knee.spi_device: GPIO 8 is already used by rig.encoders.hip.spi_device"),
        ("power.m1.address", 0x40,
         "rig.power.m1.address: 0x40 is already used by rig.power.m0.address"),
        ("motors.m1.channel", 0,
         "rig.motors.m1.channel: /sys/class/pwm/pwmchip0/pwm0 is already used by "
         "rig.motors.m0.channel"),
        # out of range
        ("power.m1.address", 0x50, "rig.power.m1.address: an INA219 answers at 0x40–0x4F, got 0x50"),
        ("power.m0.address", 0x3F, "rig.power.m0.address: an INA219 answers at 0x40–0x4F"),
        ("power.m0.max_current_a", 4.0, "rig.power.m0.max_current_a: 4.0 A through 0.1 Ω"),
        ("power.rate_hz", 0.0, "rig.power.rate_hz: must be in"),
        ("encoders.hip.spi_device", 2, "rig.encoders.hip.spi_device: must be 0 (CE0) or 1"),
        ("encoders.hip.spi_port", 1, "rig.encoders.hip.spi_port: only SPI port 0"),
        ("encoders.knee.direction", 0, "rig.encoders.knee.direction: must be +1 or -1"),
        ("treadmill.pin_a", 40, "rig.treadmill.pin_a: must be a GPIO number 0–27"),
        ("treadmill.drum_diameter_mm", -1.0, "rig.treadmill.drum_diameter_mm: must be positive"),
        ("motors.m0.duty_max", 1.5, "rig.motors.m0.duty_min: need 0 ≤ duty_min < duty_max ≤ 1"),
        # backends
        ("motors.m2.backend", "pigpio",
         "rig.motors.m2.backend: unknown PWM backend 'pigpio' (known: gpiozero, sysfs)"),
        ("motors.m0.channel", None, "rig.motors.m0.channel: the sysfs backend needs"),
        ("motors.m2.channel", 2, "rig.motors.m2.channel: only the sysfs backend takes a channel"),
        ("motors.m0.pin", 21, "rig.motors.m0.pin: hardware PWM is only on GPIO 12, 13, 18, 19"),
        # keys and types
        ("treadmill.ppr_typo", 1, "rig.treadmill.ppr_typo: unknown key"),
        ("treadmill.ppr", None, "rig.treadmill.ppr: missing"),
        ("treadmill.ppr", "48", "rig.treadmill.ppr: must be an integer, got str '48'"),
        ("treadmill.ppr", 48.0, "rig.treadmill.ppr: must be an integer, got float"),
        ("encoders.hip.direction", True, "rig.encoders.hip.direction: must be an integer, got bool"),
        ("power.m0.shunt_ohms", "0.1", "rig.power.m0.shunt_ohms: must be a number"),
        ("motors.m0.frequency_hz", float("inf"), "rig.motors.m0.frequency_hz: must be finite"),
        ("motors.m1", "sysfs", "rig.motors.m1: must be a table, got str"),
        ("power.i2c_bus", "1", "rig.power.i2c_bus: must be an integer"),
        ("wheels", {}, "rig.wheels: unknown key"),
    ],
)
def test_bad_config_names_the_key(path: str, value: Any, message: str) -> None:
    with pytest.raises(ConfigError, match="^" + re.escape(message)):
        parse_config(edited(path, value))


def test_integers_are_accepted_for_floats() -> None:
    cfg = parse_config(edited("treadmill.drum_diameter_mm", 60))
    assert cfg.treadmill.drum_diameter_mm == 60.0
    assert isinstance(cfg.treadmill.drum_diameter_mm, float)


def test_a_device_declared_twice_in_toml(tmp_path: Path) -> None:
    text = EXAMPLE.read_text() + '\n[rig.motors.m0]\nbackend = "gpiozero"\npin = 21\n'
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"rig\.toml is not valid TOML: .*motors.*m0"):
        load_hardware_config(path)


def test_a_file_without_rig_table_or_at_all(tmp_path: Path) -> None:
    empty = tmp_path / "empty.toml"
    empty.write_text("[daemon]\n")
    with pytest.raises(ConfigError, match="rig: missing"):
        load_hardware_config(empty)
    with pytest.raises(ConfigError, match="absent.toml does not exist"):
        load_hardware_config(tmp_path / "absent.toml")
