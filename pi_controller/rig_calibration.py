"""The `[calibration]` table: what bring-up measured about this rig, for the host's
experiments to use as their defaults (advertised in `hello`, docs/protocol.md §4.2).

The daemon itself does not act on these values: the soft limits it enforces are
`[safety]`'s. They are facts about the rig that every experiment would otherwise take
from the simulator: the ticks from an activation to the kinematics it causes (the
pairing lag of the inverse map's data) and the joint range the leg reaches under tension,
inside which the air experiments place their trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pi_controller.errors import ConfigError

#: The largest lag a config may hold, ticks (a quarter of a second at 78 Hz); bring-up's
#: scan goes to 5.
MAX_LAG_TICKS = 20


@dataclass(frozen=True)
class RigCalibration:
    """`[calibration]`: absent keys are unknown (hello says null, the host keeps its own
    defaults)."""

    lag_ticks: int | None = None
    """Ticks from an activation to the kinematics it causes (g2p bringup's lag scan)."""
    hip_deg: tuple[float, float] | None = None
    """Hip range the leg reached in calibration's sweeps, degrees (no margin)."""
    knee_deg: tuple[float, float] | None = None
    """Knee range the leg reached in calibration's sweeps, degrees (no margin)."""

    def check(self, where: str) -> None:
        if self.lag_ticks is not None and not 0 <= self.lag_ticks <= MAX_LAG_TICKS:
            raise ConfigError(f"{where}.lag_ticks: must be between 0 and {MAX_LAG_TICKS}, "
                              f"got {self.lag_ticks}")
        if (self.hip_deg is None) != (self.knee_deg is None):
            raise ConfigError(f"{where}: give both hip_deg and knee_deg, or neither")

    def to_wire(self, config_file: bool) -> dict[str, Any]:
        """The `calibration` map of `hello`."""
        limits = None if self.hip_deg is None or self.knee_deg is None else {
            "hip": list(self.hip_deg), "knee": list(self.knee_deg)}
        return {"config_file": config_file, "lag_ticks": self.lag_ticks,
                "joint_limits_deg": limits}
