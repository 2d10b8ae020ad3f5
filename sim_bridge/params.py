"""Every parameter of the simulated rig, in one frozen dataclass.

The MuJoCo model (`sim_bridge.model`), the DC-motor power model
(`sim_bridge.motor_model`) and the sensors of the `sim` rig read their numbers
from here and nowhere else, so calibrating the simulation against the learner's
reward scale is a parameter change. Any field may be overridden from the daemon's
`[rig]` table; an invalid value raises `ConfigError` naming `rig.<field>`.

Conventions: SI units unless the name says otherwise (`_deg`, `_mm`); the world
x axis runs along the belt, +x backward (the direction the foot pushes the belt
during stance, i.e. propulsion), z up; the leg moves in the x–z plane and its
hinges turn about +y, so a positive angle is anticlockwise in the paper's side
view (Fig. 3, belt propelled to the left).
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from pi_controller.config_tables import checked_value, field_values
from pi_controller.errors import ConfigError
from pi_controller.units import treadmill_mm_per_count

INTEGRATORS = ("Euler", "implicit", "implicitfast", "RK4")
CONES = ("pyramidal", "elliptic")


@dataclass(frozen=True)
class SimParams:
    """Physical, electrical and sensor parameters of the simulated leg and treadmill."""

    # -- solver (frozen explicitly: the treadmill reward is sensitive to it) ----------------
    timestep_s: float = 0.001
    """Physics step, s. A tick of the 78 Hz loop spans 12 or 13 of these."""
    integrator: str = "implicitfast"
    """MuJoCo integrator; implicitfast treats joint and belt damping implicitly."""
    cone: str = "pyramidal"
    """MuJoCo friction cone."""
    solver_iterations: int = 50
    """Maximum Newton iterations of the constraint solver per step."""
    solver_tolerance: float = 1e-8
    """Constraint solver tolerance (dimensionless)."""

    # -- links (3D-printed PLA, Fig. 3) -----------------------------------------------------
    thigh_length_m: float = 0.20
    """Hip axis to knee axis, m."""
    shank_length_m: float = 0.20
    """Knee axis to ankle axis, m."""
    link_radius_m: float = 0.010
    """Radius of the thigh and shank capsules (collision and inertia), m."""
    thigh_mass_kg: float = 0.06
    """Thigh mass including the knee encoder and shaft collars, kg."""
    shank_mass_kg: float = 0.04
    """Shank mass, kg."""
    foot_mass_kg: float = 0.01
    """Foot pad mass, kg."""
    foot_length_m: float = 0.06
    """Length of the foot pad (heel to toe, centred under the ankle), m."""
    foot_radius_m: float = 0.008
    """Radius of the foot pad capsule (rubber and sandpaper), m."""
    foot_drop_m: float = 0.012
    """Ankle axis to the foot pad's centre line, m."""

    # -- joints --------------------------------------------------------------------------
    hip_min_deg: float = -60.0
    """Hip lower limit (clockwise, foot backward), degrees from the thigh hanging straight down."""
    hip_max_deg: float = 60.0
    """Hip upper limit (anticlockwise, foot forward), degrees."""
    knee_min_deg: float = -110.0
    """Knee lower limit (flexed, shank turned clockwise), degrees from a straight leg."""
    knee_max_deg: float = 10.0
    """Knee upper limit (slight hyperextension), degrees."""
    hip_damping_nms: float = 0.010
    """Viscous damping of the hip bearing and tendon channels, N·m·s/rad."""
    knee_damping_nms: float = 0.005
    """Viscous damping of the knee, N·m·s/rad."""
    hip_friction_nm: float = 0.003
    """Dry friction torque of the hip, N·m."""
    knee_friction_nm: float = 0.002
    """Dry friction torque of the knee, N·m."""
    limit_timeconst_s: float = 0.004
    """Joint-limit constraint time constant (stiff stops), s; at least 2 physics steps."""
    limit_dampratio: float = 1.0
    """Joint-limit constraint damping ratio (1 = critically damped)."""

    # -- passive foot (a rubber band gives it light dorsiflexion) ------------------------
    ankle_min_deg: float = -30.0
    """Ankle lower limit (plantarflexion), degrees from the pad square to the shank."""
    ankle_max_deg: float = 30.0
    """Ankle upper limit (dorsiflexion, toe up), degrees."""
    ankle_rest_deg: float = 10.0
    """Rest angle of the ankle spring (light dorsiflexion), degrees."""
    ankle_stiffness_nm_per_rad: float = 0.2
    """Ankle spring stiffness, N·m/rad."""
    ankle_damping_nms: float = 0.001
    """Ankle damping, N·m·s/rad."""

    # -- tendon routing: moment-arm magnitudes; the signs are the paper's (Fig. 3d) -------
    m0_hip_arm_m: float = 0.014
    """M0 moment arm at the hip (turns it clockwise), m."""
    m0_knee_arm_m: float = 0.012
    """M0 moment arm at the knee (turns it anticlockwise), m."""
    m1_hip_arm_m: float = 0.024
    """M1 moment arm at the hip (turns it anticlockwise; M1 does not cross the knee), m."""
    m2_hip_arm_m: float = 0.014
    """M2 moment arm at the hip (turns it clockwise), m."""
    m2_knee_arm_m: float = 0.012
    """M2 moment arm at the knee (turns it clockwise), m."""

    # -- motors and drivers (Faulhaber 2342 S 024 CR class, current-mode driver) ---------
    max_tension_n: float = 10.0
    """Tendon tension at activation 1, N (tension = activation · this)."""
    activation_time_constant_s: float = 0.015
    """First-order lag from commanded to developed tension (driver current loop, tendon take-up), s."""
    spool_radius_m: float = 0.004
    """Radius of the spool (shaft collar) the tendon winds on, m."""
    motor_resistance_ohm: float = 7.1
    """Winding terminal resistance, Ω."""
    motor_torque_constant_nm_per_a: float = 0.0262
    """Torque constant k_t (equal to the back-EMF constant in V·s/rad), N·m/A."""
    motor_rotor_inertia_kgm2: float = 5.8e-7
    """Rotor inertia, kg·m²; enters the tendon as armature J/r_spool²."""
    pwm_duty_min: float = 0.0
    """PWM duty written for activation 0 (driver dead band), fraction."""
    pwm_duty_max: float = 1.0
    """PWM duty written for activation 1, fraction."""

    # -- treadmill and contact -------------------------------------------------------------
    hip_height_m: float = 0.40
    """Hip axis above the belt's top surface in the `treadmill` scene, m."""
    air_raise_m: float = 0.25
    """How far the carriage is raised in the `air` scene, m (the foot can then never reach)."""
    belt_half_length_m: float = 20.0
    """Half-length of the belt box, m (the box slides; it must stay under the foot)."""
    belt_half_thickness_m: float = 0.025
    """Half-thickness of the belt box, m (thick, so the foot cannot tunnel through)."""
    belt_mass_kg: float = 0.5
    """Effective moving mass of belt and rollers along the belt, kg."""
    belt_damping_ns_per_m: float = 2.0
    """Viscous drag of the belt, N·s/m (0.2 N at 0.1 m/s: greased roller bearings; a light
    unpowered belt's resistance is mostly its dry friction, below). Calibrated with the
    friction against the learner's reward scale (docs/calibration.md): the drag sets how far
    a strong stroke drives the belt (8 N·s/m before the calibration)."""
    belt_friction_n: float = 0.55
    """Dry friction of the belt and roller bearings, N (≈ 0.11 × the belt's weight; 0.8
    before the calibration). It decides whether a cycle moves the belt at all: the leg's
    backward push at the foot is about 1 N at most. Calibrated with the drag
    (docs/calibration.md): with the babble-only map of an air babble, a median of 5 % of
    200 random attempts over six babble seeds cross the 64 mm threshold (0.5–29 %; seed
    5, the demo's, 9.5 %), the best of them 101–337 mm; all 16 whole sessions of its
    table crossed, at a median attempt of 8.5, and ended at 67–271 mm."""
    contact_friction: float = 1.0
    """Sliding friction coefficient of foot and shank on the belt (sandpaper on both)."""
    contact_timeconst_s: float = 0.005
    """Contact constraint time constant, s; at least 2 physics steps."""
    contact_dampratio: float = 1.0
    """Contact constraint damping ratio."""
    solimp_dmin: float = 0.9
    """Impedance of contacts and joint limits at zero violation (MuJoCo solimp[0])."""
    solimp_dmax: float = 0.95
    """Impedance of contacts and joint limits at full width (MuJoCo solimp[1])."""
    solimp_width_m: float = 0.001
    """Violation over which the impedance rises from dmin to dmax, m or rad (solimp[2])."""
    drum_diameter_mm: float = 30.0
    """Diameter of the belt roller carrying the treadmill encoder, mm."""
    drum_counts_per_rev: int = 96
    """Counted steps per roller revolution (AMT103 at a low PPR setting, one per quadrature cycle)."""

    # -- start posture (the keyframe every run starts from unless it continues) -----------
    start_hip_deg: float = 0.0
    """Hip angle of the start posture, degrees."""
    start_knee_deg: float = -35.0
    """Knee angle of the start posture, degrees (flexed so the foot clears the belt)."""
    start_activation: float = 0.15
    """Activation every motor holds in the start posture and through a run's first tick
    (the paper's minimum tension), fraction."""

    # -- sensors and perturbations ---------------------------------------------------------
    encoder_noise_deg: float = 0.05
    """Standard deviation of the angle noise added before 12-bit quantisation, degrees."""
    power_noise_w: float = 0.01
    """Standard deviation of the INA219 power reading noise, W."""
    max_impulse_ns: float = 1.0
    """Largest perturbation impulse a run may ask for, N·s."""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(SimParams)
        for f in fields(self):  # also when constructed directly, not only from a table
            checked_value(getattr(self, f.name), hints[f.name], f"rig.{f.name}")
        self._check_choices()
        self._check_signs()
        self._check_ranges()

    def _check_choices(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"rig.integrator: must be one of {list(INTEGRATORS)}")
        if self.cone not in CONES:
            raise ConfigError(f"rig.cone: must be one of {list(CONES)}")

    def _check_signs(self) -> None:
        positive = (
            "timestep_s", "solver_iterations", "solver_tolerance", "thigh_length_m",
            "shank_length_m", "link_radius_m", "thigh_mass_kg", "shank_mass_kg",
            "foot_mass_kg", "foot_length_m", "foot_radius_m", "limit_timeconst_s",
            "limit_dampratio", "m0_hip_arm_m", "m0_knee_arm_m", "m1_hip_arm_m",
            "m2_hip_arm_m", "m2_knee_arm_m", "max_tension_n", "activation_time_constant_s",
            "spool_radius_m", "motor_resistance_ohm", "motor_torque_constant_nm_per_a",
            "hip_height_m", "air_raise_m", "belt_half_length_m", "belt_half_thickness_m",
            "belt_mass_kg", "contact_friction", "contact_timeconst_s", "contact_dampratio",
            "solimp_width_m", "drum_diameter_mm", "drum_counts_per_rev",
            "max_impulse_ns",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"rig.{name}: must be positive, got {getattr(self, name)!r}")
        non_negative = (
            "foot_drop_m", "hip_damping_nms", "knee_damping_nms", "hip_friction_nm",
            "knee_friction_nm", "ankle_stiffness_nm_per_rad", "ankle_damping_nms",
            "motor_rotor_inertia_kgm2", "belt_damping_ns_per_m", "belt_friction_n",
            "encoder_noise_deg", "power_noise_w", "pwm_duty_min",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ConfigError(f"rig.{name}: must not be negative, got {getattr(self, name)!r}")

    def _check_ranges(self) -> None:
        for joint in ("hip", "knee", "ankle"):
            low, high = getattr(self, f"{joint}_min_deg"), getattr(self, f"{joint}_max_deg")
            if not -180.0 < low < high < 180.0:
                raise ConfigError(
                    f"rig.{joint}_max_deg: the {joint} range must satisfy "
                    f"-180 < min < max < 180 degrees, got {low}..{high}"
                )
        for name, joint in (("start_hip_deg", "hip"), ("start_knee_deg", "knee"),
                            ("ankle_rest_deg", "ankle")):
            low, high = getattr(self, f"{joint}_min_deg"), getattr(self, f"{joint}_max_deg")
            if not low <= getattr(self, name) <= high:
                raise ConfigError(f"rig.{name}: must lie within the {joint} range {low}..{high}")
        if not 0.0 <= self.start_activation <= 1.0:
            raise ConfigError("rig.start_activation: must lie within 0..1")
        if not self.pwm_duty_min < self.pwm_duty_max <= 1.0:
            raise ConfigError("rig.pwm_duty_max: must satisfy pwm_duty_min < pwm_duty_max <= 1")
        for name in ("limit_timeconst_s", "contact_timeconst_s", "activation_time_constant_s"):
            if getattr(self, name) < 2 * self.timestep_s:
                raise ConfigError(
                    f"rig.{name}: must be at least two physics steps ({2 * self.timestep_s} s)"
                )
        if not 0 < self.solimp_dmin <= self.solimp_dmax < 1:
            raise ConfigError(
                "rig.solimp_dmax: must satisfy 0 < solimp_dmin <= dmax < 1"
            )
        if self.foot_radius_m >= self.foot_length_m / 2:
            raise ConfigError("rig.foot_radius_m: must be less than half the foot length")
        if self.reach_m <= self.hip_height_m:
            raise ConfigError(
                f"rig.hip_height_m: the foot can never reach the belt "
                f"(reach {self.reach_m:.3f} m <= hip height {self.hip_height_m} m)"
            )
        if self.hip_height_m + self.air_raise_m <= self.reach_m:
            raise ConfigError(
                f"rig.air_raise_m: the foot could touch the belt in the air scene "
                f"(reach {self.reach_m:.3f} m >= {self.hip_height_m + self.air_raise_m:.3f} m)"
            )

    @property
    def reach_m(self) -> float:
        """Farthest any point of the leg can get from the hip axis, m."""
        pad = math.hypot(self.foot_drop_m + self.foot_radius_m,
                         self.foot_length_m / 2 + self.foot_radius_m)
        return self.thigh_length_m + self.shank_length_m + pad

    @property
    def treadmill_mm_per_count(self) -> float:
        """Belt travel per counted step of the drum encoder, mm (the hardware's formula)."""
        return treadmill_mm_per_count(self.drum_diameter_mm, self.drum_counts_per_rev)

    @classmethod
    def from_config(cls, overrides: Mapping[str, Any]) -> SimParams:
        """Defaults with `overrides` applied; an unknown key is a ConfigError naming it."""
        return cls(**field_values(cls, overrides, "rig"))
