"""`g2p perturb` end to end at reduced size against the simulated daemon (a real process,
CURVE on), and its refusals of settings the analysis cannot use."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host_learner.air import poincare
from host_learner.air.perturb import analyse, load_angles, run_ids
from host_learner.air.perturb_config import PerturbSettings
from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.session import Session
from tests.cli_runs import run_cli
from tests.test_poincare import struck_run

NOWHERE = ["--pi", "tcp://127.0.0.1:9", "--insecure", "--timeout", "1"]


def g2p(*args: str) -> list[str]:
    return [sys.executable, "-m", "host_learner.cli", *args]


@pytest.mark.slow
def test_a_small_perturbation_experiment_writes_figures_and_summary(tmp_path: Path) -> None:
    daemon = LocalDaemon.start(tmp_path / "daemon", KeySet.create(tmp_path / "keys"), rig="sim")
    try:
        assert daemon.keys is not None
        session_dir = tmp_path / "kick"
        # the strike falls in cycle 6, after the start's transient (the paper drops the first
        # 4 cycles): struck in cycle 4, seed 3's cycle (window 4) had the detector take the
        # transient at the start of cycle 3 for the strike
        out = subprocess.run(g2p(
            "perturb", "--pi", daemon.endpoint, "--keys", str(daemon.keys.host_dir),
            "--pi-key", str(daemon.keys.daemon_public), "--session", str(session_dir),
            "--seed", "3", "--babble-s", "30", "--refinements", "2", "--runs", "3",
            "--cycles", "10", "--strike-cycle", "6", "--window", "8", "10", "--bootstrap", "100",
            "--impulse", "0.05", "--tolerance-deg", "3", "--json", "--quiet"),
            capture_output=True, text=True, timeout=600)
    finally:
        daemon.stop()
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert json.loads((session_dir / "summary.json").read_text()) == summary
    assert summary["kind"] == "perturb" and summary["runs"] == 3
    figures = ["perturb_angles.png", "perturb_multipliers.png", "perturb_return_maps.png"]
    assert summary["figures"] == figures
    assert sorted(p.name for p in (session_dir / "figures").iterdir()) == figures
    stored = {p.stem for p in (session_dir / "runs").glob("*.csv")}
    ids = run_ids("kick", 3)
    assert stored == {"kick-r00-babble", "kick-r00-a1", "kick-r00-a2", *ids}
    # each strike was asked for inside its window, and the detector finds it in the recorded
    # angles at the tick it was asked for: the rig really struck the limb there
    first, last = summary["strike_window_ticks"]
    assert (first, last) == (5 * 80 - 8, 5 * 80 - 1)
    results = summary["run_results"]
    for r in results:
        assert first <= r["requested"]["tick"] <= last and r["requested"]["impulse_ns"] == 0.05
        # the strike's first physics steps may move the angles by less than the onset score:
        # the detector's precision is a tick (docs/results.md)
        assert abs(r["detected_tick"] - r["requested"]["tick"]) <= 1
        deviation = np.array(r["deviation_deg"])
        assert len(deviation) == 10 and deviation[5] > 3 * deviation[7:].max()  # struck vs steady
        assert r["return_cycles"] is not None and 0 < r["return_cycles"] < 5
    assert summary["max_detection_error_ticks"] <= 1
    assert len({round(r["requested"]["direction_deg"], 6) for r in results}) == 3
    stability = summary["stability"]
    assert stability["pairs"] == 3 * 2 and stability["window_cycles"] == [8, 10]
    magnitudes = np.array(stability["multipliers"])
    assert magnitudes.shape == (100, 2) and np.all(np.isfinite(magnitudes))
    assert stability["max_multiplier"] == pytest.approx(magnitudes[:, 0].max())
    assert stability["stable"] == bool(magnitudes[:, 0].max() < 1)
    # the analysis reruns on the stored runs alone and gives the same multipliers
    angles = load_angles(Session.open(session_dir), ids)
    again = poincare.analyse(angles, 80, (8, 10), bootstrap=100)
    assert np.allclose(again.magnitudes, magnitudes)
    # and so does `g2p perturb analyse`, which writes nothing; a looser tolerance returns
    # no later; a window the runs do not hold and a session of another kind are one line
    files = sorted(p.relative_to(session_dir) for p in session_dir.rglob("*"))
    analysed = subprocess.run(g2p("perturb", "analyse", str(session_dir), "--json"),
                              capture_output=True, text=True, timeout=120)
    assert analysed.returncode == 0, analysed.stderr
    rerun = json.loads(analysed.stdout)
    assert rerun["return_cycles"] == summary["return_cycles"]
    assert np.allclose(rerun["stability"]["multipliers"], magnitudes)
    loose = json.loads(subprocess.run(g2p("air", "perturb", "analyse", str(session_dir),
                                          "--tolerance-deg", "10", "--json"),
                                      capture_output=True, text=True, timeout=120).stdout)
    assert all(b <= a for a, b in zip(rerun["return_cycles"], loose["return_cycles"], strict=True))
    assert loose["tolerance_deg"] == 10
    wide = subprocess.run(g2p("perturb", "analyse", str(session_dir), "--window", "6", "12"),
                          capture_output=True, text=True, timeout=120)
    assert wide.returncode == 1 and wide.stderr.startswith("g2p: error: --window 6 12: ")
    other = subprocess.run(g2p("perturb", "analyse", str(session_dir / "runs")),
                           capture_output=True, text=True, timeout=120)
    assert other.returncode == 1 and len(other.stderr.strip().splitlines()) == 1
    assert sorted(p.relative_to(session_dir) for p in session_dir.rglob("*")) == files
    events = [e for e in Session.open(session_dir).events()
              if e["kind"] == "air_step" and e["step"].startswith("struck run ")]
    assert [e["run_id"] for e in events] == ids


def refused(tmp_path: Path, *args: str, status: int) -> str:
    """The one line of a refusal: status 1 for a rule the settings check, 2 for a value the
    option's type refuses while parsing."""
    session = tmp_path / "never"
    out = run_cli("g2p", ["perturb", *args, *NOWHERE, "--session", str(session)])
    assert out.returncode == status, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("g2p") and ": error: " in lines[0], out.stderr
    assert not session.exists()
    return lines[0]


