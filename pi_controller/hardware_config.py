"""The hardware rig's typed configuration, loaded from the `[rig]` table of a TOML file.

Layout (see deploy/rig.example.toml)::

    [rig.encoders.hip]    [rig.encoders.knee]     AMT203 on SPI0 CE0 / CE1
    [rig.treadmill]                               AMT103 quadrature on two GPIOs
    [rig.power]           i2c_bus, rate_hz        the INA219 sampling thread
    [rig.power.m0] … [rig.power.m2]               one INA219 per motor
    [rig.motors.m0] … [rig.motors.m2]             one PWM output per motor

Every validation error is a `ConfigError` whose message starts with the key path
(e.g. "rig.motors.m1.pin: GPIO 12 is already used by rig.motors.m0.pin").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pi_controller.config_tables import build, field_values, read_toml
from pi_controller.drivers.pwm import BACKENDS, HARDWARE_PWM_PINS
from pi_controller.errors import ConfigError
from protocol.columns import MOTORS

ENCODERS = ("hip", "knee")

#: GPIO pins of gpiozero's hardware SPI port 0: chip selects by device number, then the bus pins.
SPI0_SELECT_PINS = (8, 7)
SPI0_BUS_PINS = {11: "SCLK", 10: "MOSI", 9: "MISO"}
#: (SDA, SCL) of the I2C buses whose pins are fixed on the 40-pin header.
I2C_PINS = {0: (0, 1), 1: (2, 3)}
INA219_ADDRESSES = range(0x40, 0x50)
INA219_MAX_SHUNT_V = 0.32  #: full scale of the INA219's widest PGA range (÷8)
MAX_GPIO = 27  #: BCM GPIO numbers on the 40-pin header are 0..27


@dataclass(frozen=True)
class EncoderConfig:
    """One AMT203 absolute joint encoder."""

    spi_device: int
    """Chip select on SPI port 0: 0 = CE0 (GPIO 8), 1 = CE1 (GPIO 7)."""
    spi_port: int = 0
    """SPI port; gpiozero's hardware SPI exists on port 0 only."""
    offset_deg: float = 0.0
    """Angle subtracted after the direction, degrees, so the configured zero posture reads 0°."""
    direction: int = 1
    """+1 if the joint angle grows with the encoder's counts, −1 if it shrinks."""
    max_polls: int = 20
    """NOP polls to wait for the command echo before the read counts as failed."""
    byte_gap_us: float = 20.0
    """Minimum time between two SPI bytes (chip select released in between), µs."""

    def check(self, where: str) -> None:
        if self.spi_port != 0:
            raise ConfigError(f"{where}.spi_port: only SPI port 0 is supported, got {self.spi_port}")
        if self.spi_device not in (0, 1):
            raise ConfigError(f"{where}.spi_device: must be 0 (CE0) or 1 (CE1), got {self.spi_device}")
        _check_direction(self.direction, f"{where}.direction")
        if self.max_polls < 1:
            raise ConfigError(f"{where}.max_polls: must be at least 1, got {self.max_polls}")
        if self.byte_gap_us < 0:
            raise ConfigError(f"{where}.byte_gap_us: must be non-negative, got {self.byte_gap_us}")


@dataclass(frozen=True)
class BeltEncoderConfig:
    """The AMT103 incremental encoder on the treadmill drum."""

    pin_a: int
    """GPIO of channel A (BCM numbering)."""
    pin_b: int
    """GPIO of channel B (BCM numbering)."""
    ppr: int
    """Pulses per revolution set on the AMT103 (one count per full quadrature cycle)."""
    drum_diameter_mm: float
    """Diameter of the drum the encoder turns with, mm."""
    direction: int = 1
    """+1 if gpiozero's clockwise steps (A leading B) are backward belt motion, else −1."""

    def check(self, where: str) -> None:
        _check_gpio(self.pin_a, f"{where}.pin_a")
        _check_gpio(self.pin_b, f"{where}.pin_b")
        if self.ppr < 1:
            raise ConfigError(f"{where}.ppr: must be positive, got {self.ppr}")
        if self.drum_diameter_mm <= 0:
            raise ConfigError(
                f"{where}.drum_diameter_mm: must be positive, got {self.drum_diameter_mm}"
            )
        _check_direction(self.direction, f"{where}.direction")


@dataclass(frozen=True)
class PowerSensorConfig:
    """One INA219 on a motor's supply."""

    address: int
    """7-bit I2C address, 0x40–0x4F (set by the A0/A1 straps)."""
    shunt_ohms: float = 0.1
    """Shunt resistor, Ω (0.1 Ω on the Adafruit breakout)."""
    max_current_a: float = 2.0
    """Over-current limit of the motor, A; the sensor is calibrated to measure beyond it."""

    def check(self, where: str) -> None:
        if self.address not in INA219_ADDRESSES:
            raise ConfigError(
                f"{where}.address: an INA219 answers at 0x40–0x4F, got {_hex(self.address)}"
            )
        if self.shunt_ohms <= 0:
            raise ConfigError(f"{where}.shunt_ohms: must be positive, got {self.shunt_ohms}")
        if self.max_current_a <= 0:
            raise ConfigError(f"{where}.max_current_a: must be positive, got {self.max_current_a}")
        shunt_v = self.max_current_a * self.shunt_ohms
        if shunt_v >= INA219_MAX_SHUNT_V:
            raise ConfigError(
                f"{where}.max_current_a: {self.max_current_a} A through {self.shunt_ohms} Ω is "
                f"{shunt_v:.3g} V, beyond the INA219's {INA219_MAX_SHUNT_V} V shunt range; "
                f"use a smaller shunt"
            )


