"""`g2p calibrate` and the daemon's `write_calibration`: the frame arithmetic, the direction
check, and the whole command against the simulated and the fake daemon."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomlkit

from host_learner.commands.calibrate import decide_directions
from host_learner.errors import LearnerError
from host_learner.local_daemon import KeySet, LocalDaemon
from pi_controller.calibration_store import plan_calibration, write_calibration
from pi_controller.config import load_config
from protocol.errors import ErrorCode, ProtocolError, RemoteError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "rig.example.toml"


def angle(raw_deg: float, direction: int, offset_deg: float) -> float:
    """The hardware rig's joint angle from an encoder reading (pi_controller/drivers/amt203)."""
    return direction * raw_deg - offset_deg


@pytest.mark.parametrize("flip", [False, True])
def test_the_zero_posture_reads_zero_and_limits_follow_into_the_new_frame(flip: bool) -> None:
    doc = tomlkit.parse(EXAMPLE.read_text())
    doc["rig"]["encoders"]["hip"]["offset_deg"] = 10.0
    doc["rig"]["encoders"]["knee"]["direction"] = -1
    raw = {"hip": 73.0, "knee": 200.0}  # what the encoders count at the zero posture
    old = {"hip": angle(raw["hip"], 1, 10.0), "knee": angle(raw["knee"], -1, 0.0)}
    written = plan_calibration(doc, {"zero_deg": old, "flip": {"hip": flip, "knee": False},
                                     "limits_deg": {"hip": [old["hip"] - 30, old["hip"] + 50],
                                                    "knee": [old["knee"] - 20, old["knee"] + 10]}})
    hip, knee = doc["rig"]["encoders"]["hip"], doc["rig"]["encoders"]["knee"]
    assert angle(raw["hip"], hip["direction"], hip["offset_deg"]) == pytest.approx(0.0)
    assert angle(raw["knee"], knee["direction"], knee["offset_deg"]) == pytest.approx(0.0)
    assert hip["direction"] == (-1 if flip else 1) and knee["direction"] == -1
    # 50° above the zero in the old frame is +50° (or −50° flipped) in the new one
    assert written["safety.hip_deg"] == ([-50.0, 30.0] if flip else [-30.0, 50.0])
    assert written["safety.knee_deg"] == [-20.0, 10.0]
    assert "# AMT203-V absolute encoders" in tomlkit.dumps(doc)  # comments kept


def test_write_calibration_backs_up_validates_and_refuses_bad_bodies(tmp_path: Path) -> None:
    config = tmp_path / "rig.toml"
    config.write_text(EXAMPLE.read_text())
    zero = {"hip": 1.5, "knee": -2.0}
    reply = write_calibration(config, {"zero_deg": zero, "limits_deg": {"hip": [-40, 60],
                                                                        "knee": [-90, 5]}})
    assert Path(reply["backup"]).read_text() == EXAMPLE.read_text()
    loaded = load_config(config, {})
    assert loaded.safety.hip_deg == (-41.5, 58.5) and loaded.safety.knee_deg == (-88.0, 7.0)
    assert loaded.rig["encoders"]["hip"]["offset_deg"] == 1.5
    before = config.read_text()
    for body, message in [({"zero_deg": {"hip": 1.0}}, "zero_deg must map exactly hip and knee"),
                          ({"zero_deg": {"hip": 1.0, "knee": float("nan")}}, "zero_deg.knee"),
                          ({"zero_deg": zero, "flip": {"hip": 1, "knee": False}}, "flip.hip"),
                          ({"zero_deg": zero, "limits_deg": {"hip": [5, 5], "knee": [0, 1]}},
                           "limits_deg.hip is empty")]:
        with pytest.raises(ProtocolError, match=message) as err:
            write_calibration(config, body)
        assert err.value.code == ErrorCode.BAD_MESSAGE
    assert config.read_text() == before and len(list(tmp_path.glob("rig.toml.bak-*"))) == 1
    with pytest.raises(ProtocolError) as err:
        write_calibration(None, {"zero_deg": zero})
    assert err.value.code == ErrorCode.NO_CONFIG


