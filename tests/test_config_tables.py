"""The one set of TOML-table rules (pi_controller/config_tables.py), as every reader applies
it: the daemon's [daemon], [run] and [safety] tables, the fake rig's and the simulated rig's
parameters, and a hardware rig's device table."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomlkit

from pi_controller.config import load_config
from pi_controller.errors import ConfigError
from pi_controller.hardware_config import parse_config
from pi_controller.rigs.fake import FakeRig
from sim_bridge.params import SimParams

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "rig.example.toml"


def read(reader: str, key: str, value: Any, tmp_path: Path) -> Any:
    """Give `key = value` to `reader` the way a config file would."""
    if reader in ("daemon", "run", "safety"):
        path = tmp_path / "daemon.toml"
        path.write_text(tomlkit.dumps({"rig": {"name": "fake"}, reader: {key: value}}))
        return load_config(path, {})
    if reader == "fake":
        return FakeRig.from_config({key: value})
    if reader == "sim":
        return SimParams.from_config({key: value})
    rig = tomllib.loads(EXAMPLE.read_text())["rig"]
    rig["encoders"]["hip"][key] = value
    return parse_config(rig)


@pytest.mark.parametrize("reader,key,value,message", [
    # a bool is never a number (the fake rig used to take true as 1.0)
    ("run", "rate_hz", True, "run.rate_hz: must be a number, got bool True"),
    ("fake", "gain_deg", True, "rig.gain_deg: must be a number, got bool True"),
    ("sim", "max_tension_n", False, "rig.max_tension_n: must be a number, got bool False"),
    ("hardware", "offset_deg", True, "rig.encoders.hip.offset_deg: must be a number, got bool"),
    # an integer field takes no float and no bool
    ("safety", "max_encoder_failures", 5.0, "safety.max_encoder_failures: must be an integer"),
    ("sim", "solver_iterations", 50.5, "rig.solver_iterations: must be an integer, got float"),
    ("daemon", "seed", True, "daemon.seed: must be an integer, got bool"),
    ("hardware", "max_polls", 2.0, "rig.encoders.hip.max_polls: must be an integer, got float"),
    # text is not a number, a number is not a bool, a pair is ordered
    ("fake", "noise_deg", "0.1", "rig.noise_deg: must be a number, got str '0.1'"),
    ("daemon", "insecure", 1, "daemon.insecure: must be true or false, got int 1"),
    ("daemon", "journal", 3, "daemon.journal: must be a path, got int 3"),
    ("safety", "hip_deg", [10, -10], "safety.hip_deg: must be [low, high] with low < high"),
    ("safety", "knee_deg", [True, 3], "safety.knee_deg: must be [low, high] with low < high"),
    # every float is finite
    ("run", "settle_s", math.inf, "run.settle_s: must be finite"),
    ("fake", "gain_deg", math.nan, "rig.gain_deg: must be finite"),
    ("sim", "belt_mass_kg", -math.inf, "rig.belt_mass_kg: must be finite"),
    # a key that is no field, whichever table
    ("daemon", "bnid", "tcp://127.0.0.1:5555", "daemon.bnid: unknown key (known: bind,"),
    ("run", "rate", 78, "run.rate: unknown key"),
    ("safety", "hip", [0, 1], "safety.hip: unknown key"),
    ("fake", "gain", 1.0, "rig.gain: unknown key"),
    ("sim", "timestep", 0.001, "rig.timestep: unknown key"),
    ("hardware", "offset", 0.0, "rig.encoders.hip.offset: unknown key"),
])
def test_every_reader_refuses_alike(reader: str, key: str, value: Any, message: str,
                                    tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="^" + re.escape(message)):
        read(reader, key, value, tmp_path)


def test_integers_are_taken_for_floats_and_stored_as_floats(tmp_path: Path) -> None:
    assert read("run", "rate_hz", 50, tmp_path).run.rate_hz == 50.0
    assert type(read("daemon", "retention_mb", 10, tmp_path).retention_mb) is float
    assert type(FakeRig.from_config({"gain_deg": 30})._params.gain_deg) is float
    assert type(SimParams.from_config({"max_tension_n": 12}).max_tension_n) is float
    assert read("safety", "hip_deg", [-90, 90], tmp_path).safety.hip_deg == (-90.0, 90.0)


def test_paths_come_from_strings(tmp_path: Path) -> None:
    assert read("daemon", "journal", "j", tmp_path).journal == Path("j")


def test_a_simulated_rig_built_directly_obeys_the_same_rules() -> None:
    with pytest.raises(ConfigError, match=r"^rig\.encoder_noise_deg: must be a number, got bool"):
        SimParams(encoder_noise_deg=True)  # type: ignore[arg-type]
