"""Why the simulated rig's babble lies near its joint limits less often than the paper's
(docs/sim.md, "Babbling coverage against the paper"): the hip's tendons are weak against
gravity, and stronger tendons push the share towards the paper's 84.3 %."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from host_learner.air.config import SIM_JOINT_LIMITS_DEG
from host_learner.air.metrics import near_limit_mask
from host_learner.babble import babble_sequence
from host_learner.seeds import BABBLE_KEY, generator
from sim_bridge.params import SimParams
from sim_bridge.sim_rig import SimRig
from tests.rig_contract import run_ticks

# Each test simulates 300 s of babbling in the air (23,400 ticks of MuJoCo, about 5 s): the
# two longest tests there were in `make test-fast`.
pytestmark = pytest.mark.slow


def babble_near_limits(params: SimParams, seed: int = 1) -> tuple[float, float, float]:
    """Shares of a 300 s air babble near any limit, near the hip's and near the knee's."""
    rig = SimRig(params, seed=0)
    rig.idle(0.15)
    samples = run_ticks(rig, babble_sequence(generator(seed, BABBLE_KEY)), "cov", {"scene": "air"})
    angles = np.array([[s.hip_deg, s.knee_deg] for s in samples])
    near = near_limit_mask(angles, np.array(SIM_JOINT_LIMITS_DEG))
    return float(near.any(axis=1).mean()), float(near[:, 0].mean()), float(near[:, 1].mean())


def test_the_defaults_leave_the_hip_inside_its_range() -> None:
    assert SimParams().hip_min_deg == SIM_JOINT_LIMITS_DEG[0][0]
    share, hip, knee = babble_near_limits(SimParams())
    assert 0.5 < share < 0.7 and hip < 0.12 and knee > 0.45


def test_twice_the_tension_pushes_the_hip_to_its_limits() -> None:
    share, hip, _ = babble_near_limits(replace(SimParams(), max_tension_n=20.0))
    assert share > 0.75 and hip > 0.25
