"""A session is a function of its seed, its settings and the code: the same command under
two folder names, against one simulated daemon, records the same decisions, rewards,
measurements and map weights, for every kind of experiment. (A sweep's run k against the
session of seed S + k: tests/test_sweep.py.)"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.session import Session

pytestmark = pytest.mark.slow

#: Fields that time or place a step rather than decide or measure it.
TIMINGS = {"ts", "run_s", "refine_s", "turnaround_s", "wall_s", "imported_from"}

#: kind → the command and its shortest settings.
COMMANDS: dict[str, list[str]] = {
    "babble": ["babble", "--babble-s", "6"],
    "treadmill": ["treadmill", "--babble-s", "6", "--threshold", "-1000", "--exploit", "1"],
    "air-single": ["air", "single", "--attempts", "2", "--cycles", "2", "--babble-s", "6"],
    "air-generalize": ["air", "generalize", "--train", "1", "--test", "2", "--cycles", "2",
                       "--babble-s", "6"],
    "coverage": ["air", "coverage", "--cycles", "2", "--babble-s", "6"],
    "track": ["track", "--repeats", "1", "--babble-s", "6"],
    "perturb": ["perturb", "--refinements", "1", "--runs", "2", "--cycles", "6", "--strike-cycle",
                "3", "--window", "4", "6", "--bootstrap", "100", "--babble-s", "6"],
}


def g2p(*args: str) -> list[str]:
    return [sys.executable, "-m", "host_learner.cli", *args]


def recorded(root: Path) -> tuple[list[Any], list[Any]]:
    """The session's events with the timings left out and its name taken out of every text,
    and its map versions' weights."""
    session = Session.open(root)

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items() if k not in TIMINGS}
        if isinstance(value, list):
            return [plain(v) for v in value]
        return value.replace(session.name, "<name>") if isinstance(value, str) else value

    events = [plain(e) for e in session.events()]
    maps = sorted(session.maps_dir.glob("map-*.pt"))
    weights = [[w.tolist() for w in (m.w1, m.w2)]
               for m in (session.load_map(int(p.stem.split("-")[1])) for p in maps)]
    return events, weights


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Any:
    root = tmp_path_factory.mktemp("sim")
    with LocalDaemon.start(root / "daemon", KeySet.create(root / "keys"), rig="sim") as running:
        yield running


@pytest.mark.parametrize("kind", sorted(COMMANDS))
def test_the_same_seed_under_two_names_records_the_same_session(daemon: LocalDaemon,
                                                                  tmp_path: Path, kind: str) -> None:
    assert daemon.keys is not None
    connection = ["--pi", daemon.endpoint, "--keys", str(daemon.keys.host_dir),
                  "--pi-key", str(daemon.keys.daemon_public)]
    # names of their own: on one daemon a run_id names one run, whichever session asks
    folders = (tmp_path / f"{kind}-first", tmp_path / f"{kind}-a-second-name")
    for folder in folders:
        out = subprocess.run(g2p(*COMMANDS[kind], *connection, "--seed", "5", "--session",
                                 str(folder), "--quiet"), capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr
    (events_a, maps_a), (events_b, maps_b) = (recorded(f) for f in folders)
    assert Session.open(folders[0]).kind == kind
    assert any(e["kind"] in ("babble_run", "air_run") for e in events_a)
    assert maps_a and maps_a == maps_b
    assert events_a == events_b
