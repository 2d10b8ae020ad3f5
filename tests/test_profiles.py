"""Settings profiles: `--profile authors` applies the authors' choices, is recorded and
shown, and an option that contradicts it is refused in one line naming both."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from host_learner.air.config import AirConfig, SingleSettings
from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.profiles import AUTHORS_TASK_A_FEATURES, apply_profile
from host_learner.session import Session
from host_learner.treadmill_config import TreadmillConfig
from tests.cli_runs import run_cli

NOWHERE = ["--pi", "tcp://127.0.0.1:9", "--insecure", "--timeout", "1"]


def test_the_authors_profile_sets_their_choices_in_nested_settings() -> None:
    config = apply_profile("authors", TreadmillConfig(profile="authors"))
    assert config.lag_ticks == 0 and config.cycle.direction == "hip_sin"
    assert config.babble_start == "lowest"
    assert config.cycle.range_fraction == (0.93, 0.86) and config.cycle.smoothing_window == 4
    assert (config.map.damping, config.map.min_val_improvement, config.map.curvature_samples) == \
        ("trainlm", 0.0, None)
    assert config.search == TreadmillConfig().search  # the search rules are the authors' already
    air = apply_profile("authors", AirConfig())
    assert air.cycle.smoothing_window == 4 and air.lag_ticks == 0  # ours: 8 and 2
    assert air.babble_start == "lowest"
    assert apply_profile("authors", SingleSettings()) == SingleSettings(
        trajectory="authors", shared_babble=True, error="authors")
    assert apply_profile("default", TreadmillConfig()) == TreadmillConfig()


@pytest.mark.parametrize(("args", "words", "status"), [
    (["treadmill", "--profile", "authors", "--cycle-direction", "hip_cos"],
     "--cycle-direction hip_cos contradicts --profile authors, which sets it to hip_sin", 1),
    (["treadmill", "--profile", "authors", "--lag-ticks", "2"],
     "--lag-ticks 2 contradicts --profile authors, which sets it to 0", 1),
    (["babble", "--profile", "authors", "--curvature-samples", "512"],
     "--curvature-samples 512 contradicts --profile authors", 1),
    (["air", "single", "--profile", "authors", "--trajectory", "random"],
     "--trajectory random contradicts --profile authors, which sets it to authors", 1),
    (["air", "single", "--profile", "authors", "--no-shared-babble"],
     "--shared-babble False contradicts --profile authors, which sets it to True", 1),
    (["treadmill", "--profile", "theirs"], "argument --profile: invalid choice: 'theirs'", 2),
])
def test_a_contradicting_option_or_an_unknown_profile_is_one_line(tmp_path: Path, args: list[str],
                                                                 words: str, status: int) -> None:
    out = run_cli("g2p", [*args, *NOWHERE, "--session", str(tmp_path / "never")])
    assert out.returncode == status, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], out.stderr
    assert not (tmp_path / "never").exists()


def test_an_option_that_agrees_with_the_profile_is_taken(tmp_path: Path) -> None:
    out = run_cli("g2p", ["treadmill", "--profile", "authors", "--cycle-direction", "hip_sin",
                          "--lag-ticks", "0", "--curvature-samples", "0", *NOWHERE,
                          "--session", str(tmp_path / "s")])
    assert out.returncode == 1 and "cannot reach the daemon" in out.stderr  # past the settings


@pytest.mark.slow
def test_task_a_under_the_authors_profile_end_to_end(tmp_path: Path) -> None:
    session_dir = tmp_path / "authors"
    with LocalDaemon.start(tmp_path / "d", KeySet.create(tmp_path / "k"), rig="sim") as daemon:
        assert daemon.keys is not None
        out = subprocess.run(
            [sys.executable, "-m", "host_learner.cli", "air", "single", "--profile", "authors",
             "--pi", daemon.endpoint, "--keys", str(daemon.keys.host_dir), "--pi-key",
             str(daemon.keys.daemon_public), "--session", str(session_dir), "--seed", "4",
             "--replicates", "5", "--attempts", "2", "--cycles", "2", "--babble-s", "6",
             "--quiet", "--json"], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    session = Session.open(session_dir)
    config = session.meta["config"]
    assert config["profile"] == "authors" and config["lag_ticks"] == 0
    assert config["cycle"]["direction"] == "hip_sin" and config["shared_babble"] is True
    assert config["error"] == "authors"
    assert config["map"]["damping"] == "trainlm" and config["map"]["curvature_samples"] is None
    runs = [e["run_id"] for e in session.events() if e["kind"] == "air_run"]
    assert [r for r in runs if r.endswith("-babble")] == [f"{session.name}-babble"]  # one babble
    assert len(runs) == 1 + 5 * 2
    features = {tuple(r["features"]) for r in summary["replicate_results"]}
    assert features == {AUTHORS_TASK_A_FEATURES}  # their trajectory, in every replicate
    shown = subprocess.run([sys.executable, "-m", "host_learner.cli", "show", str(session_dir)],
                           capture_output=True, text=True, timeout=60)
    assert "profile authors" in shown.stdout and "cycle.direction hip_sin" in shown.stdout
    replayed = subprocess.run([sys.executable, "-m", "host_learner.cli", "replay",
                               str(session_dir)], capture_output=True, text=True, timeout=600)
    assert replayed.returncode == 0, replayed.stderr
