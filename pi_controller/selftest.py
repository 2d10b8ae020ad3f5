"""`g2p-pi selftest`: open every device of the hardware rig on its own, read it a few
times and print one table row per device (device, address/pin, value, ok/fault), or
with `--json` one JSON list of the same rows.

Each device is opened separately, so one missing device does not hide the others.
The motors are only set to duty 0 and read back: nothing moves.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any, TextIO, TypeVar

from pi_controller.drivers.ina219 import SMBusI2C
from pi_controller.errors import DeviceError, RigError
from pi_controller.hardware_config import (
    ENCODERS,
    MOTORS,
    SPI0_SELECT_PINS,
    HardwareConfig,
    parse_config,
)
from pi_controller.rigs.hardware import (
    default_pin_factory,
    open_encoder,
    open_motor,
    open_power_sensor,
    open_smbus,
    open_treadmill,
)

HEADER = ("device", "address/pin", "value", "status")
_D = TypeVar("_D")


@dataclass(frozen=True)
class Row:
    """One line of the table; `fault` is None when every read succeeded."""

    device: str
    where: str
    value: str
    fault: str | None = None

    @property
    def status(self) -> str:
        return "ok" if self.fault is None else f"fault: {self.fault}"


def run_selftest(
    config: Mapping[str, Any],
    *,
    reads: int = 3,
    out: TextIO = sys.stdout,
    pin_factory: Any = None,
    smbus: Any = None,
    as_json: bool = False,
) -> int:
    """Check every device `reads` times; print the table (or, with `as_json`, a JSON list
    of {device, where, value, fault}, fault null when ok) to `out`; 0 if all ok, else 1.

    `config` is the `[rig]` table (a ConfigError propagates). `pin_factory` and
    `smbus` default as in `HardwareRig.from_config`.
    """
    if reads < 1:
        raise ValueError(f"reads must be at least 1, got {reads}")
    cfg = parse_config(config)
    if pin_factory is None:
        pin_factory = default_pin_factory()
    with ExitStack() as stack:
        test = _SelfTest(cfg, reads, pin_factory, stack)
        rows = [
            *(test.encoder(name) for name in ENCODERS),
            test.treadmill(),
            *test.power_sensors(smbus),
            *(test.motor(name) for name in MOTORS),
        ]
    if as_json:
        print(json.dumps([dataclasses.asdict(row) for row in rows]), file=out)
    else:
        _print_table(rows, out)
    return 0 if all(row.fault is None for row in rows) else 1


class _SelfTest:
    """One method per kind of device, each returning its table row(s)."""

    def __init__(self, cfg: HardwareConfig, reads: int, pin_factory: Any, stack: ExitStack):
        self.cfg = cfg
        self.reads = reads
        self.pin_factory = pin_factory
        self.stack = stack

    def encoder(self, name: str) -> Row:
        enc = self.cfg.encoders[name]
        where = f"SPI{enc.spi_port} CE{enc.spi_device} (GPIO {SPI0_SELECT_PINS[enc.spi_device]})"

        def probe() -> str:
            device = self._opened(open_encoder(name, enc, self.pin_factory))
            degrees = [device.read_deg() for _ in range(self.reads)]
            return f"{degrees[-1]:.2f} deg"

        return _row(f"encoders.{name}", where, probe)

    def treadmill(self) -> Row:
        tm = self.cfg.treadmill

        def probe() -> str:
            counter = self._opened(open_treadmill(tm, self.pin_factory))
            counts = [counter.counts for _ in range(self.reads)]
            return f"{counts[-1]} counts ({counts[-1] * counter.mm_per_count:.1f} mm)"

        return _row("treadmill", f"GPIO {tm.pin_a}, {tm.pin_b}", probe)

    def power_sensors(self, smbus: Any) -> list[Row]:
        bus_number = self.cfg.power.i2c_bus
        places = {m: f"I2C{bus_number} 0x{self.cfg.power.sensors[m].address:02X}" for m in MOTORS}
        try:
            bus = smbus if smbus is not None else open_smbus(bus_number)
        except DeviceError as exc:
            return [Row(f"power.{m}", places[m], "-", str(exc)) for m in MOTORS]
        i2c = self._opened(SMBusI2C(bus, owns_bus=smbus is None))
        rows = []
        for name in MOTORS:

            def probe(name: str = name) -> str:
                sensor = open_power_sensor(name, self.cfg.power.sensors[name], i2c)
                last = [sensor.read() for _ in range(self.reads)][-1]
                volts = sensor.bus_voltage_v()
                return f"{volts:.2f} V, {last.current_a:.3f} A, {last.power_w:.2f} W"

            row = _row(f"power.{name}", places[name], probe)
            if row.fault is not None:
                answering = ", ".join(f"0x{a:02X}" for a in i2c.scan()) or "none"
                row = Row(row.device, row.where, row.value, f"{row.fault} (answering: {answering})")
            rows.append(row)
        return rows

    def motor(self, name: str) -> Row:
        mc = self.cfg.motors[name]
        where = f"GPIO {mc.pin} ({mc.backend})"
        if mc.backend == "sysfs":
            where = f"GPIO {mc.pin} ({mc.pwmchip}/pwm{mc.channel})"

        def probe() -> str:
            motor = self._opened(open_motor(name, mc, self.pin_factory))
            for _ in range(self.reads):
                motor.set_duty(0.0)
                duty = motor.read_duty()
                if duty != 0.0:
                    raise DeviceError(f"wrote duty 0, read back {duty}")
            return f"duty {duty:.3f} at {motor.frequency_hz:g} Hz"

        return _row(f"motors.{name}", where, probe)

    def _opened(self, device: _D) -> _D:
        """Close `device` when the self-test ends."""
        self.stack.callback(device.close)  # type: ignore[attr-defined]
        return device


def _row(device: str, where: str, probe: Callable[[], str]) -> Row:
    """Run `probe`; a device error becomes the row's fault."""
    try:
        return Row(device, where, probe())
    except (RigError, OSError) as exc:
        return Row(device, where, "-", f"{type(exc).__name__}: {exc}")


def _print_table(rows: list[Row], out: TextIO) -> None:
    cells = [HEADER, *((r.device, r.where, r.value, r.status) for r in rows)]
    widths = [max(len(row[i]) for row in cells) for i in range(len(HEADER) - 1)]
    for row in cells:
        padded = [cell.ljust(width) for cell, width in zip(row, widths, strict=False)]
        print("  ".join([*padded, row[-1]]), file=out)