@pytest.mark.parametrize(("args", "words", "status"), [
    (["--cycles", "15"], "--cycles 15: fewer cycles than the analysis window 12 20 needs (at "
                         "least 20)", 1),
    (["--strike-cycle", "25"], "--window 12 20: the analysis must start after the struck cycle 25", 1),
    (["--strike-cycle", "30", "--window", "32", "34"], "--cycles 20: fewer cycles than the "
                                                        "analysis window 32 34 needs", 1),
    (["--strike-cycle", "1"], "argument --strike-cycle: 1 is too small: must be ≥ 2", 2),
    (["--window", "9", "20"], "--window 9 20: the analysis must start after the struck cycle 10", 1),
    (["--window", "14", "12"], "--window 14 12: needs FIRST < LAST", 1),
    (["--window", "0", "12"], "argument --window: 0 is too small: must be ≥ 1", 2),
    (["--runs", "1"], "argument --runs: 1 is too small: must be ≥ 2", 2),
    (["--runs", "2", "--window", "12", "13"], "--runs 2: too few pairs for the regression (2 with "
                                              "window 12 13); needs at least 3", 1),
    (["--impulse", "0"], "argument --impulse: 0 is too small: must be > 0", 2),
    (["--impulse", "nan"], "argument --impulse: 'nan' is not a finite number", 2),
    (["--direction", "inf"], "argument --direction: 'inf' is not a finite number", 2),
    (["--direction-spread", "200"], "argument --direction-spread: 200 is too large", 2),
    (["--strike-window", "0"], "argument --strike-window: 0 is too small: must be ≥ 1", 2),
    (["--strike-window", "100"], "--strike-window-ticks 100: must be 1..80 ticks (one cycle)", 1),
    (["--tolerance-deg", "-1"], "argument --tolerance-deg: -1 is too small: must be > 0", 2),
    (["--bootstrap", "10"], "argument --bootstrap: 10 is too small: must be ≥ 100", 2),
    (["--refinements", "0"], "argument --refinements: 0 is too small: must be ≥ 1", 2),
])
def test_settings_the_analysis_cannot_use_are_refused(tmp_path: Path, args: list[str],
                                                      words: str, status: int) -> None:
    assert words in refused(tmp_path, *args, status=status)


def test_a_strike_too_weak_to_see_is_timed_by_its_request() -> None:
    runs = np.stack([struck_run(715, kick, seed=s) for s, kick in enumerate((0.0, 0.0, 0.8))])
    settings = PerturbSettings(runs=3, bootstrap=100)
    asked = [{"tick": 715, "direction_deg": 0.0, "impulse_ns": 0.001}, None,
             {"tick": 715, "direction_deg": 0.0, "impulse_ns": 0.05}]
    struck, stability = analyse(runs, ["quiet", "by-hand", "seen"], asked, settings)
    assert [r.detected is None for r in struck] == [True, True, False]
    assert struck[0].strike_tick == 715 and struck[0].return_cycles == 0.0  # never left 1°
    assert struck[1].strike_tick is None and struck[1].return_cycles is None
    assert struck[2].strike_tick == 715 and struck[2].return_cycles is not None
    assert struck[2].return_cycles > 1
    assert stability.runs == 3


def test_the_perturb_command_imports_neither_torch_nor_matplotlib_to_start() -> None:
    code = ("import sys\nimport host_learner.cli\nhost_learner.cli.build_parser()\n"
            "import host_learner.air.perturb, host_learner.air.poincare\n"
            "print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         check=True)
    assert out.stdout.strip() == "[]"
