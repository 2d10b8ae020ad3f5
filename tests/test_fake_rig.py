"""The fake rig: the contract suite, determinism and fault injection."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from pi_controller.errors import ConfigError, RunRefused, UnknownRigError
from pi_controller.rig import Rig
from pi_controller.rigs import create_rig
from protocol.columns import FLAG_HIP_INVALID, FLAG_OVERCURRENT, FLAG_POWER_INVALID
from tests.rig_contract import RATE_HZ, RigContract, babble, run_ticks


@pytest.fixture
def rig() -> Iterator[Rig]:
    rig = create_rig("fake", {}, seed=3)
    yield rig
    rig.close()


class TestFakeRigContract(RigContract):
    pass


def test_same_seed_same_samples() -> None:
    acts = babble(100, seed=7)
    a = run_ticks(create_rig("fake", seed=1), acts)
    b = run_ticks(create_rig("fake", seed=1), acts)
    c = run_ticks(create_rig("fake", seed=2), acts)
    assert a == b
    assert a != c


def test_cyclic_pattern_moves_the_belt_backward() -> None:
    t = np.arange(78 * 5) / RATE_HZ
    phase = 2 * np.pi * t
    acts = np.clip(
        np.stack([0.55 + 0.4 * np.sin(phase), 0.55 + 0.4 * np.cos(phase), 0.3 + 0.0 * t], 1),
        0.15, 1.0,
    )
    samples = run_ticks(create_rig("fake"), acts)
    assert samples[-1].treadmill_mm != pytest.approx(0.0, abs=1.0)


@pytest.mark.parametrize(
    ("fault", "flag"),
    [
        ({"kind": "encoder_timeout", "device": "hip"}, FLAG_HIP_INVALID),
        ({"kind": "power_missing", "device": "m2"}, FLAG_POWER_INVALID),
        ({"kind": "overcurrent", "device": "m0"}, FLAG_OVERCURRENT),
    ],
)
def test_injected_faults_flag_the_samples(fault: dict, flag: int) -> None:
    rig = create_rig("fake")
    acts = babble(20)
    rig.begin_run("f", acts, {"fault": {**fault, "from_tick": 5}}, RATE_HZ)
    flags = []
    for row in acts:
        flags.append(rig.read().flags)
        rig.drive(row)
    assert all(not f & flag for f in flags[:5])
    assert all(f & flag for f in flags[5:])


def test_stuck_encoder_repeats_its_value() -> None:
    rig = create_rig("fake")
    acts = np.tile([0.15, 1.0, 0.15], (30, 1))
    rig.begin_run("s", acts, {"fault": {"kind": "stuck", "device": "knee", "from_tick": 3}}, 78.0)
    knees = []
    for row in acts:
        knees.append(rig.read().knee_deg)
        rig.drive(row)
    assert len(set(knees[3:])) == 1


def test_bad_config_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"rig\.gain_degs"):
        create_rig("fake", {"gain_degs": 1.0})
    with pytest.raises(ConfigError, match=r"rig\.faults\[0\]\.device"):
        create_rig("fake", {"faults": [{"kind": "stuck", "device": "m0"}]})
    with pytest.raises(UnknownRigError, match="rig.name"):
        create_rig("warp-drive")


def test_bad_fault_option_is_refused() -> None:
    rig = create_rig("fake")
    with pytest.raises(RunRefused) as info:
        rig.begin_run("x", babble(3), {"fault": {"kind": "gremlins"}}, RATE_HZ)
    assert info.value.field == "fault"
