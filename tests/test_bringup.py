"""`g2p bringup` end to end on the simulated rig, a real daemon process over CURVE: the
devices read, the calibration is written, the daemon is restarted by the test while
bring-up waits for it, the babble, probes and lag scan run, the belt is driven the
expected way and the lag lands in the config that the next daemon advertises; refusals
are one line with nothing created."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import pytest

from host_learner.bringup import Probe, direction_verdict
from host_learner.local_daemon import KeySet, LocalDaemon
from pi_controller.config import load_config
from tests.daemon_proc import connection_args, g2p_argv

pytestmark = pytest.mark.timeout(600)


def test_the_directions_verdict() -> None:
    def probes(cos: float, sin: float) -> list[Probe]:
        return [Probe(f"p{i}", d, r) for i, (d, r) in enumerate(
            [("hip_cos", cos), ("hip_cos", cos + 1), ("hip_sin", sin), ("hip_sin", sin - 1)])]

    right = direction_verdict(probes(120, -80), "hip_cos")
    assert right["ok"] and right["best"] == "hip_cos" and "default direction is right" in right["verdict"]
    other = direction_verdict(probes(20, 180), "hip_cos")
    assert other["ok"] and "--cycle-direction hip_sin" in other["verdict"]
    backwards = direction_verdict(probes(-120, -80), "hip_cos")
    assert not backwards["ok"] and "belt encoder counts backwards" in backwards["verdict"]
    still = direction_verdict(probes(1, -1), "hip_cos")
    assert not still["ok"] and "no probe moved the belt" in still["verdict"]


@pytest.mark.slow
def test_bringup_on_the_simulated_rig(tmp_path: Path) -> None:
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "sim"\n')
    keys = KeySet.create(tmp_path / "keys")
    ready = tmp_path / "ready.json"
    daemon = LocalDaemon.start(tmp_path / "d1", keys, rig="sim", config=config, ready_file=ready)
    root = tmp_path / "bring"
    argv = g2p_argv("bringup", "--pi", f"@{ready}", "--keys", str(keys.host_dir), "--yes",
                    "--babble-s", "300", "--probes", "4", "--session", str(root), "--json",
                    "--restart-timeout-s", "120")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    err: list[str] = []
    asked = threading.Event()

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            err.append(line)
            if line.startswith("restart the daemon now"):
                asked.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    started = time.monotonic()
    try:
        while not asked.wait(1.0):
            assert proc.poll() is None and time.monotonic() < started + 240, "".join(err)
        daemon.stop()
        time.sleep(2.0)  # bring-up polls the old ready file meanwhile and is not fooled
        daemon = LocalDaemon.start(tmp_path / "d2", keys, rig="sim", config=config, ready_file=ready)
        assert proc.stdout is not None
        out = proc.stdout.read()  # (not communicate: the reader thread owns stderr)
        proc.wait(timeout=400)
        reader.join(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        daemon.stop()
    text = "".join(err)
    assert proc.returncode == 0, text
    for k, name in enumerate(("devices", "calibrate", "restart", "babble", "probes", "lag",
                              "directions", "write"), 1):
        assert f"[{k}/8] {name}:" in text
    results = json.loads(out)
    assert json.loads((root / "bringup.json").read_text()) == results
    directions = results["directions"]
    assert directions["ok"], directions
    assert directions["median_reward_mm"][directions["best"]] == max(
        directions["median_reward_mm"].values()) > 0
    lag = results["lag"]["lag_ticks"]
    assert 0 <= lag <= 5 and len(results["lag"]["fits"]) == 6
    assert sorted(p.name for p in (root / "probes").glob("*.csv")) == [
        f"bring-{d}-{k:03d}.csv" for d in ("hip_cos", "hip_sin") for k in range(4)]
    assert (root / "session.json").is_file()  # the babble, a session a treadmill run reuses
    loaded = load_config(config, {})
    assert loaded.calibration.lag_ticks == lag
    assert loaded.calibration.hip_deg == pytest.approx(results["calibrate"]["range_deg"]["hip"],
                                                       abs=0.01)
    with LocalDaemon.start(tmp_path / "d3", keys, rig="sim", config=config) as third:
        assert third.client().request("hello", {}).body["calibration"]["lag_ticks"] == lag


def test_bringup_refuses_a_daemon_without_config(tmp_path: Path) -> None:
    with LocalDaemon.start(tmp_path / "d", KeySet.create(tmp_path / "keys"), rig="sim") as daemon:
        out = subprocess.run(g2p_argv("bringup", *connection_args(daemon), "--yes", "--session",
                                      str(tmp_path / "b")), capture_output=True, text=True,
                             timeout=120)
        with daemon.client() as client:
            assert client.request("list_runs").body["runs"] == []
    assert out.returncode == 1 and len(out.stderr.strip().splitlines()) == 1
    assert "started without --config" in out.stderr and not (tmp_path / "b").exists()
