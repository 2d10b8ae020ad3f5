"""Open loop against closed loop in simulation (issue #29): the perturbation part.

    python -m bench.feedback_perturb_study [--seeds 2001-2010] [--workers 2] [--delays 0,50,100]
                                           [--out docs/results/feedback-perturb-study.json]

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
intervals over seeds (bench.feedback_study.median_ci). A session that fails (a non-zero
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

from bench.common import machine
from bench.feedback_study import _numbers, _seeds, median_ci, run_jobs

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
        return "open" if self.delay_ms is None else f"feedback {self.delay_ms:g} ms"

    @property
    def name(self) -> str:
        loop = "open" if self.delay_ms is None else f"fb{self.delay_ms:g}"
        return f"perturb-{loop}-s{self.seed}"

    def argv(self, connection: list[str], root: Path) -> list[str]:
        feedback = [] if self.delay_ms is None else ["--feedback", "pid", "--delay-ms",
                                                     f"{self.delay_ms:g}"]
        return [sys.executable, "-m", "host_learner.cli", "air", "perturb", *connection,
                "--session", str(root / self.name), "--seed", str(self.seed),
                "--babble-s", f"{self.babble_s:g}", "--refinements", str(self.refinements),
                "--runs", str(self.runs), *feedback, "--quiet", "--json"]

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.feedback_perturb_study",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=_seeds, default=_seeds("2001-2010"), help="FIRST-LAST")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--delays", type=_numbers, default=[0.0, 50.0, 100.0],
                        help="injected delays of the feedback runs, ms")
    parser.add_argument("--out", type=Path, default=Path("docs/results/feedback-perturb-study.json"))
    args = parser.parse_args(argv)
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
    print(f"{args.out}: {len(sessions)} of {len(jobs)} sessions ran, {len(failed)} failed, "
          f"in {result['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
