"""The host stops what it started: a real `g2p` process, interrupted mid-run, aborts the run
on the real daemon (CURVE on) and prints the command that resumes; an interrupted or crashed
babble is retried; `g2p abort`, `estop` and `clear-estop`."""

from __future__ import annotations

import json
import shlex
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.session import Session
from tests.test_treadmill_e2e import g2p, rig_args

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

BABBLE = ["--babble-s", "6", "--seed", "3", "--quiet", "--yes"]  # --yes: the fake rig has no scenes


def wait_for_run(daemon: LocalDaemon, run_id: str, rows: int = 20, timeout_s: float = 60) -> None:
    client = daemon.client()
    deadline = time.monotonic() + timeout_s
    while True:
        status = client.request("status").body
        if status["current_run"] == run_id and \
                client.request("status", {"run_id": run_id}).body["rows"] >= rows:
            return
        assert time.monotonic() < deadline, f"run {run_id} never got going: {status}"
        time.sleep(0.05)


def events(session_dir: Path) -> list[dict]:
    return Session.open(session_dir).events()


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_command_aborts_its_run_and_says_how_to_resume(
        tmp_path: Path, sig: int, code: int) -> None:
    keys = KeySet.create(tmp_path / "k")
    session_dir = tmp_path / "s1"
    with LocalDaemon.start(tmp_path / "d", keys, rig="fake", clock="real") as daemon:
        host = subprocess.Popen(g2p("babble", *rig_args(daemon), "--session", str(session_dir),
                                    *BABBLE), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        wait_for_run(daemon, "s1-babble")
        host.send_signal(sig)
        _, err = host.communicate(timeout=20)
        stopped_at = time.monotonic()
        assert host.returncode == code, err
        assert "aborted run s1-babble" in err
        resume = err.strip().splitlines()[-1]
        assert resume.startswith(f"g2p: stopped by {signal.Signals(sig).name}; continue with: g2p babble")
        command = shlex.split(resume.split("continue with: ", 1)[1])
        assert command[-4:] == ["--session", str(session_dir), "--resume", "--yes"]
        client = daemon.client()
        run = client.request("status", {"run_id": "s1-babble"}).body
        assert run["state"] == "aborted" and run["rows"] < 6 * 78
        assert client.request("status").body["outputs"] == "idle"
        assert time.monotonic() - stopped_at < 2.0
        assert [e["kind"] for e in events(session_dir)] == ["interrupted"]

        resumed = subprocess.run(g2p(*command[1:]), capture_output=True, text=True, timeout=120)
        assert resumed.returncode == 0, resumed.stderr
    kinds = [(e["kind"], e.get("run_id")) for e in events(session_dir)]
    # the interrupted run was re-sent, found aborted and replaced without counting as a fault
    assert kinds == [("interrupted", "s1-babble"), ("babble_run", "s1-babble-r1"),
                     ("babble_map", None)]


def test_a_babble_lost_with_its_daemon_is_retried_on_resume(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "k")
    journal = tmp_path / "journal"
    session_dir = tmp_path / "s2"
    first = LocalDaemon.start(tmp_path / "d1", keys, rig="fake", clock="real", journal=journal)
    try:
        host = subprocess.Popen(g2p("babble", *rig_args(first), "--session", str(session_dir),
                                    *BABBLE), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_run(first, "s2-babble")
        host.kill()  # the host dies without a word, then the daemon with the run in flight
        host.wait()
        first.proc.kill()
        first.proc.wait()
    finally:
        first.stop()
    with LocalDaemon.start(tmp_path / "d2", keys, rig="fake", clock="real", journal=journal) as second:
        resumed = subprocess.run(g2p("babble", *rig_args(second), "--session", str(session_dir),
                                     "--resume", "--yes"), capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    assert ("babble: run s2-babble ended incomplete: daemon_crash: the daemon stopped during "
            "the run") in resumed.stderr
    assert "None" not in resumed.stderr
    found = events(session_dir)
    fault = next(e for e in found if e["kind"] == "fault")
    assert (fault["attempt"], fault["run_id"], fault["state"]) == (0, "s2-babble", "incomplete")
    assert next(e for e in found if e["kind"] == "babble_run")["run_id"] == "s2-babble-r1"


def run_json(*args: str) -> dict:
    out = subprocess.run(g2p(*args, "--json"), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_abort_estop_and_clear_estop_commands(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "k")
    with LocalDaemon.start(tmp_path / "d", keys, rig="fake", clock="real") as daemon:
        rig = rig_args(daemon)
        assert run_json("abort", *rig) == {"aborted": None}
        client = daemon.client()
        client.request("start_run", {"run_id": "r1", "activations": np.full((78 * 30, 3), 0.5)})
        reply = run_json("abort", *rig)
        assert reply["aborted"] == "r1"
        named = subprocess.run(g2p("abort", *rig, "r1"), capture_output=True, text=True, timeout=60)
        lines = named.stderr.strip().splitlines()
        assert named.returncode == 1 and len(lines) == 1 and "not_running" in lines[0]
        client.request("start_run", {"run_id": "r2", "activations": np.full((78 * 30, 3), 0.5)})
        latched = run_json("estop", *rig, "--reason", "cable loose")
        assert latched == {"estopped": True, "reason": "cable loose", "aborted_run": "r2"}
        status = client.request("status").body
        assert status["state"] == "estopped" and status["estop_reason"] == "cable loose"
        plain = subprocess.run(g2p("clear-estop", *rig), capture_output=True, text=True, timeout=60)
        assert plain.returncode == 0 and "was: cable loose" in plain.stdout
        assert run_json("clear-estop", *rig) == {"estopped": False, "was": None}
        assert client.request("status").body["state"] == "idle"
