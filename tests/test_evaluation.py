"""`g2p sweep all --plan`: a plan's jobs (grid cells included), every mistake in a plan as
one line before anything runs, the statistics, and a small plan run end to end as real
`g2p` processes against simulated daemons the runner starts (CURVE on): results per job,
a failure counted and kept, a second run that keeps everything, a retry."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from host_learner.evaluation.plan import Job, PlanError, read_plan
from host_learner.evaluation.runner import JobResult, check_commit
from host_learner.evaluation.statistics import median_ci, spearman
from host_learner.evaluation.summary import cycles_to_half, paired_budget
from host_learner.evaluation.tables import grid_claims
from tests.daemon_proc import g2p_argv

TREADMILL = '["--babble-s", "15", "--max-explore", "3", "--exploit", "1"]'
PLAN = f"""
[[entry]]
name = "treadmill/default"
command = ["treadmill"]
seeds = {{ first = 7, count = 2 }}
args = {TREADMILL}

[[entry]]
name = "coverage/broken"
command = ["air", "coverage"]
seeds = {{ first = 7, count = 1 }}
args = ["--babble-s", "8", "--cycles", "2", "--feature-bounds", "0.9", "0.95", "--lag-ticks", "9999"]

[[grid]]
name = "grid"
command = ["air", "coverage"]
seeds = {{ first = 9, count = 1 }}
arms = {{ short = ["--babble-s", "8", "--cycles", "2"] }}
[[grid.axis]]
label = "arms"
factors = [0.8, 1.2]
base = {{ m0_hip_arm_m = 0.014, m1_hip_arm_m = 0.024 }}
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "plan.toml"
    path.write_text(text)
    return path


def test_a_plan_lists_its_jobs_and_a_grid_multiplies_its_base_values(tmp_path: Path) -> None:
    plan = read_plan(write(tmp_path, PLAN))
    assert [job.name for job in plan.jobs] == [
        "treadmill/default/seed-0007", "treadmill/default/seed-0008", "coverage/broken/seed-0007",
        "grid/short/arms0.8/seed-0009", "grid/short/arms1.2/seed-0009"]
    cell = plan.jobs[3]
    assert cell.command == ("air", "coverage") and cell.args == ("--babble-s", "8", "--cycles", "2")
    assert dict(cell.rig) == {"m0_hip_arm_m": "0.0112", "m1_hip_arm_m": "0.0192"}
    assert [job.entry for job in plan.only(["grid/*"])] == ["grid/short/arms0.8", "grid/short/arms1.2"]
    with pytest.raises(PlanError, match=r"--only nothing/\*: no entry of the plan matches it"):
        plan.only(["nothing/*"])


def test_the_pinned_plan_reads_and_its_seeds_are_declared_in_results_md() -> None:
    root = Path(__file__).resolve().parent.parent
    plan = read_plan(root / "docs" / "results" / "plan.toml")
    results = (root / "docs" / "results.md").read_text()
    for entry in plan.entries:
        seeds = [job.seed for job in plan.jobs if job.entry == entry]
        first, last = min(seeds), max(seeds)
        declared = f"{first}–{last}" if last > first else f"{first}"
        assert declared in results, f"{entry}: seeds {declared} not declared in results.md"


