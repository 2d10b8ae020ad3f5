"""`g2p reward-survey` against the simulated daemon subprocess (CURVE on): random features
through a babble session's fixed map, and the same survey again re-fetching its runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from host_learner.local_daemon import KeySet, LocalDaemon

pytestmark = pytest.mark.slow


def test_a_survey_reports_its_rewards_and_repeats_exactly(tmp_path: Path) -> None:
    daemon = LocalDaemon.start(tmp_path / "d", KeySet.create(tmp_path / "k"), rig="sim")
    try:
        assert daemon.keys is not None
        rig = ["--pi", daemon.endpoint, "--keys", str(daemon.keys.host_dir),
               "--pi-key", str(daemon.keys.daemon_public)]
        g2p = [sys.executable, "-m", "host_learner.cli"]
        session = tmp_path / "surv"
        subprocess.run([*g2p, "babble", *rig, "--session", str(session), "--babble-s", "20",
                        "--seed", "3", "--quiet"], check=True, timeout=120, capture_output=True)
        survey = [*g2p, "reward-survey", *rig, "--session", str(session), "-n", "3", "--seed", "1",
                  "--out", str(tmp_path / "survey.json")]
        first = subprocess.run(survey, capture_output=True, text=True, timeout=120)
        assert first.returncode == 0, first.stderr
        figures = json.loads(first.stdout)
        assert figures["n"] == 3 and figures["threshold_mm"] == 64.0
        quantiles = [figures["reward_mm_quantiles"][str(q)] for q in (5, 25, 50, 75, 95)]
        assert figures["reward_mm_min"] <= quantiles[0] <= quantiles[-1] <= figures["reward_mm_max"]
        assert figures["crossing_fraction"] in (0.0, 1 / 3, 2 / 3, 1.0)
        assert json.loads((tmp_path / "survey.json").read_text()) == figures
        runs = [r["run_id"] for r in daemon.client().request("list_runs").body["runs"]]
        assert [r for r in runs if "survey" in r] == [f"surv-survey1-{i:04d}" for i in range(3)]
        refused = subprocess.run(survey, capture_output=True, text=True, timeout=120)
        assert refused.returncode == 1 and "survey.json exists (give --force" in refused.stderr
        again = subprocess.run([*survey, "--force"], capture_output=True, text=True, timeout=120)
        assert json.loads(again.stdout) == figures  # the same runs, fetched again
    finally:
        daemon.stop()