@dataclass(frozen=True)
class PowerConfig:
    """The three INA219s and the thread that samples them."""

    sensors: dict[str, PowerSensorConfig]
    """m0, m1, m2 → sensor."""
    i2c_bus: int = 1
    """Linux I2C bus number (/dev/i2c-N)."""
    rate_hz: float = 500.0
    """Sampling rate of every sensor, Hz (the paper sampled at 500 Hz). Above what the bus
    allows the thread samples back to back (with a 0.1 ms pause), i.e. as fast as it can."""

    def check(self, where: str) -> None:
        if self.i2c_bus < 0:
            raise ConfigError(f"{where}.i2c_bus: must be non-negative, got {self.i2c_bus}")
        if not 0 < self.rate_hz <= 10_000:
            raise ConfigError(f"{where}.rate_hz: must be in (0, 10000] Hz, got {self.rate_hz}")


@dataclass(frozen=True)
class MotorConfig:
    """One motor's PWM output."""

    backend: str
    """"gpiozero" (PWMOutputDevice on the default pin factory) or "sysfs" (kernel hardware PWM)."""
    pin: int
    """GPIO the motor driver's PWM input is wired to (BCM numbering)."""
    frequency_hz: float = 1000.0
    """PWM frequency, Hz."""
    duty_min: float = 0.0
    """Duty cycle written for activation 0, fraction in [0, 1)."""
    duty_max: float = 1.0
    """Duty cycle written for activation 1, fraction in (duty_min, 1]."""
    pwmchip: str = "/sys/class/pwm/pwmchip0"
    """sysfs backend: the PWM chip directory."""
    channel: int | None = None
    """sysfs backend: channel of the chip routed to `pin` (required there, unused otherwise)."""

    def check(self, where: str) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(
                f"{where}.backend: unknown PWM backend {self.backend!r} "
                f"(known: {', '.join(sorted(BACKENDS))})"
            )
        _check_gpio(self.pin, f"{where}.pin")
        if self.frequency_hz <= 0:
            raise ConfigError(f"{where}.frequency_hz: must be positive, got {self.frequency_hz}")
        if not 0.0 <= self.duty_min < self.duty_max <= 1.0:
            raise ConfigError(
                f"{where}.duty_min: need 0 ≤ duty_min < duty_max ≤ 1, "
                f"got {self.duty_min} and {self.duty_max}"
            )
        if self.backend == "sysfs":
            if self.pin not in HARDWARE_PWM_PINS:
                pins = ", ".join(map(str, HARDWARE_PWM_PINS))
                raise ConfigError(
                    f"{where}.pin: hardware PWM is only on GPIO {pins}, got GPIO {self.pin}"
                )
            if self.channel is None or not 0 <= self.channel <= 3:
                raise ConfigError(
                    f"{where}.channel: the sysfs backend needs the PWM channel 0–3 "
                    f"routed to GPIO {self.pin}, got {self.channel}"
                )
        elif self.channel is not None:
            raise ConfigError(f"{where}.channel: only the sysfs backend takes a channel")


@dataclass(frozen=True)
class HardwareConfig:
    """Every device of the paper's rig."""

    encoders: dict[str, EncoderConfig]
    """hip, knee → AMT203."""
    treadmill: BeltEncoderConfig
    """The belt encoder."""
    power: PowerConfig
    """The power sensors."""
    motors: dict[str, MotorConfig]
    """m0, m1, m2 → PWM output."""

    def to_dict(self) -> dict[str, Any]:
        """The config as plain TOML-shaped data (`parse_config(cfg.to_dict()) == cfg`)."""
        power: dict[str, Any] = {"i2c_bus": self.power.i2c_bus, "rate_hz": self.power.rate_hz}
        power.update({m: dataclasses.asdict(s) for m, s in self.power.sensors.items()})
        return {
            "encoders": {n: dataclasses.asdict(e) for n, e in self.encoders.items()},
            "treadmill": dataclasses.asdict(self.treadmill),
            "power": power,
            "motors": {
                m: {k: v for k, v in dataclasses.asdict(c).items() if v is not None}
                for m, c in self.motors.items()
            },
        }


def load_hardware_config(path: Path) -> HardwareConfig:
    """Read the `[rig]` table of the TOML file at `path`."""
    document = read_toml(path)
    if "rig" not in document:
        raise ConfigError(f"{path}: rig: missing (the devices live in the [rig] table)")
    return parse_config(document["rig"])


