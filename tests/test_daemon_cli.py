"""Daemon and host command lines as subprocesses: idle timeout, safe-off, monitor, status."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from host_learner.local_daemon import KeySet, LocalDaemon

pytestmark = pytest.mark.slow


def test_outputs_go_off_after_the_idle_timeout(tmp_path: Path) -> None:
    config = tmp_path / "idle.toml"
    config.write_text("[run]\nidle_timeout_s = 0.5\n")
    with LocalDaemon.start(tmp_path, KeySet.create(tmp_path / "k"), rig="fake",
                           config=config) as daemon:
        client = daemon.client()
        client.request("start_run", {"run_id": "i1", "activations": np.full((10, 3), 0.5)})
        deadline = time.monotonic() + 10
        while client.request("status", {"run_id": "i1"}).body["state"] == "running":
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert client.request("status").body["outputs"] == "idle"
        time.sleep(1.0)
        assert client.request("status").body["outputs"] == "off"
        assert any(e.get("event") == "outputs" and e.get("state") == "off"
                   for e in daemon.log_events())


def test_safe_off_sets_every_output_off() -> None:
    out = subprocess.run([sys.executable, "-m", "pi_controller.cli", "safe-off", "--rig", "fake"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "every output set off" in out.stdout


def test_safe_off_with_a_bad_config_is_one_clear_line(tmp_path: Path) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[rig]\nname = 'warp'\n")
    out = subprocess.run([sys.executable, "-m", "pi_controller.cli", "safe-off", "--config",
                          str(config)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert out.stderr.strip() == ("g2p-pi: error: rig.name: unknown rig 'warp' "
                                  "(known: fake, hardware, replay, sim)")


def test_status_and_monitor_commands(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "k")
    with LocalDaemon.start(tmp_path, keys, rig="fake", clock="real") as daemon:
        rig = ["--pi", daemon.endpoint, "--keys", str(keys.host_dir),
               "--pi-key", str(keys.daemon_public)]
        monitor = subprocess.Popen([sys.executable, "-m", "host_learner.cli", "monitor", *rig,
                                    "--duration", "12", "--lines"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # A late subscriber misses messages: start the run only once the monitor has shown
        # its first status line, a second after it subscribed (not after a fixed sleep,
        # which a loaded machine outruns).
        assert monitor.stdout is not None
        shown = [monitor.stdout.readline() for _ in range(2)]
        assert shown[0].startswith("telemetry from"), shown
        assert shown[1].strip(), shown
        client = daemon.client()
        client.request("start_run", {"run_id": "m1", "activations": np.full((156, 3), 0.5)})
        out, err = monitor.communicate(timeout=40)
        assert monitor.returncode == 0, err
        lines = [line for line in out.splitlines() if line.startswith("run m1")]
        assert len(lines) > 10
        assert "hip" in lines[0] and "belt" in lines[0] and "late" in lines[0]
        assert "complete" in lines[-1]
        status = subprocess.run([sys.executable, "-m", "host_learner.cli", "status", *rig],
                                capture_output=True, text=True, timeout=60)
        assert status.returncode == 0, status.stderr
        assert "rig fake" in status.stdout and "m1" in status.stdout


def test_monitor_json_is_one_object_per_line(tmp_path: Path) -> None:
    """`g2p monitor --json`: every stdout line is a JSON object, telemetry with its `missed`
    count or `{"status": …}` between runs; the banner goes to stderr."""
    keys = KeySet.create(tmp_path / "k")
    with LocalDaemon.start(tmp_path, keys, rig="fake", clock="real") as daemon:
        rig = ["--pi", daemon.endpoint, "--keys", str(keys.host_dir),
               "--pi-key", str(keys.daemon_public)]
        monitor = subprocess.Popen([sys.executable, "-m", "host_learner.cli", "monitor", *rig,
                                    "--duration-s", "12", "--json"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert monitor.stdout is not None
        first = json.loads(monitor.stdout.readline())  # the idle status, once subscribed
        assert first["status"]["state"] == "idle", first
        daemon.client().request("start_run", {"run_id": "j1", "activations": np.full((156, 3), 0.5)})
        out, err = monitor.communicate(timeout=40)
    assert monitor.returncode == 0, err
    assert err.startswith("telemetry from")
    objects = [json.loads(line) for line in out.splitlines()]
    samples = [o for o in objects if o.get("run_id") == "j1" and "hip_deg" in o]
    assert len(samples) > 10
    assert all(isinstance(o["hip_deg"], float) and len(o["power_w"]) == 3 for o in samples)
    assert all(o["missed"] >= 0 for o in samples)
    assert samples[-1]["tick"] > samples[0]["tick"]


@pytest.mark.parametrize("command", [["safe-off"], ["serve", "--journal", "j"], ["--journal", "j"]],
                         ids=["safe-off", "serve", "default-command"])
@pytest.mark.parametrize("config", [False, True], ids=["no-config", "config-without-rig"])
def test_no_rig_named_is_refused_not_a_silent_fake(tmp_path: Path, command: list[str],
                                                   config: bool) -> None:
    extra = []
    if config:
        (tmp_path / "rig.toml").write_text("[safety]\nmax_power_w = 20.0\n")
        extra = ["--config", str(tmp_path / "rig.toml")]
    out = subprocess.run([sys.executable, "-m", "pi_controller.cli", *command, *extra],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("g2p-pi: error: no rig named"), out.stderr
    assert "--config" in lines[0] and "--rig" in lines[0]
    assert not (tmp_path / "j").exists()  # nothing created


def test_status_and_monitor_notice_a_frozen_daemon(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "k")
    with LocalDaemon.start(tmp_path, keys, rig="fake", clock="real") as daemon:
        rig = ["--pi", daemon.endpoint, "--keys", str(keys.host_dir),
               "--pi-key", str(keys.daemon_public)]
        monitor = subprocess.Popen([sys.executable, "-m", "host_learner.cli", "monitor", *rig, "--lines"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            time.sleep(3.0)  # connected, and between runs: it shows the daemon idle
            daemon.signal(signal.SIGSTOP)
            frozen_at = time.monotonic()
            status = subprocess.run([sys.executable, "-m", "host_learner.cli", "status", *rig],
                                    capture_output=True, text=True, timeout=60)
            assert status.returncode == 1
            assert "does not answer the handshake" in status.stderr
            assert len(status.stderr.strip().splitlines()) == 1
            out, err = monitor.communicate(timeout=30)
            noticed = time.monotonic() - frozen_at
        finally:
            daemon.signal(signal.SIGCONT)
            if monitor.poll() is None:
                monitor.kill()
        assert monitor.returncode == 1 and "stopped answering" in err and noticed < 8.0
        assert "idle: no run; outputs off" in out
