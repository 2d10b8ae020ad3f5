"""Protocol-level fakes of the rig's devices, shipped like gpiozero's pins/mock.py.

- `amt203.AMT203Slave`: the joint encoders' SPI bytes.
- `ina219.FakeSMBus` / `ina219.FakeINA219`: the power sensors' I2C registers.
- `quadrature.QuadratureSignal`: the treadmill encoder's edges on mock pins.
- `MockRigFactory`: a gpiozero mock pin factory to put them on; `mock_pin_factory()`
  installs a fresh one as gpiozero's default for the length of a test.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from gpiozero import Device
from gpiozero.exc import DeviceClosed
from gpiozero.pins.mock import MockFactory, MockPWMPin

from sim_bridge.devices.amt203 import AMT203Slave


class MockSPIHandle:
    """What `MockRigFactory.spi` returns: an open handle on an attached slave."""

    def __init__(self, slave: AMT203Slave) -> None:
        self.slave = slave
        self.closed = False

    def transfer(self, data: list[int]) -> list[int]:
        if self.closed:
            raise DeviceClosed("SPI interface is closed")
        return self.slave.transfer(list(data))

    def close(self) -> None:
        self.closed = True


class MockRigFactory(MockFactory):
    """gpiozero's MockFactory with PWM-capable pins (MockPWMPin) whose hardware SPI chip
    selects can carry byte-level slaves.

    `spi(port=p, device=d)` returns a handle on the slave attached there, so a driver
    opens it exactly as it opens the Pi's hardware SPI; any other request goes to
    MockFactory (bit-banged software SPI on mock pins, where nothing answers).
    """

    def __init__(self, revision: str | None = None) -> None:
        super().__init__(revision=revision, pin_class=MockPWMPin)
        self.spi_slaves: dict[tuple[int, int], AMT203Slave] = {}

    def attach_spi(self, port: int, device: int, slave: AMT203Slave) -> AMT203Slave:
        """Put `slave` on chip select `device` of SPI `port`."""
        self.spi_slaves[(port, device)] = slave
        return slave

    def spi(self, **spi_args: Any) -> Any:
        if set(spi_args) <= {"port", "device"}:
            key = (spi_args.get("port", 0), spi_args.get("device", 0))
            if key in self.spi_slaves:
                return MockSPIHandle(self.spi_slaves[key])
        return super().spi(**spi_args)


@contextmanager
def mock_pin_factory() -> Iterator[MockRigFactory]:
    """Install a fresh MockRigFactory as `Device.pin_factory`; afterwards close its pins,
    drop its reservations and put the previous factory back (gpiozero's state is global).
    Close the devices made on it before leaving the block.
    """
    previous = Device.pin_factory
    factory = MockRigFactory()
    Device.pin_factory = factory
    try:
        yield factory
    finally:
        factory.close()
        factory.reset()
        Device.pin_factory = previous
