"""Quadrature edges on two gpiozero mock pins, as the treadmill's AMT103 makes them.

The encoder's outputs pull low against the Pi's pull-ups. One full cycle is four
edges of the Gray sequence; gpiozero's RotaryEncoder counts one step per cycle.
"""

from __future__ import annotations

from typing import Any

#: Pin levels (A, B) around one cycle, in the order gpiozero's RotaryEncoder counts clockwise.
GRAY_CYCLE = ((1, 1), (0, 1), (0, 0), (1, 0))


class QuadratureSignal:
    """Drives the A and B input pins of a mock pin factory through the Gray sequence.

    The phase is read back from the pins before each move, so the signal stays in
    step with whatever the pins were left at.
    """

    def __init__(self, factory: Any, pin_a: int, pin_b: int) -> None:
        self.pin_a = factory.pin(pin_a)
        self.pin_b = factory.pin(pin_b)

    def step(self, cycles: int) -> None:
        """Move `cycles` full quadrature cycles: positive is clockwise (A leads B)."""
        self.edges(4 * cycles)

    def edges(self, n: int) -> None:
        """Move `n` single edges (quarter cycles), clockwise if positive."""
        direction = 1 if n > 0 else -1
        for _ in range(abs(n)):
            phase = GRAY_CYCLE.index((int(self.pin_a.state), int(self.pin_b.state)))
            a, b = GRAY_CYCLE[(phase + direction) % len(GRAY_CYCLE)]
            self._drive(self.pin_a, a)
            self._drive(self.pin_b, b)

    @staticmethod
    def _drive(pin: Any, level: int) -> None:
        if int(pin.state) == level:
            return
        if level:
            pin.drive_high()
        else:
            pin.drive_low()
