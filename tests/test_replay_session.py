"""A treadmill session run against the replay rig of a recorded session's journal makes
the recorded session's decisions, attempt for attempt."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.session import Session

pytestmark = pytest.mark.slow

SETTINGS = ["--babble-s", "20", "--seed", "7", "--threshold", "-1000", "--exploit", "2", "--quiet"]
#: What an attempt decided and what the rig answered: identical in a faithful replay.
DECISIONS = ("attempt", "phase", "features", "reward_mm", "mean_power_w", "best_reward_mm", "sigma",
             "controller_map_version", "map_version", "refine_epochs", "val_mse", "search", "data")


def treadmill(daemon: LocalDaemon, session: Path) -> None:
    keys = daemon.keys
    assert keys is not None
    out = subprocess.run([sys.executable, "-m", "host_learner.cli", "treadmill", "--pi", daemon.endpoint,
                          "--keys", str(keys.host_dir), "--pi-key", str(keys.daemon_public),
                          "--session", str(session), *SETTINGS],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr


def decisions(session: Path, kind: str, fields: tuple[str, ...]) -> list[dict]:
    return [{f: e.get(f) for f in fields} for e in Session.open(session).events() if e["kind"] == kind]


def test_a_session_replayed_from_its_journal_is_reproduced_attempt_for_attempt(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    with LocalDaemon.start(tmp_path / "sim", keys, rig="sim") as sim:
        treadmill(sim, tmp_path / "recorded" / "run-A")
        journal = sim.journal
    with LocalDaemon.start(tmp_path / "replay", keys, rig="replay", journal=journal) as replay:
        treadmill(replay, tmp_path / "replayed" / "run-A")
    recorded, replayed = tmp_path / "recorded" / "run-A", tmp_path / "replayed" / "run-A"
    attempts = decisions(recorded, "attempt", DECISIONS)
    assert len(attempts) == 3
    assert decisions(replayed, "attempt", DECISIONS) == attempts
    replay_fields = ("label", "state", "map_version", "features", "reward_mm", "mean_power_w")
    assert decisions(replayed, "replay", replay_fields) == decisions(recorded, "replay", replay_fields)
    for run in (recorded / "runs").glob("*.csv"):  # every stored run log, byte for byte
        assert (replayed / "runs" / run.name).read_bytes() == run.read_bytes(), run.name
    assert Session.open(replayed).meta["hello"]["rig"] == "replay"
