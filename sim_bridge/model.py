"""The MuJoCo model of the paper's rig, generated as MJCF text from `SimParams`.

A carriage fixed to the world holds the hip hinge; the thigh carries the knee
hinge, the shank a passive spring-loaded foot pad. Three pull-only motors drive
the joints through fixed (joint-space) tendons: each tendon stays on a pulley at
every joint it crosses, so its moment arm there is the pulley radius with the
sign of the paper's routing (Fig. 3d). Under the leg a thick, long box on a
slide joint along x is the treadmill belt; the foot drives it by contact
friction against the belt's damping and dry friction.

Two scenes share one structure (same bodies, joints, state size): `treadmill`
puts the hip `hip_height_m` above the belt, `air` raises the carriage by
`air_raise_m` so that nothing can touch the belt.

Sign conventions. Hinges turn about +y: a positive angle is anticlockwise in the
paper's side view (+x, backward, to the left). MuJoCo applies an actuator's force
along its tendon's length, and a positive force lengthens it; a motor pulls, so
its force is −tension (gain −max_tension_n, forcerange [−max_tension_n, 0]) and
the tendon coefficient at a joint is the negated moment arm. The joint torque is
then moment_arm · tension, anticlockwise positive (checked numerically in
tests/test_sim_physics.py).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from pi_controller.errors import ConfigError
from protocol.columns import MOTORS
from sim_bridge.params import SimParams

SCENES: tuple[str, ...] = ("treadmill", "air")
JOINTS: tuple[str, ...] = ("hip", "knee")

#: Direction of each motor's torque at each joint (+1 anticlockwise, −1 clockwise, 0 not
#: crossed); rows hip, knee; columns M0, M1, M2. M1: hip anticlockwise only. M0: hip
#: clockwise, knee anticlockwise. M2: both clockwise.
ROUTING_SIGNS = np.array([[-1.0, 1.0, -1.0], [1.0, 0.0, -1.0]])

GRAVITY_M_S2 = 9.81
BELT_HALF_WIDTH_M = 0.05
START_KEY = "start"


def moment_arms_m(params: SimParams) -> np.ndarray:
    """Signed moment arms, m (joint torque per unit tendon tension, anticlockwise positive).

    Shape (2, 3): rows hip, knee; columns M0, M1, M2.
    """
    magnitudes = np.array([
        [params.m0_hip_arm_m, params.m1_hip_arm_m, params.m2_hip_arm_m],
        [params.m0_knee_arm_m, 0.0, params.m2_knee_arm_m],
    ])
    return ROUTING_SIGNS * magnitudes


def hip_height_in(params: SimParams, scene: str) -> float:
    """Height of the hip axis above the belt's top surface in `scene`, m."""
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; scenes are {list(SCENES)}")
    return params.hip_height_m + (params.air_raise_m if scene == "air" else 0.0)