BAD = [
    ("missing", None, "does not exist"),
    ("not toml", "[[entry]\n", "not TOML"),
    ("unknown table", "[runs]\nx = 1\n", "unknown table 'runs'"),
    ("empty", "[evaluation]\n", r"the plan has no \[\[entry\]\] or \[\[grid\]\]"),
    ("unknown field", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
                      'seed = 3\n', "entry 1: unknown field 'seed'"),
    ("bad name", '[[entry]]\nname = "A B"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n',
     "entry 1: name must be lower-case words"),
    ("bad command", '[[entry]]\nname = "a"\ncommand = ["jog"]\nseeds = { first = 1, count = 1 }\n',
     r"entry 1 \(a\): command must be one of: treadmill, air single"),
    ("bad seeds", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = -1, count = 1 }\n',
     r"entry 1 \(a\): seeds must be \{ first = S, count = N \}"),
    ("runner option", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
                      'args = ["--seed=4"]\n', "args must not set --seed"),
    ("twice", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 2 }\n'
              '[[entry]]\nname = "a"\ncommand = ["perturb"]\nseeds = { first = 2, count = 1 }\n',
     "two jobs share the folder a/seed-0002"),
    ("not an option", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
                      'args = ["--replicates", "5"]\n', "--replicates is not an option of g2p treadmill"),
    ("no axis", '[[grid]]\nname = "g"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
                'arms = { a = [] }\n', r"grid 1 \(g\): needs at least one \[\[grid.axis\]\]"),
    ("overlapping axes", '[[grid]]\nname = "g"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
                         'arms = { a = [] }\n[[grid.axis]]\nlabel = "f"\nfactors = [1]\nbase = { x = 1 }\n'
                         '[[grid.axis]]\nlabel = "g"\nfactors = [2]\nbase = { x = 2 }\n',
     r"axis 2 \(g\): x is already set by another axis"),
    ("abbreviated option", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\n'
                           'seeds = { first = 1, count = 1 }\nargs = ["--sess", "x"]\n',
     "args must not set --session"),
    ("boolean seed", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = true, count = 1 }\n',
     r"entry 1 \(a\): seeds must be"),
    ("nested", '[[entry]]\nname = "a"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
               '[[entry]]\nname = "a/b"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n',
     "the entry a would hold another entry's folder"),
    ("bad factor", '[[grid]]\nname = "g"\ncommand = ["treadmill"]\nseeds = { first = 1, count = 1 }\n'
                   'arms = { a = [] }\n[[grid.axis]]\nlabel = "f"\nfactors = [0]\nbase = { x = 1 }\n',
     r"axis 1 \(f\): factors must be a list of positive numbers"),
]


@pytest.mark.parametrize(("case", "text", "message"), BAD, ids=[case for case, _, _ in BAD])
def test_every_mistake_in_a_plan_is_one_error_naming_it(tmp_path: Path, case: str, text: str | None,
                                                       message: str) -> None:
    path = tmp_path / "plan.toml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(PlanError, match=message):
        read_plan(path)


def test_the_cli_refuses_a_bad_plan_or_rig_in_one_line_and_creates_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    bad_rig = write(tmp_path, '[[entry]]\nname = "a"\ncommand = ["air", "coverage"]\n'
                              'seeds = { first = 1, count = 1 }\nrig = { belt_friction_n = -1 }\n')
    refused = "plan: rig {'belt_friction_n': '-1'}: --rig-param: the sim rig refuses it"
    for plan, message in [(tmp_path / "none.toml", "does not exist"), (bad_rig, refused)]:
        done = subprocess.run(g2p_argv("sweep", "all", "--plan", str(plan), "--out", str(out),
                                       "--allow-changed"), capture_output=True, text=True, timeout=120)
        assert done.returncode == 1, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], done.stderr
        assert not out.exists()


def test_statistics_median_interval_and_rank_correlation() -> None:
    values = [3.0, 1.0, 2.0, 5.0, 4.0]
    described = median_ci(values)
    assert described["median"] == 3.0 and described["n"] == 5
    low, high = described["ci95"]
    assert 1.0 <= low < 3.0 < high <= 5.0
    assert median_ci([]) == {"median": None, "ci95": None, "n": 0}
    assert median_ci([2.0, None, 4.0])["n"] == 2  # type: ignore[list-item]
    rng = np.random.default_rng(1)
    x = rng.normal(size=40)
    y = np.round(x + rng.normal(size=40), 1)  # ties on one side
    assert spearman(x, y) == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)
    assert spearman([1, 2], [2, 1]) is None and spearman([1, 1, 1], [1, 2, 3]) is None


