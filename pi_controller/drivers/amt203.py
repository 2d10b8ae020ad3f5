"""AMT203-V absolute encoder (12 bits, 4096 counts/rev) over SPI mode 0.

The chip needs chip select released between bytes, so every byte is its own
`transfer([byte])` frame with at least `byte_gap_s` between frames. On the Pi the
transport is the pin factory's `spi(port=0, device=n)` (gpiozero's default is
mode 0 at 500 kHz, which is what the chip wants); tests pass
`sim_bridge.devices.amt203.AMT203Slave`, which speaks the same bytes.

rd_pos: send 0x10, then NOPs (0x00) while the chip answers 0xA5, until it echoes
0x10; two more NOPs return the MSB (low nibble) and the LSB.
set_zero_point: send 0x70, then NOPs until it answers 0x80; the new zero is
used only after the encoder's power is cycled.
"""

from __future__ import annotations

import time
from typing import Protocol

from pi_controller.errors import DeviceError, EncoderTimeout
from pi_controller.units import amt203_counts_to_deg

NOP = 0x00
RD_POS = 0x10
SET_ZERO_POINT = 0x70
ZERO_SET_ACK = 0x80


class SPITransport(Protocol):
    """The part of gpiozero's SPI interface the driver uses."""

    def transfer(self, data: list[int]) -> list[int]: ...

    def close(self) -> None: ...


class AMT203:
    """One AMT203 on its own chip select; reads counts and joint angles in degrees."""

    def __init__(
        self,
        spi: SPITransport,
        *,
        offset_deg: float = 0.0,
        direction: int = 1,
        max_polls: int = 20,
        byte_gap_s: float = 20e-6,
        name: str = "amt203",
    ) -> None:
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        if max_polls < 1:
            raise ValueError(f"max_polls must be at least 1, got {max_polls}")
        self.name = name
        self.offset_deg = offset_deg
        self.direction = direction
        self.max_polls = max_polls
        self._spi: SPITransport | None = spi
        self._gap_ns = round(byte_gap_s * 1e9)
        self._last_byte_ns = 0

    def read_counts(self) -> int:
        """The 12-bit position, 0..4095; raises EncoderTimeout if the chip never echoes."""
        self._command(RD_POS, RD_POS)
        msb = self._exchange(NOP)
        lsb = self._exchange(NOP)
        return (msb & 0x0F) << 8 | lsb

    def read_deg(self) -> float:
        """The joint angle, degrees in (−180, 180], after direction and offset."""
        return amt203_counts_to_deg(
            self.read_counts(), offset_deg=self.offset_deg, direction=self.direction
        )

    def set_zero_point(self) -> None:
        """Make the current position the chip's zero (stored in its EEPROM).

        The chip keeps reporting against its old zero until its power is cycled.
        """
        self._command(SET_ZERO_POINT, ZERO_SET_ACK)

    def close(self) -> None:
        """Release the SPI interface. Safe to call twice."""
        if self._spi is not None:
            self._spi.close()
            self._spi = None

    def _command(self, command: int, done: int) -> None:
        """Send `command`, then poll with NOPs until the chip answers `done`."""
        self._exchange(command)  # the reply to the command byte itself is stale
        reply = 0  # max_polls ≥ 1, so at least one poll replaces it
        for _ in range(self.max_polls):
            reply = self._exchange(NOP)
            if reply == done:
                return
        raise EncoderTimeout(
            f"{self.name}: AMT203 did not answer command 0x{command:02X} with 0x{done:02X} "
            f"within {self.max_polls} polls (last reply 0x{reply:02X})"
        )

    def _exchange(self, byte: int) -> int:
        """One byte in its own chip-select frame, at least the inter-byte gap after the last."""
        if self._spi is None:
            raise DeviceError(f"{self.name}: encoder is closed")
        ready_ns = self._last_byte_ns + self._gap_ns
        while time.perf_counter_ns() < ready_ns:
            pass  # ~20 µs: shorter than any sleep the kernel can give
        reply = self._spi.transfer([byte])
        self._last_byte_ns = time.perf_counter_ns()
        if len(reply) != 1:
            raise DeviceError(f"{self.name}: SPI returned {len(reply)} bytes for 1")
        return reply[0]