def mjcf(params: SimParams, scene: str) -> str:
    """The MJCF text of the rig in `scene` ("treadmill" or "air")."""
    p = params
    hip_z = hip_height_in(p, scene)
    arms = moment_arms_m(p)
    armature = p.motor_rotor_inertia_kgm2 / p.spool_radius_m**2
    contact = (
        f'condim="3" friction="{p.contact_friction} 0.005 0.0001" '
        f'solref="{p.contact_timeconst_s} {p.contact_dampratio}" '
        f'solimp="{p.solimp_dmin} {p.solimp_dmax} {p.solimp_width_m} 0.5 2"'
    )
    pad_half = p.foot_length_m / 2 - p.foot_radius_m
    hold = p.start_activation

    def rad(deg: float) -> float:
        return math.radians(deg)

    def tendon(m: int) -> str:
        coefs = "".join(
            f'<joint joint="{joint}" coef="{-float(arms[j, m])!r}"/>'
            for j, joint in enumerate(JOINTS) if arms[j, m] != 0.0
        )
        return f'<fixed name="{MOTORS[m]}" armature="{armature!r}">{coefs}</fixed>'

    def actuator(m: int) -> str:
        f_max = p.max_tension_n
        return (
            f'<general name="{MOTORS[m]}" tendon="{MOTORS[m]}" dyntype="filterexact" '
            f'dynprm="{p.activation_time_constant_s}" gaintype="fixed" gainprm="{-f_max}" '
            f'biastype="none" ctrllimited="true" ctrlrange="0 1" '
            f'forcelimited="true" forcerange="{-f_max} 0"/>'
        )

    limit = (
        f'limited="true" solreflimit="{p.limit_timeconst_s} {p.limit_dampratio}" '
        f'solimplimit="{p.solimp_dmin} {p.solimp_dmax} {p.solimp_width_m} 0.5 2"'
    )
    return f"""<mujoco model="g2p_leg_{scene}">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="{p.timestep_s}" integrator="{p.integrator}" cone="{p.cone}"
          solver="Newton" iterations="{p.solver_iterations}" tolerance="{p.solver_tolerance}"
          gravity="0 0 {-GRAVITY_M_S2}"/>
  <worldbody>
    <body name="carriage" pos="0 0 {hip_z}">
      <geom name="carriage" type="box" size="0.05 0.03 0.03" pos="0 -0.04 0.03"
            contype="0" conaffinity="0"/>
      <body name="thigh">
        <joint name="hip" type="hinge" axis="0 1 0" range="{rad(p.hip_min_deg)} {rad(p.hip_max_deg)}"
               damping="{p.hip_damping_nms}" frictionloss="{p.hip_friction_nm}" {limit}/>
        <geom name="thigh" type="capsule" fromto="0 0 0 0 0 {-p.thigh_length_m}"
              size="{p.link_radius_m}" mass="{p.thigh_mass_kg}" contype="0" conaffinity="0"/>
        <body name="shank" pos="0 0 {-p.thigh_length_m}">
          <joint name="knee" type="hinge" axis="0 1 0"
                 range="{rad(p.knee_min_deg)} {rad(p.knee_max_deg)}"
                 damping="{p.knee_damping_nms}" frictionloss="{p.knee_friction_nm}" {limit}/>
          <geom name="shank" type="capsule" fromto="0 0 0 0 0 {-p.shank_length_m}"
                size="{p.link_radius_m}" mass="{p.shank_mass_kg}" contype="1" conaffinity="0"
                {contact}/>
          <body name="foot" pos="0 0 {-p.shank_length_m}">
            <joint name="ankle" type="hinge" axis="0 1 0"
                   range="{rad(p.ankle_min_deg)} {rad(p.ankle_max_deg)}"
                   stiffness="{p.ankle_stiffness_nm_per_rad}" springref="{rad(p.ankle_rest_deg)}"
                   damping="{p.ankle_damping_nms}" {limit}/>
            <geom name="foot" type="capsule" size="{p.foot_radius_m}"
                  fromto="{-pad_half} 0 {-p.foot_drop_m} {pad_half} 0 {-p.foot_drop_m}"
                  mass="{p.foot_mass_kg}" contype="1" conaffinity="0" {contact}/>
          </body>
        </body>
      </body>
    </body>
    <body name="belt" pos="0 0 {-p.belt_half_thickness_m}">
      <joint name="belt" type="slide" axis="1 0 0" damping="{p.belt_damping_ns_per_m}"
             frictionloss="{p.belt_friction_n}"/>
      <geom name="belt" type="box" mass="{p.belt_mass_kg}" contype="0" conaffinity="1"
            size="{p.belt_half_length_m} {BELT_HALF_WIDTH_M} {p.belt_half_thickness_m}" {contact}/>
    </body>
  </worldbody>
  <tendon>
    {tendon(0)}
    {tendon(1)}
    {tendon(2)}
  </tendon>
  <actuator>
    {actuator(0)}
    {actuator(1)}
    {actuator(2)}
  </actuator>
  <keyframe>
    <key name="{START_KEY}"
         qpos="{rad(p.start_hip_deg)} {rad(p.start_knee_deg)} {rad(p.ankle_rest_deg)} 0"
         act="{hold} {hold} {hold}" ctrl="{hold} {hold} {hold}"/>
  </keyframe>
</mujoco>
"""


def build_model(params: SimParams, scene: str) -> mujoco.MjModel:
    """Compile the rig in `scene` and check that its start posture clears the belt.

    Raises ConfigError naming the start posture if the leg touches the belt in the
    start keyframe (a run must not begin in contact).
    """
    model = mujoco.MjModel.from_xml_string(mjcf(params, scene))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, start_key(model))
    mujoco.mj_forward(model, data)
    if data.ncon:
        raise ConfigError(
            f"rig.start_knee_deg: the start posture (hip {params.start_hip_deg}°, knee "
            f"{params.start_knee_deg}°) puts the leg on the belt in the {scene} scene"
        )
    return model


def start_key(model: mujoco.MjModel) -> int:
    """Index of the start keyframe."""
    return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, START_KEY))
