"""An evaluation's summary: per entry, its jobs counted (finished, failed, not run) and each
of its numbers as a median with a 95 % bootstrap interval over what it is a sample of:

    treadmill        over runs (one per seed): crossed 64 mm (a count), attempts to cross
                     (runs that crossed), attempt of the best, exploitation gain (mm), final
                     best (mm), the best run, the final map's replay of the best (mm), and
                     Fig. 4b's number: within a run, Spearman's rank correlation of each
                     attempt's reward with its mean power, over every attempt and over
                     those at or above the threshold (the attempts Fig. 4b plots); and for
                     an arm beside `<family>/default`, the best it had reached within the
                     default run's number of attempts on the same seed (a budget-matched
                     comparison: the ablations run longer)
    air single       over replicates (Task A): the m.s.e. of each attempt (deg²), its change
                     from the first to the last, the share that ended below their first, and
                     the Levenberg–Marquardt epochs of each training
    air generalize   over babble seeds (Task B): the babble map's and the refined map's
                     median m.s.e. on unseen trajectories (deg²), their difference (%) and
                     the share of test trajectories the refined map tracks better
    air track        over seeds: RMSE per trajectory and joint (deg)
    air coverage     over seeds: the share of babbling samples within 5 % of a joint limit
    perturb          over seeds: the median return time (cycles), the share of struck runs
                     that returned within the tolerance, the cycles until the median
                     deviation halves, the deviation before the strike (deg), the largest
                     Floquet multiplier

Written to `<out>/evaluation.json` with the plan, the commits the jobs ran at, the code
that summarised them (`summarised_by`) and the machine; `g2p sweep all` prints its table.
"""

from __future__ import annotations

import csv
import statistics as stats
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.evaluation.plan import Job, Plan
from host_learner.evaluation.runner import JobResult, read_result, result_path
from host_learner.evaluation.statistics import median_ci, spearman
from host_learner.report.stats import best_so_far
from protocol.versions import code_commit, machine

SUMMARY_FORMAT = 1
Samples = dict[str, list[Any]]


def treadmill_samples(results: list[tuple[JobResult, Path]]) -> Samples:
    out: Samples = {key: [] for key in ("crossed", "attempts_to_cross", "best_attempt",
                                        "exploit_gain_mm", "best_reward_mm", "replay_final_map_mm",
                                        "reward_power_spearman", "reward_power_spearman_above")}
    for result, session in results:
        s = result.summary or {}
        out["crossed"].append(bool(s.get("crossed")))
        out["attempts_to_cross"].append(s.get("crossed_at"))
        out["best_attempt"].append(s.get("best_attempt"))
        out["exploit_gain_mm"].append(s.get("exploit_gain_mm"))
        out["best_reward_mm"].append(s.get("best_reward_mm"))
        out["replay_final_map_mm"].append(((s.get("replay") or {}).get("final_map") or {}).get("reward_mm"))
        rewards, power = attempts_reward_power(session)
        out.setdefault("seed", []).append(result.job.seed)
        out.setdefault("best_so_far_mm", []).append(best_so_far(rewards).tolist() if rewards else [])
        out["reward_power_spearman"].append(spearman(rewards, power))
        threshold = s.get("threshold_mm", 64.0)
        above = [(r, p) for r, p in zip(rewards, power, strict=True) if r >= threshold]
        out["reward_power_spearman_above"].append(spearman([r for r, _ in above], [p for _, p in above]))
    return out


def attempts_reward_power(session: Path) -> tuple[list[float], list[float]]:
    """Each attempt's reward (mm) and mean power (W), from the session's attempts.csv."""
    path = session / "attempts.csv"
    if not path.is_file():
        return [], []
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [float(r["reward_mm"]) for r in rows], [float(r["mean_power_w"]) for r in rows]


