"""`g2p-pi --rig sim --clock virtual` as a subprocess over CURVE: a full babble,
determinism across processes, run features, faults and bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host_learner.babble import babble_sequence
from host_learner.client import RigClient, RunFailed
from host_learner.local_daemon import KeySet, LocalDaemon
from protocol.columns import COLUMN_NAMES


def sim_client(daemon: LocalDaemon) -> RigClient:
    return RigClient(daemon.endpoint, daemon.keys.client_keys(), timeout_s=30)


@pytest.mark.slow
def test_five_minute_babble_is_complete_and_identical_across_processes(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    babble = babble_sequence(np.random.default_rng(11))
    logs = []
    for name in ("first", "second"):
        with LocalDaemon.start(tmp_path / name, keys, rig="sim", extra=["--seed", "3"]) as daemon, \
                sim_client(daemon) as client:
            result = client.run("babble-5min", babble, options={"scene": "air"})
            logs.append(result)
    for result in logs:
        assert result.state == "complete"
        assert len(result.columns["tick"]) == 23_400 == result.summary["rows"]
        np.testing.assert_array_equal(result.columns["tick"], np.arange(23_400))
    for name in COLUMN_NAMES:  # the virtual clock makes even the timestamps identical
        np.testing.assert_array_equal(logs[0].columns[name], logs[1].columns[name], err_msg=name)
    assert logs[0].summary["belt_travel_mm"] == 0.0  # air: the belt never moves
    hip, knee = logs[0].columns["hip_deg"], logs[0].columns["knee_deg"]
    assert np.ptp(hip) > 60 and np.ptp(knee) > 60  # babbling explores both joints


# Not slow (about 2 s): make test-fast starts a simulated MuJoCo daemon over CURVE here.
def test_features_faults_and_bad_options(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    config = tmp_path / "rates.toml"
    # noise off: runs under different run_ids (hence noise seeds) become comparable
    config.write_text("[run]\nmax_rate_hz = 1000.0\n[rig]\nencoder_noise_deg = 0.0\n")
    with LocalDaemon.start(tmp_path / "d", keys, rig="sim", config=config) as daemon, \
            sim_client(daemon) as client:
        hello = client.hello()
        assert set(hello["features"]) == {"scene", "continue_state", "perturbation", "fault",
                                          "noise_seed", "feedback"}
        assert hello["features"]["scene"]["choices"] == ["treadmill", "air"]
        assert hello["max_rate_hz"] == 500.0  # the rig's limit: 2 physics steps per tick
        acts = np.full((200, 3), 0.4)
        bad = [
            ({"scene": "moon"}, "bad_option", "scene"),
            ({"perturbation": {"tick": 500, "direction_deg": 0.0, "impulse_ns": 0.1}},
             "bad_option", "perturbation"),
            ({"perturbation": {"tick": 5, "direction_deg": 0.0, "impulse_ns": float("nan")}},
             "bad_option", "perturbation"),
            ({"warp": 9}, "unsupported_feature", "warp"),
            ({"noise_seed": -1}, "bad_option", "noise_seed"),
            ({"noise_seed": 2**63}, "bad_option", "noise_seed"),
            ({"noise_seed": 1.5}, "bad_option", "noise_seed"),
            ({"noise_seed": True}, "bad_option", "noise_seed"),
        ]
        for i, (options, code, field) in enumerate(bad):
            with pytest.raises(RunFailed) as info:
                client.start_run(f"bad-{i}", acts, options)
            assert info.value.code == code and field in str(info.value)
        with pytest.raises(RunFailed) as rate:
            client.start_run("bad-rate", acts, rate_hz=700.0)
        assert rate.value.code == "bad_rate" and "rate_hz" in str(rate.value)
        assert client.list_runs() == []  # nothing was run

        fault = {"kind": "encoder_timeout", "device": "hip", "from_tick": 50}
        faulted = client.run("fault-1", acts, options={"fault": fault})
        assert faulted.state == "faulted"
        assert faulted.summary["fault"]["code"] == "encoder_failure"
        kick = {"tick": 100, "direction_deg": 90.0, "impulse_ns": 0.2}
        plain = client.run("plain", acts, options={"scene": "air"})
        struck = client.run("struck", acts, options={"scene": "air", "perturbation": kick})
        for name in ("hip_deg", "knee_deg"):
            np.testing.assert_array_equal(plain.columns[name][:100], struck.columns[name][:100])
            assert not np.array_equal(plain.columns[name][100:], struck.columns[name][100:])


@pytest.mark.slow
def test_the_noise_follows_the_noise_seed_not_the_run_id(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    acts = np.full((60, 3), 0.4)
    with LocalDaemon.start(tmp_path / "d", keys, rig="sim") as daemon, sim_client(daemon) as client:
        one = client.run("session-a-a001", acts, options={"noise_seed": 12345})
        same = client.run("other-name-a001", acts, options={"noise_seed": 12345})
        other = client.run("session-a-a002", acts, options={"noise_seed": 12346})
        by_name = client.run("session-a-a003", acts)  # no noise_seed: the run_id's stream
        for name in ("hip_deg", "knee_deg", "power_m0_w"):
            np.testing.assert_array_equal(one.columns[name], same.columns[name])
            assert not np.array_equal(one.columns[name], other.columns[name])
            assert not np.array_equal(one.columns[name], by_name.columns[name])


@pytest.mark.slow
def test_invalid_model_parameter_stops_the_daemon_at_start(tmp_path: Path) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[rig]\nbelt_mass_kg = -1.0\n")
    keys = KeySet.create(tmp_path / "keys")
    out = subprocess.run(
        [sys.executable, "-m", "pi_controller.cli", "serve", "--rig", "sim", "--config",
         str(config), "--bind", "tcp://127.0.0.1:0", "--keys", str(keys.daemon_dir),
         "--journal", str(tmp_path / "j")],
        capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert "rig.belt_mass_kg" in out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("g2p-pi: error:")


@pytest.mark.slow
def test_an_option_given_with_its_default_is_the_same_run(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    acts = np.full((20, 3), 0.4)
    with LocalDaemon.start(tmp_path / "d", keys, rig="sim") as daemon, sim_client(daemon) as client:
        default_scene = client.hello()["features"]["scene"]["default"]
        first = client.run("defaults", acts)
        again = client.start_run("defaults", acts, {"scene": default_scene, "continue_state": False})
        assert again["state"] == first.state == "complete"  # the stored run, not a new one
        other = next(s for s in ("air", "treadmill") if s != default_scene)
        with pytest.raises(RunFailed) as info:
            client.start_run("defaults", acts, {"scene": other})
        assert info.value.code == "run_id_conflict" and "options" in str(info.value)


@pytest.mark.slow
def test_a_rig_param_reaches_the_simulated_rig_with_its_type(tmp_path: Path) -> None:
    # the host passes `--rig-param` as text; the daemon reads solver_iterations as an int
    # (it was sent as 100.0 when the host turned every value into a float) and a float
    # field keeps its float, whatever text the host gave
    from dataclasses import asdict

    from pi_controller.runs import config_hash
    from sim_bridge.params import SimParams

    keys = KeySet.create(tmp_path / "keys")
    params = {"solver_iterations": "100", "belt_friction_n": "1", "integrator": "RK4"}
    with LocalDaemon.start(tmp_path / "d", keys, rig="sim",
                           extra=LocalDaemon.rig_param_args(params)) as daemon, \
            sim_client(daemon) as client:
        hello = client.hello()
    expected = SimParams(solver_iterations=100, belt_friction_n=1.0, integrator="RK4")
    assert isinstance(expected.solver_iterations, int)
    import mujoco

    config = {"params": asdict(expected), "scene": "treadmill", "faults": [],
              "mujoco": mujoco.__version__}
    assert hello["rig_config_hash"] == config_hash(config)
    wrong = {**config, "params": {**asdict(expected), "solver_iterations": 100.0}}
    assert hello["rig_config_hash"] != config_hash(wrong)
