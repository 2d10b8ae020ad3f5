"""Electrical power of the three tendon motors: a DC motor behind a current-mode driver.

The driver holds the winding current that gives the commanded tension (the
paper's babbling steps "the current to each motor"), so the mechanics see a
tension source and the supply sees

    I = τ / k_t = T · r_spool / k_t                          (winding current, A)
    ω = v_shorten / r_spool                                   (motor speed, rad/s)
    P = I² R + k_t · I · ω                                    (electrical power, W)

— winding (copper) loss plus the mechanical power delivered through the back-EMF.
When a tendon is pulled out against its motor (ω < 0) the motor generates; the
driver does not return that energy to the supply (the INA219 sits on the supply
side of a non-regenerating driver), so P is clamped at 0. The driver's own losses,
the no-load current and supply-voltage saturation (the back-EMF stays below 2 V at
the leg's speeds against a 24 V supply) are not modelled. Parameters come from
`SimParams` (motor_resistance_ohm, motor_torque_constant_nm_per_a, spool_radius_m,
max_tension_n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.params import SimParams


@dataclass(frozen=True)
class MotorModel:
    """Supply power of a motor from its tension history and tendon travel over an interval."""

    resistance_ohm: float
    """Winding terminal resistance, Ω."""
    torque_constant_nm_per_a: float
    """Torque constant k_t, N·m/A (= back-EMF constant, V·s/rad)."""
    spool_radius_m: float
    """Spool radius, m."""
    max_tension_n: float
    """Tension at activation 1, N."""

    @classmethod
    def from_params(cls, params: SimParams) -> MotorModel:
        return cls(
            resistance_ohm=params.motor_resistance_ohm,
            torque_constant_nm_per_a=params.motor_torque_constant_nm_per_a,
            spool_radius_m=params.spool_radius_m,
            max_tension_n=params.max_tension_n,
        )

    def current_a(self, activation: np.ndarray) -> np.ndarray:
        """Winding current, A, for a developed activation (tension / max tension)."""
        return activation * (self.max_tension_n * self.spool_radius_m / self.torque_constant_nm_per_a)

    def mean_power_w(
        self,
        act_start: np.ndarray,
        act_end: np.ndarray,
        shortening_m: np.ndarray,
        interval_s: float,
    ) -> np.ndarray:
        """Mean supply power over an interval, W, one value per motor (clamped at 0).

        `act_start`, `act_end`: developed activation at the interval's ends (the current
        is taken to vary linearly between them, so the mean of I² is (I₀² + I₀I₁ + I₁²)/3);
        `shortening_m`: tendon length lost over the interval (reeled in), m;
        `interval_s`: the interval's duration, s.
        """
        i0 = self.current_a(act_start)
        i1 = self.current_a(act_end)
        mean_i_sq = (i0 * i0 + i0 * i1 + i1 * i1) / 3.0
        mean_i = (i0 + i1) / 2.0
        omega = shortening_m / (self.spool_radius_m * interval_s)
        power = self.resistance_ohm * mean_i_sq + self.torque_constant_nm_per_a * mean_i * omega
        return np.maximum(power, 0.0)