def task_a_samples(results: list[tuple[JobResult, Path]]) -> Samples:
    out: Samples = {}
    for result, _ in results:
        for rep in (result.summary or {}).get("replicate_results", []):
            mse = rep["mse_deg2"]
            for i, value in enumerate(mse):
                out.setdefault(f"mse_deg2_attempt_{i + 1}", []).append(value)
            out.setdefault("mse_change_pct", []).append(100 * (mse[-1] - mse[0]) / mse[0])
            out.setdefault("last_below_first", []).append(mse[-1] < mse[0])
            for i, epochs in enumerate(rep["epochs"]):
                label = "babble" if i == 0 else f"refinement_{i}"
                out.setdefault(f"epochs_{label}", []).append(epochs)
    return out


def task_b_samples(results: list[tuple[JobResult, Path]]) -> Samples:
    keys = ("median_babble_mse_deg2", "median_refined_mse_deg2", "median_percent_difference",
            "share_refined_better")
    return {key: [(r.summary or {}).get(key) for r, _ in results] for key in keys}


def track_samples(results: list[tuple[JobResult, Path]]) -> Samples:
    out: Samples = {}
    for result, _ in results:
        for trajectory in (result.summary or {}).get("trajectories", []):
            for joint, value in trajectory["rmse_deg"].items():
                out.setdefault(f"rmse_deg/{trajectory['label']}/{joint}", []).append(value)
    return out


def coverage_samples(results: list[tuple[JobResult, Path]]) -> Samples:
    out: Samples = {"share_near_limits": []}
    for result, _ in results:
        s = result.summary or {}
        out["share_near_limits"].append(s.get("share_near_limits"))
        for joint, value in (s.get("share_near_limits_per_joint") or {}).items():
            out.setdefault(f"share_near_limits/{joint}", []).append(value)
    return out


def perturb_samples(results: list[tuple[JobResult, Path]]) -> Samples:
    out: Samples = {key: [] for key in ("median_return_cycles", "share_returned", "cycles_to_half",
                                        "pre_strike_deviation_deg", "max_multiplier", "stable")}
    for result, _ in results:
        s = result.summary or {}
        out["median_return_cycles"].append(s.get("median_return_cycles"))
        out["cycles_to_half"].append(cycles_to_half(s.get("median_deviation_from_struck_cycle_deg") or []))
        out["pre_strike_deviation_deg"].append(s.get("median_pre_strike_deviation_deg"))
        runs = s.get("runs") or 0
        out["share_returned"].append(s.get("runs_returned", 0) / runs if runs else None)
        stability = s.get("stability") or {}
        out["max_multiplier"].append(stability.get("max_multiplier"))
        out["stable"].append(stability.get("stable"))
    return out


def cycles_to_half(deviation: list[float]) -> int | None:
    """Whole cycles after the struck one until the median deviation from the steady cycle
    is below half its value in the struck cycle (a reading of the paper's "returned within
    about one cycle", which states no tolerance); None if it never is."""
    if not deviation:
        return None
    return next((k for k, d in enumerate(deviation) if k and d < deviation[0] / 2), None)


SAMPLERS: dict[tuple[str, ...], Callable[[list[tuple[JobResult, Path]]], Samples]] = {
    ("treadmill",): treadmill_samples,
    ("air", "single"): task_a_samples,
    ("air", "generalize"): task_b_samples,
    ("air", "track"): track_samples,
    ("air", "coverage"): coverage_samples,
    ("perturb",): perturb_samples,
}


#: Samples kept for pairing and figures, not summarised themselves.
UNSUMMARISED = ("seed", "best_so_far_mm")


def paired_budget(entry: dict[str, Any], reference: dict[str, Any]) -> list[tuple[float, float]]:
    """Per seed both treadmill entries ran: (the best reward `entry`'s run had reached after
    as many attempts as `reference`'s run made in all, `reference`'s final best), mm — an
    arm compared with the defaults at the defaults' budget of attempts."""
    theirs = dict(zip(reference["samples"]["seed"], reference["samples"]["best_so_far_mm"], strict=True))
    out = []
    for seed, curve in zip(entry["samples"]["seed"], entry["samples"]["best_so_far_mm"], strict=True):
        budget = len(theirs.get(seed, []))
        if budget and curve:
            out.append((curve[min(budget, len(curve)) - 1], theirs[seed][-1]))
    return out


