"""Open loop against closed loop in simulation (issue #29), on seeds declared in advance.

    python -m bench.feedback_study [--seeds 2001-2010] [--workers 2] [--babble 60,120,300]
                                   [--delays 0,50,100] [--out docs/results/feedback-study.json]

Every session is a `g2p` command against a simulated daemon (one per worker, virtual
clock, CURVE), with the default settings but those named here:

  track    `g2p track`, both shipped trajectories, 1 repetition each, after the longest
           babble: open loop, and `--feedback pid` (P 4, I 5 /s, D 0.05 s) with each
           injected `--delay-ms`; RMSE per joint, degrees;
  task_a   `g2p air single`, 1 replicate of 5 attempts each followed by a refinement,
           the same conditions: tracking m.s.e. per attempt, deg²;
  babble   `g2p air single` open loop and `--feedback pid` (no delay) after each shorter
           babble (the longest is task_a's).

The conditions of one seed share its `--seed`: the same babble, babble-only map,
features and sensor noise; they differ only in the feedback. Medians over seeds with 95 %
percentile-bootstrap intervals (10,000 resamples of the seeds, generator seed 0). The
JSON holds the plan, every session's numbers, the medians, the commit, the machine and
the wall time; `--figure` draws them (docs/figures/feedback-study.png).
"""

from __future__ import annotations

import argparse
import json
import queue
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import machine
from host_learner.evaluation.statistics import median_ci

JOINTS = ("hip", "knee")


def condition_of(delay_ms: float | None) -> str:
    """A condition's name in tables: "open", or "feedback D ms" (D the injected delay)."""
    return "open" if delay_ms is None else f"feedback {delay_ms:g} ms"


def loop_tag(delay_ms: float | None) -> str:
    """A condition's tag in session names: "open", or "fbD"."""
    return "open" if delay_ms is None else f"fb{delay_ms:g}"


def feedback_args(delay_ms: float | None) -> list[str]:
    """A condition's `g2p` options: none open loop, else the default PID and the delay."""
    return [] if delay_ms is None else ["--feedback", "pid", "--delay-ms", f"{delay_ms:g}"]


@dataclass(frozen=True)
class Job:
    """One session of the study."""

    study: str  #: "track" or "task_a"
    seed: int
    babble_s: float
    delay_ms: float | None  #: None: open loop

    @property
    def condition(self) -> str:
        return condition_of(self.delay_ms)

    @property
    def name(self) -> str:
        return f"{self.study.replace('_', '')}-b{self.babble_s:g}-{loop_tag(self.delay_ms)}-s{self.seed}"

    def argv(self, connection: list[str], root: Path) -> list[str]:
        command = ["track", "--repeats", "1"] if self.study == "track" else \
            ["air", "single", "--replicates", "1", "--attempts", "5"]
        return [sys.executable, "-m", "host_learner.cli", *command, *connection,
                "--session", str(root / self.name), "--seed", str(self.seed),
                "--babble-s", f"{self.babble_s:g}", *feedback_args(self.delay_ms), "--quiet", "--json"]

    def numbers(self, summary: dict[str, Any]) -> dict[str, Any]:
        """What the study keeps of the session's summary."""
        if self.study == "track":
            return {"rmse_deg": {t["label"]: t["rmse_deg"] for t in summary["trajectories"]}}
        return {"mse_deg2": summary["replicate_results"][0]["mse_deg2"]}


def plan(seeds: list[int], babbles: list[float], delays: list[float]) -> list[Job]:
    """The sessions of the module docstring, longest babble first."""
    longest = max(babbles)
    conditions: list[float | None] = [None, *delays]
    jobs = [Job(study, seed, longest, delay) for study in ("track", "task_a")
            for seed in seeds for delay in conditions]
    jobs += [Job("task_a", seed, babble, delay) for babble in sorted(babbles, reverse=True)[1:]
             for seed in seeds for delay in (None, 0.0)]
    return jobs


