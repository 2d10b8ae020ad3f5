"""Open loop against closed loop in simulation (issue #29): the perturbation part.

    python -m bench.feedback_perturb_study [--seeds 2001-2010] [--workers 2] [--delays 0,50,100]
                                           [--out docs/results/feedback-perturb-study.json]
                                           [--figure PNG] [--from JSON --figure PNG]

The seeds and conditions of bench/feedback_study.py, one `g2p air perturb` session for each
pair, against a simulated daemon per worker (virtual clock, CURVE): open loop, and
`--feedback pid` (P 4, I 5 /s, D 0.05 s) with each injected `--delay-ms`. Every setting is
`g2p air perturb`'s default but these, fixed before the run (docs/results.md says why):

  --babble-s 300       the study's longest babble;
  --refinements REFINEMENTS  Task A attempts, each refining the map, before the strikes;
  --runs RUNS          struck runs (the multipliers' bootstrap is over these).

So each strike is 0.05 N·s at 0° ± 45° in the last 8 ticks of cycle 9, a run has returned
once every later cycle stays within 1° of its steady cycle, and the multipliers come from
cycles 12–20 with 1000 bootstrap resamplings of the runs. The feedback is on in every run
of the map in a feedback session (its refinement attempts and its struck runs); the babble
is open loop in every condition, and a seed's conditions share it (the same `--seed`).

Per session the study keeps the summary's `median_return_cycles` (over the runs that
returned; None if none did), `runs_returned` of `runs`, and the largest multiplier with the
session's own 95 % interval. Per condition: medians over seeds with 95 % percentile-bootstrap
intervals over seeds (host_learner.evaluation.statistics.median_ci). A session that fails (a non-zero
exit, e.g. "the section states do not vary") is counted and listed with its message, never
dropped silently.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import machine
from bench.feedback_study import _numbers, _seeds, condition_of, feedback_args, loop_tag, run_jobs
from host_learner.evaluation.statistics import median_ci

BABBLE_S = 300.0
REFINEMENTS = 10  #: g2p air perturb's default, the paper's
RUNS = 30  #: of the default 50, to fit the study in about 25 min on 2 workers


@dataclass(frozen=True)
class PerturbJob:
    """One `g2p air perturb` session of the study."""

    seed: int
    delay_ms: float | None  #: None: open loop
    babble_s: float = BABBLE_S
    refinements: int = REFINEMENTS
    runs: int = RUNS
    study: str = "perturb"

    @property
    def condition(self) -> str:
        return condition_of(self.delay_ms)

    @property
    def name(self) -> str:
        return f"perturb-{loop_tag(self.delay_ms)}-s{self.seed}"

    def argv(self, connection: list[str], root: Path) -> list[str]:
        return [sys.executable, "-m", "host_learner.cli", "air", "perturb", *connection,
                "--session", str(root / self.name), "--seed", str(self.seed),
                "--babble-s", f"{self.babble_s:g}", "--refinements", str(self.refinements),
                "--runs", str(self.runs), *feedback_args(self.delay_ms), "--quiet", "--json"]

    def numbers(self, summary: dict[str, Any]) -> dict[str, Any]:
        """What the study keeps of the session's summary."""
        stability = summary["stability"]
        return {key: summary[key] for key in (
            "runs_returned", "return_cycles", "median_return_cycles", "max_return_cycles",
            "median_pre_strike_deviation_deg", "median_peak_deviation_deg",
            "runs_strike_detected", "refinement_mse_deg2")} | {
            "runs_struck": summary["runs"],
            "max_multiplier": stability["max_multiplier"],
            "max_multiplier_ci": stability["max_multiplier_ci"],
            "max_multiplier_phase_pct": stability["max_multiplier_phase_pct"],
            "median_multiplier": stability["median_multiplier"],
            "stable": stability["stable"]}


def plan(seeds: list[int], delays: list[float], **settings: Any) -> list[PerturbJob]:
    """One session per seed and condition (open loop, then each delay), seed by seed."""
    return [PerturbJob(seed, delay, **settings) for seed in seeds for delay in (None, *delays)]


def summarise(sessions: list[dict[str, Any]], failed: list[dict[str, Any]],
              conditions: list[str]) -> dict[str, Any]:
    """Per condition: the sessions that ran and failed; the median over seeds of the
    sessions' median return time (those with a run that returned) and the runs returned
    of those struck; the median over seeds of the largest multiplier, of its interval's
    bounds, and how many sessions were stable. A median over no session is None."""
    def ci(values: list[float]) -> dict[str, Any] | None:
        return median_ci(values) if values else None

    out: dict[str, Any] = {}
    for condition in conditions:
        ran = sorted((s for s in sessions if s["condition"] == condition), key=lambda s: s["seed"])
        lost = sorted(f["name"] for f in failed if f["condition"] == condition)
        times = [s["median_return_cycles"] for s in ran if s["median_return_cycles"] is not None]
        out[condition] = {
            "sessions": len(ran) + len(lost), "sessions_ran": len(ran),
            "sessions_failed": lost,
            "sessions_with_a_return": len(times),
            "median_return_cycles": ci(times),
            "runs_returned": sum(s["runs_returned"] for s in ran),
            "runs_struck": sum(s["runs_struck"] for s in ran),
            "max_multiplier": ci([s["max_multiplier"] for s in ran]),
            "max_multiplier_ci_low": ci([s["max_multiplier_ci"][0] for s in ran]),
            "max_multiplier_ci_high": ci([s["max_multiplier_ci"][1] for s in ran]),
            "sessions_stable": sum(bool(s["stable"]) for s in ran),
        }
    return out


