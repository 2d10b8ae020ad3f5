"""The operator stands in for what a rig cannot do (host_learner/operator.py): on a rig
without scenes a run in a new scene asks for the carriage to be moved (once per change);
a run struck by hand is counted down to with a bell; nobody to ask is refused before
anything is made. Unit tests, then `g2p babble` against the fake rig (which has no
scenes), a real daemon process over CURVE, under a pty and without one."""

from __future__ import annotations

import io
import os
import pty
import select
import subprocess
import time
from pathlib import Path

import pytest

from host_learner.errors import LearnerError
from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.operator import BELL, COUNTDOWN_S, Operator
from tests.daemon_proc import connection_args, g2p_argv

pytestmark = pytest.mark.timeout(240)


def test_a_rig_without_scenes_asks_once_per_change_of_scene() -> None:
    asked: list[str] = []
    operator = Operator({}, yes=False, out=io.StringIO(), ask=lambda q: asked.append(q) or "")
    for scene in ("air", "air", "treadmill", "treadmill", "air", None):
        operator.place(scene)
    assert len(asked) == 3
    assert "raise the carriage" in asked[0] and "lower the carriage" in asked[1]
    assert "raise the carriage" in asked[2]


def test_a_rig_with_scenes_asks_nothing_and_yes_says_what_it_skips() -> None:
    operator = Operator({"scene": {}}, yes=False, ask=lambda q: pytest.fail(q))
    operator.place("air")
    out = io.StringIO()
    Operator({}, yes=True, out=out, ask=lambda q: pytest.fail(q)).place("treadmill")
    assert out.getvalue() == ("scene treadmill: lower the carriage so that the foot rests on the "
                              "belt (--yes: not asked)\n")


def test_a_strike_by_hand_is_counted_down_to_a_bell() -> None:
    out, slept = io.StringIO(), []
    Operator({}, yes=True, out=out, sleep=slept.append).strike("run s-p01", (1.23, 1.54))
    lines = out.getvalue().splitlines()
    assert lines[0] == "run s-p01: strike the limb by hand 1.23–1.54 s after the bell"
    assert lines[1:-1] == [f"  {n}…" for n in range(COUNTDOWN_S, 0, -1)]
    assert lines[-1].endswith(BELL) and slept == [1.0] * COUNTDOWN_S


def test_nobody_to_ask_is_refused_up_front() -> None:
    with pytest.raises(LearnerError, match="has no scenes.*run in a terminal, or pass --yes"):
        Operator.for_rig({"rig": "hardware", "features": {}}, yes=False)  # stdin: not a tty
    assert Operator.for_rig({"features": {}}, yes=True).yes


@pytest.fixture(scope="module")
def fake_daemon(tmp_path_factory: pytest.TempPathFactory) -> LocalDaemon:
    root = tmp_path_factory.mktemp("operator")
    with LocalDaemon.start(root / "d", KeySet.create(root / "keys"), rig="fake") as daemon:
        yield daemon


BABBLE = ["babble", "--babble-s", "3", "--seed", "1", "--quiet"]


def test_babble_on_a_rig_without_scenes(fake_daemon: LocalDaemon, tmp_path: Path) -> None:
    """No terminal, no --yes: one line, no session. With --yes: runs, and says what it did not
    ask."""
    session = tmp_path / "s"
    refused = subprocess.run(g2p_argv(*BABBLE, "--session", str(session),
                                      *connection_args(fake_daemon)),
                             capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=120)
    assert refused.returncode == 1 and len(refused.stderr.strip().splitlines()) == 1
    assert "the fake rig has no scenes" in refused.stderr and not session.exists()
    done = subprocess.run(g2p_argv(*BABBLE, "--session", str(session), "--yes",
                                   *connection_args(fake_daemon)),
                          capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "scene air: raise the carriage so that the foot hangs clear of the belt" in done.stderr


def test_babble_in_a_terminal_waits_for_the_operator(fake_daemon: LocalDaemon, tmp_path: Path) -> None:
    """Under a pty the question is asked and nothing runs until Enter."""
    session = tmp_path / "t"
    leader, follower = pty.openpty()
    proc = subprocess.Popen(g2p_argv(*BABBLE, "--session", str(session),
                                     *connection_args(fake_daemon)),
                            stdin=follower, stdout=follower, stderr=follower)
    os.close(follower)
    seen = b""
    try:
        deadline = time.monotonic() + 90
        while b"press Enter" not in seen and time.monotonic() < deadline:
            if select.select([leader], [], [], 1.0)[0]:
                seen += os.read(leader, 4096)
        assert b"raise the carriage" in seen, seen
        time.sleep(1.0)
        with fake_daemon.client() as client:  # asked, and waiting: nothing has run
            assert "t-babble" not in [r["run_id"] for r in client.request("list_runs").body["runs"]]
        os.write(leader, b"\n")
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(leader)
    assert (session / "session.json").exists()


@pytest.mark.slow
def test_perturb_on_a_rig_that_cannot_strike_counts_down_each_struck_run(tmp_path: Path) -> None:
    """The fake rig has no perturbation option: each struck run (and only those) is preceded
    by its window, a countdown and the bell; the experiment still ends with its summary.
    (Its sensor noise raised from 0.05° to 0.5°: with the default, the 12-bit encoder reads
    the fake plant's cycles alike to the count, and the return map needs them to vary.)"""
    with LocalDaemon.start(tmp_path / "d", KeySet.create(tmp_path / "keys"), rig="fake",
                           extra=LocalDaemon.rig_param_args({"noise_deg": "0.5"})) as daemon:
        out = perturb_by_hand(daemon, tmp_path)
    assert out.returncode == 0, out.stderr
    cues = [line for line in out.stderr.splitlines() if "strike the limb by hand" in line
            and line.startswith("run ")]
    assert [c.split(":")[0] for c in cues] == ["run k-p01", "run k-p02"]
    assert out.stderr.count(BELL) == 2


def perturb_by_hand(daemon: LocalDaemon, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(g2p_argv(
        "air", "perturb", *connection_args(daemon), "--session", str(tmp_path / "k"),
        "--seed", "3", "--babble-s", "20", "--refinements", "1", "--runs", "2", "--cycles", "8",
        "--strike-cycle", "4", "--window", "6", "8", "--bootstrap", "100", "--yes", "--quiet"),
        capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=200)
