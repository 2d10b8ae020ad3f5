"""A byte-level AMT203-V SPI slave with gpiozero's SPI `transfer()` semantics.

Each `transfer([byte])` is one chip-select frame. Like the chip, the slave shifts
out the byte it prepared after the previous frame while it shifts in the new one,
so the reply to a command byte is stale and the answer arrives on the NOPs after.
`MockRigFactory.attach_spi` puts one on a hardware SPI chip select, so the driver
opens it with the same `pin_factory.spi(port=0, device=n)` call as on the Pi.
"""

from __future__ import annotations

from collections import deque

from pi_controller.units import AMT203_COUNTS_PER_REV, amt203_deg_to_counts

NOP = 0x00
RD_POS = 0x10
SET_ZERO_POINT = 0x70
IDLE = 0xA5  #: the chip's "nothing to say yet" reply
ZERO_SET_ACK = 0x80


class AMT203Slave:
    """The chip's answers to rd_pos, set_zero_point and NOPs.

    - `shaft_counts`: the mechanical shaft position, counts (0..4095); the chip reports
      it relative to the zero point in force.
    - `wait_polls`: how many NOPs after a command are answered 0xA5 before the answer.
    - `dead`: the chip is unplugged or unpowered: every byte reads 0x00, nothing echoes.
    - set_zero_point stores the current shaft position as the new zero, which takes
      effect only at the next `power_cycle()`, as on the chip.
    """

    def __init__(self, *, shaft_counts: int = 0, wait_polls: int = 1, dead: bool = False) -> None:
        self.shaft_counts = shaft_counts % AMT203_COUNTS_PER_REV
        self.wait_polls = wait_polls
        self.dead = dead
        self.frames = 0  #: chip-select frames seen
        self._zero_counts = 0
        self._pending_zero_counts: int | None = None
        self._replies: deque[int] = deque()

    @property
    def reported_counts(self) -> int:
        """The position the chip reports now, counts."""
        return (self.shaft_counts - self._zero_counts) % AMT203_COUNTS_PER_REV

    def set_position_counts(self, counts: int) -> None:
        """Turn the shaft so the chip reports `counts`."""
        self.shaft_counts = (counts + self._zero_counts) % AMT203_COUNTS_PER_REV

    def set_position_deg(self, deg: float, *, offset_deg: float = 0.0, direction: int = 1) -> None:
        """Turn the shaft so a driver with this offset and direction reads `deg` (quantised)."""
        self.set_position_counts(
            amt203_deg_to_counts(deg, offset_deg=offset_deg, direction=direction)
        )

    def power_cycle(self) -> None:
        """Switch the chip off and on: a stored zero point takes effect, pending replies go."""
        if self._pending_zero_counts is not None:
            self._zero_counts = self._pending_zero_counts
            self._pending_zero_counts = None
        self._replies.clear()

    def transfer(self, data: list[int]) -> list[int]:
        """One chip-select frame of one byte (the chip needs CS released between bytes)."""
        if len(data) != 1:
            raise ValueError(f"AMT203 needs chip select released after every byte, got {data!r}")
        self.frames += 1
        if self.dead:
            return [0x00]
        reply = self._replies.popleft() if self._replies else IDLE
        self._receive(data[0])
        return [reply]

    def _receive(self, byte: int) -> None:
        if byte == RD_POS:
            counts = self.reported_counts  # latched when the command arrives
            answer = [RD_POS, counts >> 8, counts & 0xFF]
        elif byte == SET_ZERO_POINT:
            self._pending_zero_counts = self.shaft_counts
            answer = [ZERO_SET_ACK]
        else:
            return  # a NOP (or an unknown byte) just clocks out what is queued
        self._replies = deque([IDLE] * self.wait_polls + answer)