def test_an_arm_is_compared_with_the_defaults_at_their_budget_of_attempts_seed_by_seed() -> None:
    reference = {"samples": {"seed": [1, 2], "best_so_far_mm": [[5.0, 9.0], [1.0, 2.0, 3.0, 4.0]]}}
    arm = {"samples": {"seed": [2, 1, 3], "best_so_far_mm": [[0.0, 7.0, 7.0, 8.0, 20.0],
                                                            [3.0, 3.0, 30.0], [50.0]]}}
    # seed 2: 4 attempts in the default run, 8.0 by then; seed 1: 2 attempts, 3.0; seed 3 unpaired
    assert paired_budget(arm, reference) == [(8.0, 4.0), (3.0, 9.0)]


def test_a_strike_has_halved_when_the_median_deviation_falls_below_half_the_struck_cycles() -> None:
    assert cycles_to_half([17.2, 7.1, 2.4, 1.1]) == 1
    assert cycles_to_half([10.0, 6.0, 5.0, 4.0]) == 3
    assert cycles_to_half([10.0, 9.0]) is None and cycles_to_half([]) is None


def test_the_grid_claims_count_the_cells_they_hold_in() -> None:
    def entry(crossed: int, gain: float, best: float) -> dict:
        return {"finished": 5, "seeds": [1, 2, 3, 4, 5],
                "numbers": {"crossed": {"true": crossed, "n": 5}, "exploit_gain_mm": {"median": gain},
                            "best_reward_mm": {"median": best}}}
    entries = {"grid/default/f1": entry(5, 10.0, 120.0), "grid/no-refine/f1": entry(5, 0.0, 100.0),
               "grid/default/f2": entry(4, 0.0, 90.0), "grid/no-refine/f2": entry(5, 5.0, 95.0),
               "grid/default/f3": {**entry(5, 1.0, 1.0), "finished": 3}}
    claims = grid_claims(entries)
    assert "| every run crossed 64 mm | 1 of 2 |" in claims
    assert "| exploitation improved the best (median gain > 0) | 1 of 2 |" in claims
    assert "| refinement helped (median final best above no-refine's) | 1 of 2 |" in claims
    assert "(3 cells)" in claims