def run_jobs(jobs: list[Any], workers: int, root: Path,
             failed: list[dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """Every job's numbers (and wall time, s), `workers` at a time, each worker with a
    simulated daemon of its own. A job is a dataclass with `name`, `condition`, `argv` and
    `numbers` (as Job). A session that fails raises RuntimeError once all have run, or,
    given `failed`, is appended there (the job, its wall time and its stderr's end)."""
    from host_learner.local_daemon import KeySet, LocalDaemon

    todo: queue.SimpleQueue[Job] = queue.SimpleQueue()
    for job in jobs:
        todo.put(job)
    done: list[dict[str, Any]] = []
    failures: list[str] = []
    lock = threading.Lock()

    def work(index: int) -> None:
        keys = KeySet.create(root / f"keys-{index}")
        with LocalDaemon.start(root / f"daemon-{index}", keys, rig="sim") as daemon:
            connection = ["--pi", daemon.endpoint, "--keys", str(keys.host_dir),
                          "--pi-key", str(keys.daemon_public)]
            while True:
                try:
                    job = todo.get_nowait()
                except queue.Empty:
                    return
                t0 = time.monotonic()
                out = subprocess.run(job.argv(connection, root), capture_output=True, text=True)
                with lock:
                    if out.returncode != 0:
                        failures.append(f"{job.name}: {out.stderr.strip()[-500:]}")
                        if failed is not None:
                            failed.append({**asdict(job), "name": job.name,
                                           "condition": job.condition,
                                           "wall_s": time.monotonic() - t0,
                                           "returncode": out.returncode,
                                           "stderr": out.stderr.strip()[-500:]})
                        print(f"[failed] {job.name} {time.monotonic() - t0:.0f} s",
                              file=sys.stderr, flush=True)
                        continue
                    done.append({**asdict(job), "name": job.name, "condition": job.condition,
                                 "wall_s": time.monotonic() - t0,
                                 **job.numbers(json.loads(out.stdout))})
                    print(f"[{len(done)}/{len(jobs)}] {job.name} {time.monotonic() - t0:.0f} s",
                          file=sys.stderr, flush=True)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(workers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if failures and failed is None:
        raise RuntimeError(f"{len(failures)} sessions failed; first: {failures[0]}")
    return sorted(done, key=lambda d: (d["study"], -d["babble_s"], d["condition"], d["seed"]))


def summarise(sessions: list[dict[str, Any]], longest: float) -> dict[str, Any]:
    """Medians per condition: tracking RMSE per trajectory and joint; Task A m.s.e. per
    attempt after the longest babble; the last attempt's m.s.e. per babbling time."""
    def of(study: str, babble: float) -> dict[str, list[dict[str, Any]]]:
        """The sessions of `study` after `babble` s by condition: open, then by delay."""
        groups: dict[str, list[dict[str, Any]]] = {}
        ordered = sorted(sessions, key=lambda s: (s["delay_ms"] is not None, s["delay_ms"] or 0.0))
        for s in ordered:
            if s["study"] == study and s["babble_s"] == babble:
                groups.setdefault(s["condition"], []).append(s)
        return groups

    tracking = {condition: {label: {joint: median_ci([s["rmse_deg"][label][joint] for s in runs])
                                    for joint in JOINTS}
                            for label in runs[0]["rmse_deg"]}
                for condition, runs in of("track", longest).items()}
    task_a = {condition: [median_ci([s["mse_deg2"][k] for s in runs])
                          for k in range(len(runs[0]["mse_deg2"]))]
              for condition, runs in of("task_a", longest).items()}
    babbles = sorted({s["babble_s"] for s in sessions if s["study"] == "task_a"})
    babble = {f"{b:g}": {condition: {"first": median_ci([s["mse_deg2"][0] for s in runs]),
                                     "last": median_ci([s["mse_deg2"][-1] for s in runs])}
                         for condition, runs in of("task_a", b).items()
                         if condition in ("open", "feedback 0 ms")}
              for b in babbles}
    return {"tracking_rmse_deg": tracking, "task_a_mse_deg2": task_a,
            "task_a_mse_deg2_by_babble_s": babble}


def figure(result: dict[str, Any], path: Path) -> None:
    """Three panels: tracking RMSE per condition, Task A m.s.e. per attempt, the last
    attempt's m.s.e. against the babbling time; medians with 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    medians = result["medians"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    tracking = medians["tracking_rmse_deg"]
    conditions = list(tracking)
    colour = {condition: f"C{c}" for c, condition in enumerate(conditions)}
    bars = [(label, joint) for label in tracking[conditions[0]] for joint in JOINTS]
    width = 0.8 / len(conditions)
    for c, condition in enumerate(conditions):
        cells = [tracking[condition][label][joint] for label, joint in bars]
        x = np.arange(len(bars)) + (c - (len(conditions) - 1) / 2) * width
        mid = np.array([cell["median"] for cell in cells])
        err = np.abs(np.array([cell["ci95"] for cell in cells]).T - mid)
        axes[0].bar(x, mid, width, yerr=err, capsize=2, label=condition, color=colour[condition])
    axes[0].set_xticks(np.arange(len(bars)),
                       [f"{label.replace('_', '-')}\n{joint}" for label, joint in bars])
    axes[0].set_ylabel("RMSE (deg)")
    axes[0].set_title("Tracking, shipped trajectories")
    axes[0].legend(fontsize=8)
    for condition, cells in medians["task_a_mse_deg2"].items():
        attempts = np.arange(1, len(cells) + 1)
        mid = [cell["median"] for cell in cells]
        low, high = np.array([cell["ci95"] for cell in cells]).T
        axes[1].plot(attempts, mid, marker="o", label=condition, color=colour[condition])
        axes[1].fill_between(attempts, low, high, alpha=0.15, color=colour[condition])
        axes[1].set_xticks(attempts)
    axes[1].set_xlabel("attempt (each followed by a refinement)")
    axes[1].set_ylabel("tracking m.s.e. (deg²)")
    axes[1].set_yscale("log")
    axes[1].set_title(f"Task A after {result['plan']['babble_s'][-1]:g} s of babbling")
    axes[1].legend(fontsize=8)
    by_babble = medians["task_a_mse_deg2_by_babble_s"]
    seconds = [float(b) for b in by_babble]
    for condition in ("open", "feedback 0 ms"):
        cells = [by_babble[b][condition]["last"] for b in by_babble]
        mid = np.array([cell["median"] for cell in cells])
        err = np.abs(np.array([cell["ci95"] for cell in cells]).T - mid)
        axes[2].errorbar(seconds, mid, yerr=err, marker="o", capsize=3, label=condition,
                         color=colour[condition])
    axes[2].set_xticks(seconds)
    axes[2].set_xlabel("babbling (s)")
    axes[2].set_ylabel("Task A m.s.e., attempt 5 (deg²)")
    axes[2].set_yscale("log")
    axes[2].set_title("Babbling time")
    axes[2].legend(fontsize=8)
    seeds = result["plan"]["seeds"]
    fig.suptitle(f"Open vs closed loop, simulated rig: medians over seeds {seeds[0]}–{seeds[-1]} "
                 "with 95 % bootstrap intervals", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _numbers(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def _seeds(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.feedback_study", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=_seeds, default=_seeds("2001-2010"), help="FIRST-LAST")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--babble", type=_numbers, default=[60.0, 120.0, 300.0],
                        help="babbling times, s; the longest is the tracking and Task A one")
    parser.add_argument("--delays", type=_numbers, default=[0.0, 50.0, 100.0],
                        help="injected delays of the feedback runs, ms")
    parser.add_argument("--out", type=Path, default=Path("docs/results/feedback-study.json"))
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/feedback-study.png"))
    args = parser.parse_args(argv)
    jobs = plan(args.seeds, args.babble, args.delays)
    t0 = time.monotonic()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="feedback-study-") as tmp:
        sessions = run_jobs(jobs, args.workers, Path(tmp))
    result = {
        "plan": {"seeds": args.seeds, "babble_s": sorted(args.babble), "delays_ms": args.delays,
                 "gains": "pid (P 4, I 5 /s, D 0.05 s)", "sessions": len(jobs),
                 "workers": args.workers},
        "commit": commit, "machine": machine(), "wall_s": time.monotonic() - t0,
        "medians": summarise(sessions, max(args.babble)), "sessions": sessions,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    figure(result, args.figure)
    print(f"{args.out}, {args.figure}: {len(jobs)} sessions in {result['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
