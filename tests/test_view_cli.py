"""`g2p view` and `--view`: bad input is one line and nothing is written; the server answers
on the loopback address only; an experiment with --view prints the page's URL."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from host_learner.session import Session
from host_learner.view.server import ViewServer
from host_learner.view.session_data import session_state
from tests.cli_runs import run_cli
from tests.daemon_proc import DaemonProcess, connection_args, g2p_argv

FIXTURES = Path(__file__).parent / "fixtures" / "sessions-v1"


@pytest.fixture
def taken_port() -> Iterator[int]:
    """A port on 127.0.0.1 that something else listens on."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


def tree(root: Path) -> list[tuple[str, int]]:
    """Every file and folder under `root`, with its size (0 for a folder)."""
    return sorted((str(p.relative_to(root)), p.stat().st_size if p.is_file() else 0)
                  for p in root.rglob("*"))


def one_error(result: object, message: str) -> None:
    assert result.returncode == 1, result  # type: ignore[attr-defined]
    assert result.stderr == f"g2p: error: {message}\n"  # type: ignore[attr-defined]


def test_a_port_in_use_is_one_line(taken_port: int) -> None:
    one_error(run_cli("g2p", ["view", FIXTURES / "treadmill", "--port", str(taken_port)]),
              f"--port {taken_port}: 127.0.0.1:{taken_port} is in use; choose another port, or "
              "leave --port out for a free one")


def test_a_path_that_is_not_a_session_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "plain").mkdir()
    before = tree(tmp_path)
    one_error(run_cli("g2p", ["view", tmp_path / "plain"]),
              f"{tmp_path / 'plain'} is not a session (it has no session.json)")
    one_error(run_cli("g2p", ["view", tmp_path / "absent"]),
              f"{tmp_path / 'absent'} is not a session folder")
    assert tree(tmp_path) == before


def test_a_session_without_runs_is_one_line(tmp_path: Path) -> None:
    root = tmp_path / "empty"
    Session.create(root, config={}, seed=1, hello={"rig": "sim"})
    before = tree(tmp_path)
    one_error(run_cli("g2p", ["view", root]), f"{root} has recorded no runs: nothing to view")
    assert tree(tmp_path) == before


def test_experiment_view_port_in_use_creates_no_session(daemon: DaemonProcess, tmp_path: Path,
                                                        taken_port: int) -> None:
    root = tmp_path / "babble-view"
    one_error(run_cli("g2p", ["babble", *connection_args(daemon), "--session", root, "--view",
                              "--view-port", str(taken_port)]),
              f"--port {taken_port}: 127.0.0.1:{taken_port} is in use; choose another port, or "
              "leave --port out for a free one")
    assert not root.exists()


def test_the_server_serves_the_page_and_the_session_on_loopback(tmp_path: Path) -> None:
    root = Path(shutil.copytree(FIXTURES / "treadmill", tmp_path / "treadmill"))
    server = ViewServer(0, None, root)
    server.start()
    try:
        assert server.url.startswith("http://127.0.0.1:")
        assert server.server_address[0] == "127.0.0.1"

        def get(path: str) -> bytes:
            with urllib.request.urlopen(server.url + path, timeout=10) as reply:
                return bytes(reply.read())

        assert b"<canvas id=\"leg\"" in get("")
        assert json.loads(get("config"))["live"] is False
        state = json.loads(get("session"))
        assert state == json.loads(json.dumps(session_state(root)))
        assert [r["run_id"] for r in state["runs"]][:3] == ["treadmill-babble", "treadmill-a001",
                                                            "treadmill-a002"]
        run = json.loads(get("run?id=treadmill-a002"))
        assert len(run["t_s"]) == len(run["des_hip_deg"]) == 160
        assert all(v is not None for v in run["des_knee_deg"])  # the attempt's cycle
        babble = json.loads(get("run?id=treadmill-babble"))
        assert set(babble["des_hip_deg"]) == {None}  # no desired angles: open loop, no features
        with pytest.raises(urllib.error.HTTPError, match="409"):
            get("run?id=nope")
        with pytest.raises(urllib.error.HTTPError, match="404"):
            get("events")  # no telemetry: a recorded session only
    finally:
        server.stop()


def test_a_folder_not_yet_a_session_waits(tmp_path: Path) -> None:
    assert session_state(tmp_path / "soon") == {"waiting": str(tmp_path / "soon")}


@pytest.mark.slow
def test_an_experiment_with_view_prints_the_page_and_serves_it(daemon: DaemonProcess,
                                                               tmp_path: Path) -> None:
    root = tmp_path / "babble-view"
    argv = g2p_argv("babble", *connection_args(daemon), "--session", str(root), "--babble-s", "8",
                    "--seed", "3", "--quiet", "--view", "--yes")
    with subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                          text=True) as proc:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        assert line.startswith("view: http://127.0.0.1:"), line
        with urllib.request.urlopen(line.split()[1] + "config", timeout=10) as reply:
            config = json.loads(reply.read())
        assert config["live"] is True and config["session"] is True
        assert proc.wait(timeout=120) == 0
    assert (root / "session.json").is_file()
