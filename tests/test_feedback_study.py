"""The plan and statistics of bench/feedback_study.py and bench/feedback_perturb_study.py
(the sessions themselves are `g2p` commands, covered by tests/test_feedback_e2e.py and
tests/test_perturb_e2e.py)."""

from __future__ import annotations

from pathlib import Path

from bench.feedback_perturb_study import plan as perturb_plan
from bench.feedback_perturb_study import summarise as perturb_summary
from bench.feedback_study import Job, median_ci, plan


def test_the_plan_pairs_every_condition_on_every_seed() -> None:
    jobs = plan([1, 2], [60.0, 300.0], [0.0, 50.0])
    assert len(jobs) == 2 * 2 * 3 + 2 * 2  # track and Task A × seeds × (open, 2 delays); 60 s × 2
    assert {j.babble_s for j in jobs if j.study == "track"} == {300.0}
    assert {(j.babble_s, j.delay_ms) for j in jobs if j.babble_s == 60.0} == {(60.0, None), (60.0, 0.0)}
    assert len({j.name for j in jobs}) == len(jobs)
    argv = Job("task_a", 7, 300.0, 50.0).argv(["--pi", "EP"], Path("/s"))
    assert argv[argv.index("--feedback") + 1:argv.index("--delay-ms") + 2] == ["pid", "--delay-ms", "50"]
    assert "--feedback" not in Job("track", 7, 300.0, None).argv([], Path("/s"))


def test_the_interval_holds_the_median_and_narrows_with_agreement() -> None:
    spread = median_ci([1.0, 2.0, 3.0, 10.0, 20.0])
    assert spread["median"] == 3.0 and spread["n"] == 5
    assert spread["ci95"][0] <= 3.0 <= spread["ci95"][1]
    assert median_ci([4.0] * 5)["ci95"] == [4.0, 4.0]


def test_the_perturb_plan_runs_every_condition_on_every_seed() -> None:
    jobs = perturb_plan([1, 2], [0.0, 100.0], refinements=3, runs=4)
    assert [(j.seed, j.condition) for j in jobs] == [
        (1, "open"), (1, "feedback 0 ms"), (1, "feedback 100 ms"),
        (2, "open"), (2, "feedback 0 ms"), (2, "feedback 100 ms")]
    assert len({j.name for j in jobs}) == len(jobs)
    argv = jobs[2].argv(["--pi", "EP"], Path("/s"))
    assert argv[argv.index("air"):argv.index("air") + 2] == ["air", "perturb"]
    assert argv[argv.index("--feedback") + 1:argv.index("--delay-ms") + 2] == ["pid", "--delay-ms", "100"]
    assert argv[argv.index("--runs") + 1] == "4" and argv[argv.index("--refinements") + 1] == "3"
    assert argv[argv.index("--seed") + 1] == "1" and "--feedback" not in jobs[0].argv([], Path("/s"))


def _perturbed(seed: int, condition: str, back: float | None, returned: int, lam: float) -> dict:
    return {"seed": seed, "condition": condition, "median_return_cycles": back,
            "runs_returned": returned, "runs_struck": 4, "max_multiplier": lam,
            "max_multiplier_ci": [lam - 0.1, lam + 0.1], "stable": lam < 1.0}


def test_the_perturb_summary_counts_failures_and_sessions_without_a_return() -> None:
    sessions = [_perturbed(1, "open", 2.0, 4, 0.5), _perturbed(2, "open", 4.0, 3, 0.7),
                _perturbed(1, "feedback 50 ms", None, 0, 1.2)]
    failed = [{"name": "perturb-fb50-s2", "condition": "feedback 50 ms"}]
    out = perturb_summary(sessions, failed, ["open", "feedback 50 ms", "feedback 100 ms"])
    assert out["open"]["median_return_cycles"]["median"] == 3.0
    assert out["open"]["median_return_cycles"]["n"] == 2
    assert (out["open"]["runs_returned"], out["open"]["runs_struck"]) == (7, 8)
    assert out["open"]["max_multiplier_ci_low"]["median"] == 0.5
    assert out["open"]["sessions_stable"] == 2 and out["open"]["sessions_failed"] == []
    late = out["feedback 50 ms"]
    assert late["sessions"] == 2 and late["sessions_ran"] == 1
    assert late["sessions_failed"] == ["perturb-fb50-s2"]
    assert late["median_return_cycles"] is None and late["sessions_with_a_return"] == 0
    assert late["max_multiplier"]["median"] == 1.2 and late["sessions_stable"] == 0
    assert out["feedback 100 ms"]["sessions"] == 0 and out["feedback 100 ms"]["max_multiplier"] is None