def describe(values: list[Any]) -> dict[str, Any]:
    """A sample's statistics: for booleans the count true of those known, else median_ci
    (None values left out) with the range."""
    known = [v for v in values if v is not None]
    if known and all(isinstance(v, bool) for v in known):
        return {"true": sum(known), "n": len(known)}
    described = median_ci(known)
    if known:
        described["range"] = [float(min(known)), float(max(known))]
    return described


def entry_summary(root: Path, jobs: list[Job], results: dict[str, JobResult | None]) -> dict[str, Any]:
    """One entry's counts and statistics (module docstring), from the jobs' `results`
    (by job name, None for a job not run)."""
    finished: list[tuple[JobResult, Path]] = []
    failed, missing = [], []
    for job in jobs:
        result = results[job.name]
        if result is None:
            missing.append(job.seed)
        elif result.exit != 0:
            failed.append({"seed": job.seed, "error": result.error})
        else:
            finished.append((result, root / job.name))
    samples = SAMPLERS[jobs[0].command](finished) if finished else {}
    walls = [r.wall_s for r, _ in finished]
    return {
        "command": list(jobs[0].command), "args": list(jobs[0].args), "rig": dict(jobs[0].rig),
        "grid": jobs[0].grid or None,
        "seeds": [job.seed for job in jobs], "finished": len(finished), "failed": failed,
        "not_run": missing,
        "commits": sorted({str(r.code["commit"]) for r, _ in finished if r.code.get("commit")}),
        "wall_s": {"median": stats.median(walls), "total": float(np.sum(walls))} if walls else None,
        "numbers": {key: describe(values) for key, values in samples.items() if key not in UNSUMMARISED},
        "samples": samples,
    }


def evaluation_summary(root: Path, plan: Plan, wall_s: float | None) -> dict[str, Any]:
    """Every entry's summary (module docstring), keyed by entry name; `wall_s` is this
    invocation's, `span_s` the time from the first recorded job's start to the last one's
    end (from the result files' modification times: a folder copied elsewhere loses it)."""
    by_entry: dict[str, list[Job]] = {}
    for job in plan.jobs:
        by_entry.setdefault(job.entry, []).append(job)
    results = {job.name: read_result(root, job) for job in plan.jobs}
    entries = {name: entry_summary(root, jobs, results) for name, jobs in by_entry.items()}
    for name, entry in entries.items():  # treadmill arms at the defaults' budget of attempts
        family, _, arm = name.rpartition("/")
        reference = entries.get(f"{family}/default")
        if (entry["command"] == ["treadmill"] and reference is not None and arm != "default"
                and entry["finished"] and reference["finished"]):
            pairs = paired_budget(entry, reference)
            entry["numbers"]["best_within_default_budget_mm"] = describe([mine for mine, _ in pairs])
            entry["numbers"]["seeds_above_default_within_budget"] = {
                "above": sum(m > d for m, d in pairs), "equal": sum(m == d for m, d in pairs),
                "below": sum(m < d for m, d in pairs), "n": len(pairs)}
    ended = [(result_path(root, job).stat().st_mtime, result) for job in plan.jobs
             if (result := results[job.name]) is not None]
    span = max(t for t, _ in ended) - min(t - r.wall_s for t, r in ended) if ended else None
    commits = sorted({c for e in entries.values() for c in e["commits"]})
    return {"format": SUMMARY_FORMAT, "kind": "evaluation", "plan": plan.text, "commits": commits,
            "summarised_by": code_commit(), "machine": machine(), "wall_s": wall_s,
            "span_s": span, "entries": entries}
