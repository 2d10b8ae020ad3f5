"""Conversions from raw device counts to physical units, shared by the hardware and simulated rigs."""

from __future__ import annotations

import math

AMT203_COUNTS_PER_REV = 4096  #: 12-bit absolute position


def amt203_counts_to_deg(counts: int, *, offset_deg: float = 0.0, direction: int = 1) -> float:
    """Encoder counts (0..4095) → joint angle in degrees, wrapped to (−180, 180].

    `direction` is +1 or −1 (the mounting sense); `offset_deg` is subtracted after
    the direction is applied, so the configured zero posture reads 0°.
    """
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    deg = direction * counts * 360.0 / AMT203_COUNTS_PER_REV - offset_deg
    wrapped = math.remainder(deg, 360.0)
    return 180.0 if wrapped == -180.0 else wrapped


def amt203_deg_to_counts(deg: float, *, offset_deg: float = 0.0, direction: int = 1) -> int:
    """Inverse of `amt203_counts_to_deg`, quantised to the nearest count (what the chip would report)."""
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    raw = direction * (deg + offset_deg) * AMT203_COUNTS_PER_REV / 360.0
    return int(round(raw)) % AMT203_COUNTS_PER_REV


def treadmill_mm_per_count(drum_diameter_mm: float, counts_per_rev: int) -> float:
    """Belt travel per counted step of the drum encoder, mm."""
    if drum_diameter_mm <= 0 or counts_per_rev <= 0:
        raise ValueError("drum diameter and counts per revolution must be positive")
    return math.pi * drum_diameter_mm / counts_per_rev