def test_bringup_measurements_go_into_the_calibration_table(tmp_path: Path) -> None:
    """`lag_ticks` and `range_deg` land in `[calibration]`, which the daemon loads and
    advertises; without `zero_deg` the encoders are left alone; bad values change nothing."""
    config = tmp_path / "rig.toml"
    config.write_text(EXAMPLE.read_text())
    before = load_config(config, {})
    reply = write_calibration(config, {"lag_ticks": 3, "range_deg": {"hip": [-40, 45],
                                                                     "knee": [-80, 8]}})
    assert reply["written"] == {"calibration.lag_ticks": 3, "calibration.hip_deg": [-40.0, 45.0],
                                "calibration.knee_deg": [-80.0, 8.0]}
    loaded = load_config(config, {})
    assert loaded.rig["encoders"] == before.rig["encoders"]
    assert loaded.calibration.to_wire(True) == {
        "config_file": True, "lag_ticks": 3,
        "joint_limits_deg": {"hip": [-40.0, 45.0], "knee": [-80.0, 8.0]}}
    text = config.read_text()
    for body, message in [({"lag_ticks": 21}, "lag_ticks must be an integer between 0 and 20"),
                          ({"lag_ticks": True}, "lag_ticks"),
                          ({"flip": {"hip": True, "knee": False}}, "flip needs zero_deg"),
                          ({"range_deg": {"hip": [1, 0], "knee": [0, 1]}}, "range_deg.hip is empty"),
                          ({}, "nothing to write")]:
        with pytest.raises(ProtocolError, match=message):
            write_calibration(config, body)
    assert config.read_text() == text
    (tmp_path / "bad.toml").write_text("[rig]\nname = 'fake'\n[calibration]\nhip_deg = [0.0, 1.0]\n")
    with pytest.raises(Exception, match="calibration: give both hip_deg and knee_deg"):
        load_config(tmp_path / "bad.toml", {})


def test_directions_flip_a_backwards_encoder_and_warn_about_one_motor() -> None:
    routed = [{"hip": -20.0, "knee": 30.0}, {"hip": 25.0, "knee": 1.0}, {"hip": -15.0, "knee": -12.0}]
    assert decide_directions(routed) == ({"hip": False, "knee": False}, [])
    backwards = [{"hip": -h["hip"], "knee": h["knee"]} for h in routed]
    assert decide_directions(backwards)[0] == {"hip": True, "knee": False}
    one_off = [routed[0], routed[1], {"hip": -15.0, "knee": 8.0}]
    flip, warnings = decide_directions(one_off)
    assert flip == {"hip": False, "knee": False}
    assert warnings == ["m2 moved the knee +8.0° where the routing says clockwise (−): check its "
                        "tendon, or the knee was at its stop"]
    with pytest.raises(LearnerError, match="no motor moved the hip"):
        decide_directions([{"hip": 0.5, "knee": 30.0}] * 3)


def g2p(daemon: LocalDaemon, *args: str) -> subprocess.CompletedProcess[str]:
    assert daemon.keys is not None
    return subprocess.run([sys.executable, "-m", "host_learner.cli", *args, "--pi", daemon.endpoint,
                           "--keys", str(daemon.keys.host_dir), "--pi-key",
                           str(daemon.keys.daemon_public)],
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)


