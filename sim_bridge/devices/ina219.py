"""An INA219 register map behind a fake smbus2 bus.

`FakeSMBus` answers the calls `pi_controller.drivers.ina219.SMBusI2C` makes on an
`smbus2.SMBus` (`i2c_rdwr` with real `smbus2.i2c_msg` messages, `write_quick`), so
everything above the bus, adafruit's driver included, is the real code. An address
with no chip raises OSError(errno 121, Remote I/O error), as the kernel does.

`FakeINA219` converts continuously from a settable true shunt current and bus
voltage, with the datasheet's arithmetic in register units:

    shunt voltage register = round(I × R_shunt / 10 µV), clipped to the PGA range
    bus voltage register   = round(V_bus / 4 mV) << 3 | CNVR << 1 | OVF
    current register       = trunc(shunt voltage register × calibration / 4096)
    power register         = trunc(|current register| × bus voltage / 5000)

Current and power read 0 until the calibration register is written.
"""

from __future__ import annotations

import ctypes
import errno
import os

from smbus2 import i2c_msg
from smbus2.smbus2 import I2C_M_RD

REG_CONFIG = 0x00
REG_SHUNT_VOLTAGE = 0x01
REG_BUS_VOLTAGE = 0x02
REG_POWER = 0x03
REG_CURRENT = 0x04
REG_CALIBRATION = 0x05
CONFIG_DEFAULT = 0x399F  #: 32 V range, PGA ÷8, 12-bit, shunt and bus continuous
CONFIG_RESET = 0x8000
SHUNT_LSB_V = 10e-6
BUS_LSB_V = 4e-3


class FakeINA219:
    """One INA219's registers (16 bit, big-endian on the wire) and its register pointer."""

    def __init__(
        self, *, shunt_ohms: float = 0.1, current_a: float = 0.0, bus_voltage_v: float = 0.0
    ) -> None:
        self.shunt_ohms = shunt_ohms
        self.current_a = current_a  #: true current through the shunt, A
        self.bus_voltage_v = bus_voltage_v  #: true load-side bus voltage, V
        self.reset()

    def reset(self) -> None:
        """Power-on state, as after a brown-out: default config, calibration 0."""
        self.config = CONFIG_DEFAULT
        self.calibration = 0
        self.pointer = REG_CONFIG

    @property
    def gain(self) -> int:
        """PGA setting (PG field): the shunt range is 40 mV × 2**gain."""
        return (self.config >> 11) & 0x3

    def shunt_register(self) -> int:
        full_scale = 4000 << self.gain  # 40 mV / 10 µV, doubled per PGA step
        raw = round(self.current_a * self.shunt_ohms / SHUNT_LSB_V)
        return max(-full_scale, min(full_scale, raw))

    def bus_counts(self) -> int:
        """The 13-bit bus voltage field (BD), 4 mV per count."""
        full_scale = 8000 if self.config & (1 << 13) else 4000  # 32 V or 16 V range
        return max(0, min(full_scale, round(self.bus_voltage_v / BUS_LSB_V)))

    def current_register(self) -> int:
        return int(self.shunt_register() * self.calibration / 4096)

    def power_register(self) -> int:
        return int(abs(self.current_register()) * self.bus_counts() / 5000)

    def register(self, address: int) -> int:
        """The 16-bit value of register `address` (two's complement for signed registers)."""
        if address == REG_CONFIG:
            return self.config
        if address == REG_SHUNT_VOLTAGE:
            return self.shunt_register() & 0xFFFF
        if address == REG_BUS_VOLTAGE:
            current, power = self.current_register(), self.power_register()
            overflow = not -0x8000 <= current <= 0x7FFF or power > 0xFFFF
            return self.bus_counts() << 3 | 1 << 1 | int(overflow)
        if address == REG_POWER:
            return min(self.power_register(), 0xFFFF)
        if address == REG_CURRENT:
            return max(-0x8000, min(0x7FFF, self.current_register())) & 0xFFFF
        if address == REG_CALIBRATION:
            return self.calibration
        return 0

    def write(self, data: bytes) -> None:
        """An I2C write: the register pointer, optionally followed by a 16-bit value."""
        if not data:
            return
        self.pointer = data[0]
        if len(data) < 3:
            return
        value = data[1] << 8 | data[2]
        if self.pointer == REG_CONFIG:
            if value & CONFIG_RESET:
                self.reset()
            else:
                self.config = value
        elif self.pointer == REG_CALIBRATION:
            self.calibration = value & 0xFFFE  # bit 0 does not exist

    def read(self, length: int) -> bytes:
        """An I2C read: the pointed register, MSB first, repeated to fill `length` bytes."""
        value = self.register(self.pointer)
        word = bytes((value >> 8, value & 0xFF))
        return (word * (length // 2 + 1))[:length]


class FakeSMBus:
    """Stands in for `smbus2.SMBus` with chips attached at 7-bit addresses."""

    def __init__(self) -> None:
        self.chips: dict[int, FakeINA219] = {}
        self.transactions = 0  #: i2c_rdwr and write_quick calls that reached a chip
        self.closed = False

    def attach(self, address: int, chip: FakeINA219 | None = None) -> FakeINA219:
        """Put `chip` (a fresh FakeINA219 if None) on the bus at `address`."""
        self.chips[address] = chip if chip is not None else FakeINA219()
        return self.chips[address]

    def detach(self, address: int) -> None:
        """Remove the chip at `address` (it stops acknowledging)."""
        del self.chips[address]

    def write_quick(self, i2c_addr: int, force: bool | None = None) -> None:
        """SMBus quick command: only checks for an acknowledge."""
        self._chip(i2c_addr)
        self.transactions += 1

    def i2c_rdwr(self, *i2c_msgs: i2c_msg) -> None:
        """A combined transaction: each message in turn, repeated start in between."""
        for msg in i2c_msgs:
            chip = self._chip(msg.addr)
            if msg.flags & I2C_M_RD:
                data = chip.read(msg.len)
                ctypes.memmove(msg.buf, data, msg.len)
            else:
                chip.write(bytes(msg))
        self.transactions += 1

    def close(self) -> None:
        self.closed = True

    def _chip(self, address: int) -> FakeINA219:
        if self.closed:
            raise OSError(errno.EBADF, os.strerror(errno.EBADF))
        try:
            return self.chips[address]
        except KeyError:
            raise OSError(errno.EREMOTEIO, os.strerror(errno.EREMOTEIO)) from None