@pytest.mark.slow
def test_a_stopped_evaluation_leaves_no_process_and_no_result_and_resumes_its_session(
        tmp_path: Path) -> None:
    plan = write(tmp_path, '[[entry]]\nname = "t"\ncommand = ["treadmill"]\n'
                           'seeds = { first = 5, count = 1 }\n'
                           'args = ["--babble-s", "60", "--max-explore", "2", "--exploit", "1"]\n')
    out = tmp_path / "out"
    argv = g2p_argv("sweep", "all", "--plan", str(plan), "--out", str(out), "--allow-changed", "--quiet")
    runner = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    session = out / "t" / "seed-0005"
    deadline = time.monotonic() + 120
    while not (session / "session.json").is_file():  # the job has made its session
        assert time.monotonic() < deadline and runner.poll() is None
        time.sleep(0.1)
    runner.send_signal(signal.SIGTERM)
    _, stderr = runner.communicate(timeout=120)
    assert runner.returncode == 143, stderr
    assert not (out / "t" / "seed-0005.json").exists()
    leftovers = subprocess.run(["pgrep", "-f", str(session)], capture_output=True, text=True).stdout
    assert leftovers == "", leftovers
    done = subprocess.run([*argv, "--json"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads((out / "t" / "seed-0005.json").read_text())
    assert result["exit"] == 0 and result["summary"]["status"] == "finished"


def test_jobs_of_another_commit_or_a_dirty_tree_are_refused() -> None:
    job = Job("a", ("treadmill",), 1, (), ())
    done = [JobResult(job, 0, 1.0, {"commit": "a" * 40, "dirty": False}, {}, None)]
    check_commit(done, {"commit": "a" * 40, "dirty": False}, allow_changed=False)
    with pytest.raises(PlanError, match="ran at commit aaaaaaaaaa, this code is bbbbbbbbbb"):
        check_commit(done, {"commit": "b" * 40, "dirty": False}, allow_changed=False)
    with pytest.raises(PlanError, match="uncommitted changes"):
        check_commit([], {"commit": "b" * 40, "dirty": True}, allow_changed=False)
    check_commit(done, {"commit": "b" * 40, "dirty": True}, allow_changed=True)


@pytest.mark.slow
def test_a_plan_runs_end_to_end_counts_its_failure_and_runs_again_without_redoing_anything(
        tmp_path: Path) -> None:
    plan, out = write(tmp_path, PLAN), tmp_path / "out"

    def sweep(*extra: str) -> tuple[subprocess.CompletedProcess[str], dict]:
        done = subprocess.run(g2p_argv("sweep", "all", "--plan", str(plan), "--out", str(out),
                                       "--workers", "2", "--allow-changed", "--quiet", "--json", *extra),
                              capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr
        return done, json.loads(done.stdout)

    done, summary = sweep()
    assert "1 of 5 jobs failed" in done.stderr
    entries = summary["entries"]
    treadmill = entries["treadmill/default"]
    assert treadmill["finished"] == 2 and treadmill["failed"] == [] and treadmill["not_run"] == []
    numbers = treadmill["numbers"]
    assert numbers["crossed"]["n"] == 2 and numbers["best_reward_mm"]["n"] == 2
    assert len(treadmill["samples"]["reward_power_spearman"]) == 2
    for seed in (7, 8):
        result = json.loads((out / "treadmill" / "default" / f"seed-{seed:04d}.json").read_text())
        assert result["exit"] == 0 and result["job"]["seed"] == seed
        assert result["summary"]["seed"] == seed and result["summary"]["status"] == "finished"
        assert result["code"]["commit"] is not None
        assert (out / "treadmill" / "default" / f"seed-{seed:04d}" / "session.json").is_file()
    for figure in ("treadmill-default-best_so_far.png", "treadmill-default-reward_power.png",
                   "treadmill-arms.png"):
        assert (out / "figures" / figure).stat().st_size > 10_000
    tables = (out / "evaluation.md").read_text()
    assert "### treadmill" in tables and "| runs that crossed 64 mm | " in tables
    assert "| sessions finished (failed) | 0 of 1 (1) |" in tables  # coverage/broken
    broken = entries["coverage/broken"]
    assert broken["finished"] == 0 and len(broken["failed"]) == 1
    assert "too few for a lag of 9999 ticks" in broken["failed"][0]["error"]
    for cell in ("grid/short/arms0.8", "grid/short/arms1.2"):
        assert entries[cell]["rig"] == ({"m0_hip_arm_m": "0.0112", "m1_hip_arm_m": "0.0192"} if "0.8" in cell
                                        else {"m0_hip_arm_m": "0.0168", "m1_hip_arm_m": "0.0288"})
        assert entries[cell]["numbers"]["share_near_limits"]["n"] == 1
    # the same command again: nothing to run, the same numbers, the failure still counted
    written = {p: p.stat().st_mtime_ns for p in out.rglob("seed-*.json") if p.parent.name != "runs"}
    again, second = sweep()
    assert again.stderr == ""  # no job ran, none failed
    assert {p: p.stat().st_mtime_ns for p in written} == written
    assert second["entries"]["treadmill/default"]["samples"] == treadmill["samples"]
    assert len(second["entries"]["coverage/broken"]["failed"]) == 1
    # --retry-failed runs the failure again (it fails again, the same way)
    retried, third = sweep("--retry-failed", "--only", "coverage/*")
    assert "1 of 1 jobs failed" in retried.stderr
    assert third["entries"]["coverage/broken"]["failed"] == broken["failed"]