@pytest.mark.slow
def test_calibrate_the_simulated_rig_writes_its_config(tmp_path: Path) -> None:
    config = tmp_path / "rig.toml"
    config.write_text('# the bench rig\n[rig]\nname = "sim"\n')
    keys = KeySet.create(tmp_path / "keys")
    with LocalDaemon.start(tmp_path / "d", keys, rig="sim", config=config) as daemon:
        out = g2p(daemon, "calibrate", "--yes", "--json")
        assert out.returncode == 0, out.stderr
        # at half tension the sweeps end before the joints' stops: said, nothing written
        half = g2p(daemon, "calibrate", "--yes", "--json", "--tension", "0.5", "--dry-run")
        assert half.returncode == 0, half.stderr
        assert any("no stop was reached" in w for w in json.loads(half.stdout)["warnings"])
        with daemon.client() as client:
            runs = [r["run_id"] for r in client.request("list_runs").body["runs"]]
    result = json.loads(out.stdout)
    assert result["flip"] == {"hip": False, "knee": False}  # the sim is routed as the paper's rig
    assert result["moved_deg"][0]["hip"] < -2 and result["moved_deg"][1]["hip"] > 2
    assert result["moved_deg"][0]["knee"] > 2
    for joint in ("hip", "knee"):
        low, high = result["limits_deg"][joint]
        assert low < result["zero_deg"][joint] < high
    assert len(runs) == 2 * (1 + 3 + 6) and all(r.startswith("calibrate-") for r in runs)
    assert result["warnings"] == []  # at the babble's maximum every end reached its stop
    text = config.read_text()
    assert text.startswith("# the bench rig\n")
    written = load_config(config, {})
    assert list(written.safety.hip_deg) == pytest.approx(result["limits_deg"]["hip"], abs=0.01)
    assert list(written.safety.knee_deg) == pytest.approx(result["limits_deg"]["knee"], abs=0.01)
    assert list(written.calibration.hip_deg) == pytest.approx(result["range_deg"]["hip"], abs=0.01)
    assert result["range_deg"]["hip"][0] - result["limits_deg"]["hip"][0] == pytest.approx(5.0)
    assert result["written"]["written"]["encoders"].startswith("not applicable: the sim rig")
    backup = Path(result["written"]["backup"])
    assert backup.read_text() == '# the bench rig\n[rig]\nname = "sim"\n'
    with (LocalDaemon.start(tmp_path / "d2", keys, rig="sim", config=config) as restarted,
          restarted.client() as client):
        assert client.request("hello").body["rig"] == "sim"  # the new config loads


@pytest.mark.slow
def test_calibrate_bad_input_is_one_line(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    with LocalDaemon.start(tmp_path / "d", keys, rig="fake") as daemon:  # no --config
        tension = g2p(daemon, "calibrate", "--yes", "--dry-run", "--tension", "0.1")
        assert tension.returncode == 1
        assert tension.stderr == ("g2p: error: --tension 0.1: must be above the idle tension 0.15 "
                                  "and at most 1.0\n")
        no_tty = g2p(daemon, "calibrate", "--dry-run")
        assert no_tty.stderr == ("g2p: error: hold the leg at its zero posture and confirm: run in a "
                                 "terminal, or pass --yes\n")
        no_config = g2p(daemon, "calibrate", "--yes")  # refused before anything moves
        assert no_config.returncode == 1
        assert no_config.stderr == ("g2p: error: the daemon was started without --config, so it has "
                                    "no file to keep a calibration in: restart it with --config FILE "
                                    "(its [rig] table naming the rig), or measure only with "
                                    "--dry-run\n")
        with daemon.client() as client:
            assert client.request("list_runs").body["runs"] == []
            client.request("estop", {"reason": "test"})
        stopped = g2p(daemon, "calibrate", "--yes", "--dry-run")
        assert stopped.stderr.startswith("g2p: error: the daemon's e-stop is latched")


@pytest.mark.slow
def test_write_calibration_is_refused_while_a_run_is_in_progress(tmp_path: Path) -> None:
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "fake"\n')
    keys = KeySet.create(tmp_path / "keys")
    with (LocalDaemon.start(tmp_path / "d", keys, rig="fake", clock="real", config=config) as daemon,
          daemon.client() as client):
        client.request("start_run", {"run_id": "long", "activations": np.full((390, 3), 0.2)})
        with pytest.raises(RemoteError) as err:
            client.request("write_calibration", {"zero_deg": {"hip": 0.0, "knee": 0.0}})
        assert err.value.code == "busy"
    assert config.read_text() == '[rig]\nname = "fake"\n'
