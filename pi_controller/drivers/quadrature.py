"""Treadmill belt position from the AMT103 quadrature encoder on the drum, via gpiozero.

gpiozero's `RotaryEncoder` counts one step per full quadrature cycle (so a
revolution is the AMT103's PPR setting) and clamps at ±16 steps unless
`max_steps=0`, which is what this driver uses. Its edge callbacks run in
Python, so keep the PPR low enough that edges are not missed at belt speed.
"""

from __future__ import annotations

from typing import Any

from gpiozero import RotaryEncoder
from gpiozero.exc import GPIOZeroError

from pi_controller.errors import DeviceError
from pi_controller.units import treadmill_mm_per_count


class TreadmillCounter:
    """Belt travel since the last `reset`, backward (propulsion) positive.

    `direction` is +1 if gpiozero's clockwise steps (A leading B) are backward
    belt motion, −1 if they are forward.
    """

    def __init__(
        self,
        pin_a: int,
        pin_b: int,
        *,
        ppr: int,
        drum_diameter_mm: float,
        direction: int = 1,
        pin_factory: Any = None,
        name: str = "treadmill",
    ) -> None:
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        self.name = name
        self.direction = direction
        self.mm_per_count = treadmill_mm_per_count(drum_diameter_mm, ppr)
        try:
            self._encoder: RotaryEncoder | None = RotaryEncoder(
                pin_a, pin_b, max_steps=0, pin_factory=pin_factory
            )
        except (GPIOZeroError, OSError) as exc:
            raise DeviceError(f"{name}: cannot open GPIO {pin_a}/{pin_b}: {exc}") from exc
        self._origin = 0

    @property
    def counts(self) -> int:
        """Quadrature cycles since the last reset, backward positive."""
        return self.direction * (self._open_encoder().steps - self._origin)

    @property
    def position_mm(self) -> float:
        """Belt travel since the last reset, mm, backward positive."""
        return self.counts * self.mm_per_count

    def reset(self) -> None:
        """Make the current belt position 0."""
        self._origin = self._open_encoder().steps

    def close(self) -> None:
        """Release both pins. Safe to call twice."""
        if self._encoder is not None:
            self._encoder.close()
            self._encoder = None

    def _open_encoder(self) -> RotaryEncoder:
        if self._encoder is None:
            raise DeviceError(f"{self.name}: counter is closed")
        return self._encoder