def figure(result: dict[str, Any], path: Path) -> None:
    """Two panels, one point per session and the median over seeds with its 95 % interval
    per condition: the session's median return time (a session with no run back drawn
    above the axis' top, as "none"), and its largest multiplier with the session's interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    medians = result["medians"]
    conditions = ["open", *(f"feedback {d:g} ms" for d in result["plan"]["delays_ms"])]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    sessions = result["sessions"]
    top = max([s["median_return_cycles"] or 0.0 for s in sessions] + [1.0]) * 1.15
    for c, condition in enumerate(conditions):
        ran = [s for s in sessions if s["condition"] == condition]
        jitter = (np.arange(len(ran)) - (len(ran) - 1) / 2) * 0.03
        back = [s["median_return_cycles"] for s in ran]
        axes[0].scatter(c + jitter, [top if b is None else b for b in back], s=14,
                        color=[f"C{c}" if b is not None else "grey" for b in back], zorder=2)
        lam = np.array([s["max_multiplier"] for s in ran])
        low, high = np.array([s["max_multiplier_ci"] for s in ran]).T
        axes[1].errorbar(c + jitter, lam, yerr=[lam - low, high - lam], fmt="o", ms=3.5,
                         color=f"C{c}", elinewidth=0.8, alpha=0.8, zorder=2)
        for ax, cell in ((axes[0], medians[condition]["median_return_cycles"]),
                         (axes[1], medians[condition]["max_multiplier"])):
            if cell is not None:
                ax.errorbar(c + 0.3, cell["median"], yerr=[[cell["median"] - cell["ci95"][0]],
                                                            [cell["ci95"][1] - cell["median"]]],
                            fmt="s", ms=6, capsize=4, color="black", zorder=3)
    for ax in axes:
        ax.set_xticks(range(len(conditions)), [c.replace("feedback ", "feedback\n") for c in conditions])
        ax.set_xlim(-0.5, len(conditions) - 0.3)
    axes[0].axhline(top, color="grey", lw=0.5, ls=":")
    axes[0].text(-0.45, top, "none back", va="bottom", fontsize=8, color="grey")
    axes[0].set_ylabel("median return time of the session (cycles)")
    axes[0].set_title("Return to within 1° after the strike")
    axes[1].axhline(1.0, color="red", lw=0.8)
    axes[1].set_ylabel("largest Floquet multiplier (session's 95 % interval)")
    axes[1].set_title("Largest multiplier over the cycle, cycles 12–20")
    plan = result["plan"]
    fig.suptitle(f"Strikes, open vs closed loop, simulated rig: seeds {plan['seeds'][0]}–"
                 f"{plan['seeds'][-1]}, {plan['runs']} runs each; black: median over seeds "
                 "with 95 % bootstrap interval", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.feedback_perturb_study",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=_seeds, default=_seeds("2001-2010"), help="FIRST-LAST")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--delays", type=_numbers, default=[0.0, 50.0, 100.0],
                        help="injected delays of the feedback runs, ms")
    parser.add_argument("--out", type=Path, default=Path("docs/results/feedback-perturb-study.json"))
    parser.add_argument("--figure", type=Path, default=None,
                        help="draw the sessions and medians there (a PNG)")
    parser.add_argument("--from", dest="source", type=Path, default=None,
                        help="run nothing: draw --figure from this study's JSON")
    args = parser.parse_args(argv)
    if args.source is not None:
        if args.figure is None:
            parser.error("--from needs --figure")
        figure(json.loads(args.source.read_text()), args.figure)
        return 0
    jobs = plan(args.seeds, args.delays)
    conditions = list(dict.fromkeys(job.condition for job in jobs))
    t0 = time.monotonic()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    failed: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="feedback-perturb-study-") as tmp:
        sessions = run_jobs(jobs, args.workers, Path(tmp), failed)
    result = {
        "plan": {"seeds": args.seeds, "delays_ms": args.delays, "babble_s": BABBLE_S,
                 "refinements": REFINEMENTS, "runs": RUNS,
                 "gains": "pid (P 4, I 5 /s, D 0.05 s)",
                 "perturb_defaults": "impulse 0.05 N·s at 0° ± 45°, last 8 ticks of cycle 9, "
                                     "20 cycles, window 12–20, tolerance 1°, bootstrap 1000",
                 "sessions": len(jobs), "workers": args.workers},
        "commit": commit, "machine": machine(), "wall_s": time.monotonic() - t0,
        "medians": summarise(sessions, failed, conditions),
        "failed": sorted(failed, key=lambda f: f["name"]),
        "sessions": sorted(sessions, key=lambda s: (s["delay_ms"] is not None,
                                                     s["delay_ms"] or 0.0, s["seed"])),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    if args.figure is not None:
        figure(result, args.figure)
    print(f"{args.out}: {len(sessions)} of {len(jobs)} sessions ran, {len(failed)} failed, "
          f"in {result['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
