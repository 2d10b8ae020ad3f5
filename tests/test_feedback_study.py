"""The plan and statistics of bench/feedback_study.py (the sessions themselves are `g2p`
commands, covered by tests/test_feedback_e2e.py)."""

from __future__ import annotations

from pathlib import Path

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
