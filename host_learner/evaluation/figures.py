"""An evaluation's figures, into `<out>/figures/`: per treadmill entry the paper's Fig. 4a
(best reward so far, per run) and Fig. 4b (reward against mean power, a convex hull per
run), drawn as a sweep's are; and the arms side by side: the treadmill's per-run numbers,
Task A's m.s.e. per attempt, Task B's babble and refined maps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from host_learner.evaluation.plan import Plan
from host_learner.report.plots import new_figure, save
from host_learner.report.summary import attempt_events, treadmill_summary
from host_learner.report.sweep_report import power_figure, run_label, stairs_figure
from host_learner.session import SESSION_NAME, Session

FIGURES = "figures"
THRESHOLD_MM = 64.0  #: the paper's threshold, drawn on the treadmill figures
#: One colour per arm of a figure (arms beyond the tenth are not drawn).
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
           "tab:gray", "tab:olive", "tab:cyan")


def write_figures(root: Path, plan: Plan, summary: dict[str, Any]) -> list[Path]:
    """Every figure of the module docstring that the finished jobs allow; the paths written."""
    out = root / FIGURES
    written: list[Path] = []
    entries = summary["entries"]
    by_command: dict[str, list[str]] = {}
    for name, entry in entries.items():
        if entry["finished"] and not entry.get("grid"):  # a grid's cells are its tables' matter
            by_command.setdefault(" ".join(entry["command"]), []).append(name)
    for name in by_command.get("treadmill", []):
        runs = treadmill_runs(root, plan, name, entries[name])
        stem = name.replace("/", "-")
        written.append(stairs_figure(runs, THRESHOLD_MM, out / f"{stem}-best_so_far.png"))
        written.append(power_figure(runs, THRESHOLD_MM, out / f"{stem}-reward_power.png"))
    arms = by_command.get("treadmill", [])
    if arms:
        written.append(treadmill_arms_figure(entries, arms, out / "treadmill-arms.png"))
    if by_command.get("air single"):
        written.append(task_a_figure(entries, by_command["air single"], out / "task-a-arms.png"))
    if by_command.get("air generalize"):
        written.append(task_b_figure(entries, by_command["air generalize"], out / "task-b-arms.png"))
    return written


Run = tuple[str, dict[str, Any], list[dict[str, Any]]]  #: label, summary, attempts


def treadmill_runs(root: Path, plan: Plan, entry: str, summary: dict[str, Any]) -> list[Run]:
    """(run label, summary, attempts) of each finished run of a treadmill entry (its
    `summary` in the evaluation's), labelled A, B, … in seed order, as a sweep's report
    labels its runs."""
    unfinished = {f["seed"] for f in summary["failed"]} | set(summary["not_run"])
    runs = []
    jobs = [job for job in plan.jobs if job.entry == entry]
    for index, job in enumerate(jobs):
        folder = root / job.name
        if job.seed not in unfinished and (folder / SESSION_NAME).is_file():
            session = Session.open(folder)
            runs.append((run_label(index), treadmill_summary(session), attempt_events(session)))
    return runs


def _dots(ax: Any, position: float, entry: dict[str, Any], key: str, colour: str) -> None:
    """Each of an entry's values of `key` a dot (jittered sideways), the summary's median a
    bar and its 95 % interval a line."""
    known = [v for v in entry["samples"][key] if v is not None]
    if not known:
        return
    jitter = np.random.default_rng(0).uniform(-0.12, 0.12, len(known))
    ax.plot(position + jitter, known, "o", color=colour, ms=4, alpha=0.7)
    described = entry["numbers"][key]
    ax.plot([position - 0.25, position + 0.25], [described["median"]] * 2, color="black", lw=2)
    if described["ci95"] is not None:
        ax.plot([position, position], described["ci95"], color="black", lw=1)


def treadmill_arms_figure(entries: dict[str, Any], arms: list[str], path: Path) -> Path:
    """Per arm: attempts to cross and the final best reward of every run."""
    fig, (left, right) = new_figure(11.0, 4.8, cols=2)
    labels = []
    for i, name in enumerate(arms):
        _dots(left, i, entries[name], "attempts_to_cross", "tab:blue")
        _dots(right, i, entries[name], "best_reward_mm", "tab:green")
        crossed = entries[name]["numbers"]["crossed"]
        labels.append(f"{name.split('/', 1)[-1]}\n{crossed['true']}/{crossed['n']} crossed")
    for ax, label in ((left, "attempts to cross 64 mm (runs that crossed)"),
                      (right, "final best reward (mm of belt travel)")):
        ax.set_xticks(range(len(arms)), labels, fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    right.axhline(THRESHOLD_MM, color="red", ls="--", lw=1)
    fig.suptitle("treadmill arms, one dot per run; bar: median, line: its 95 % bootstrap interval")
    return save(fig, path)


def task_a_figure(entries: dict[str, Any], arms: list[str], path: Path) -> Path:
    """Task A: the median m.s.e. of each attempt over the replicates, with its interval."""
    fig, (ax,) = new_figure(7.5, 4.6)
    for name, colour in zip(arms, COLOURS, strict=False):
        numbers = entries[name]["numbers"]
        attempts = sorted(int(k.rsplit("_", 1)[1]) for k in numbers if k.startswith("mse_deg2_attempt_"))
        medians = [numbers[f"mse_deg2_attempt_{a}"]["median"] for a in attempts]
        bands = [numbers[f"mse_deg2_attempt_{a}"]["ci95"] or [m, m] for a, m in zip(attempts, medians,
                                                                                       strict=True)]
        low, high = [b[0] for b in bands], [b[1] for b in bands]
        n = numbers[f"mse_deg2_attempt_{attempts[0]}"]["n"]
        ax.plot(attempts, medians, "o-", color=colour, label=f"{name.split('/', 1)[-1]} ({n} replicates)")
        ax.fill_between(attempts, low, high, color=colour, alpha=0.2)
    ax.set_xlabel("attempt (a refinement after each)")
    ax.set_ylabel("tracking m.s.e. (deg²), median over replicates")
    ax.set_title("Task A: error over refinements; band: 95 % bootstrap interval")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def task_b_figure(entries: dict[str, Any], arms: list[str], path: Path) -> Path:
    """Task B: per babble seed, the babble map's and the refined map's median m.s.e. on the
    unseen trajectories, joined by a line."""
    fig, axes = new_figure(5.0 * len(arms), 4.4, cols=len(arms))
    for ax, name in zip(axes, arms, strict=True):
        samples = entries[name]["samples"]
        for babble, refined in zip(samples["median_babble_mse_deg2"], samples["median_refined_mse_deg2"],
                                   strict=True):
            ax.plot([0, 1], [babble, refined], "o-", color="tab:blue", alpha=0.7)
        ax.set_xticks([0, 1], ["babble map", "refined map"])
        ax.set_xlim(-0.4, 1.4)
        ax.set_ylabel("median m.s.e. on unseen trajectories (deg²)")
        ax.set_title(f"{name}: one line per babble seed", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    return save(fig, path)