def parse_config(raw: Mapping[str, Any], where: str = "rig") -> HardwareConfig:
    """Validate the `[rig]` table (with or without its `name`, which must then be "hardware")."""
    table = _table(raw, where)
    if table.get("name", "hardware") != "hardware":
        raise ConfigError(f"{where}.name: this is the hardware rig's config, got {table['name']!r}")
    _no_unknown(table, {"name", "encoders", "treadmill", "power", "motors"}, where)

    power_where = f"{where}.power"
    power_group = _group(table, "power", where)
    sensors = _devices(power_group, MOTORS, power_where, scalars=("i2c_bus", "rate_hz"))
    power = PowerConfig(
        sensors={m: build(PowerSensorConfig, t, f"{power_where}.{m}") for m, t in sensors.items()},
        **field_values(PowerConfig, {k: v for k, v in power_group.items() if k not in MOTORS},
                       power_where, skip=("sensors",)),
    )
    power.check(power_where)
    encoders = _devices(_group(table, "encoders", where), ENCODERS, f"{where}.encoders")
    motors = _devices(_group(table, "motors", where), MOTORS, f"{where}.motors")
    config = HardwareConfig(
        encoders={n: build(EncoderConfig, t, f"{where}.encoders.{n}") for n, t in encoders.items()},
        treadmill=build(BeltEncoderConfig, _required(table, "treadmill", where), f"{where}.treadmill"),
        power=power,
        motors={m: build(MotorConfig, t, f"{where}.motors.{m}") for m, t in motors.items()},
    )
    _check_shared_resources(config, where)
    return config


# --- validation helpers ---------------------------------------------------------------------


def _check_shared_resources(config: HardwareConfig, where: str) -> None:
    """No GPIO, chip select, I2C address or PWM channel may be claimed twice."""
    owners: dict[int, str] = {}

    def claim(pin: int, key: str, owner: str | None = None) -> None:
        if pin in owners:
            raise ConfigError(f"{key}: GPIO {pin} is already used by {owners[pin]}")
        owners[pin] = owner or key

    for pin, role in SPI0_BUS_PINS.items():
        claim(pin, f"{where}.encoders", f"{where}.encoders (SPI0 {role})")
    for name, enc in config.encoders.items():
        key = f"{where}.encoders.{name}.spi_device"
        claim(SPI0_SELECT_PINS[enc.spi_device], key, f"{key} (SPI0 CE{enc.spi_device})")
    claim(config.treadmill.pin_a, f"{where}.treadmill.pin_a")
    claim(config.treadmill.pin_b, f"{where}.treadmill.pin_b")
    for pin, role in zip(I2C_PINS.get(config.power.i2c_bus, ()), ("SDA", "SCL"), strict=False):
        claim(pin, f"{where}.power.i2c_bus", f"{where}.power.i2c_bus (I2C{config.power.i2c_bus} {role})")
    for name, motor in config.motors.items():
        claim(motor.pin, f"{where}.motors.{name}.pin")

    addresses: dict[int, str] = {}
    for name, sensor in config.power.sensors.items():
        key = f"{where}.power.{name}.address"
        if sensor.address in addresses:
            raise ConfigError(
                f"{key}: {_hex(sensor.address)} is already used by {addresses[sensor.address]}"
            )
        addresses[sensor.address] = key

    channels: dict[tuple[str, int], str] = {}
    for name, motor in config.motors.items():
        if motor.backend != "sysfs":
            continue
        assert motor.channel is not None  # checked by MotorConfig.check
        key = f"{where}.motors.{name}.channel"
        slot = (motor.pwmchip.rstrip("/"), motor.channel)
        if slot in channels:
            raise ConfigError(
                f"{key}: {slot[0]}/pwm{slot[1]} is already used by {channels[slot]}"
            )
        channels[slot] = key


def _table(raw: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: must be a table, got {type(raw).__name__}")
    return raw


def _required(table: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise ConfigError(f"{where}.{key}: missing")
    return table[key]


def _group(table: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    """The required sub-table `table[key]`."""
    return _table(_required(table, key, where), f"{where}.{key}")


def _no_unknown(table: Mapping[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")


def _devices(
    group: Mapping[str, Any], names: tuple[str, ...], where: str, scalars: Collection[str] = ()
) -> dict[str, Mapping[str, Any]]:
    """The sub-tables `names` of `group` (the table at `where`), each required, in that order."""
    for name in group:
        if name not in names and name not in scalars:
            raise ConfigError(f"{where}.{name}: unknown device (expected {', '.join(names)})")
    missing = [name for name in names if name not in group]
    if missing:
        raise ConfigError(f"{where}.{missing[0]}: missing (the rig needs {', '.join(names)})")
    return {name: _table(group[name], f"{where}.{name}") for name in names}


def _check_gpio(pin: int, key: str) -> None:
    if not 0 <= pin <= MAX_GPIO:
        raise ConfigError(f"{key}: must be a GPIO number 0–{MAX_GPIO}, got {pin}")


def _check_direction(direction: int, key: str) -> None:
    if direction not in (1, -1):
        raise ConfigError(f"{key}: must be +1 or -1, got {direction}")


def _hex(value: int) -> str:
    return f"0x{value:02X}"
