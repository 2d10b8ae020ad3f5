"""`g2p sweep all --plan FILE`: every experiment of an evaluation plan, each a session on a
simulated rig of its own seed, `--workers` at a time; then the evaluation's summary.

    g2p sweep all --plan docs/results/plan.toml --out evaluation/     the whole plan
    g2p sweep all --plan docs/results/plan.toml --out evaluation/ --only 'treadmill/*'

The plan's format: docs/evaluation.md. Running the same command again keeps every finished
job (a failed one too: it is counted; --retry-failed runs it again) and resumes a session
left unfinished. The jobs of one folder run at one commit (--allow-changed to mix). Writes
<out>/evaluation.json (medians with 95 % bootstrap intervals, failures counted) and
<out>/figures/ (Fig. 4a and 4b per treadmill entry, the arms side by side) and
<out>/evaluation.md (its tables), and prints one line per entry (--markdown: the tables).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from protocol.cli_args import positive_int


def register(experiments: Any) -> None:
    parser = experiments.add_parser("all", help="every experiment of an evaluation plan",
                                    description=__doc__,
                                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plan", type=Path, required=True, help="the plan, a TOML file (docs/evaluation.md)")
    parser.add_argument("--out", type=Path, help="evaluation folder (default evaluations/<plan's name>)")
    parser.add_argument("--workers", type=positive_int, help="jobs at a time (default: the cores)")
    parser.add_argument("--only", action="append", default=[], metavar="PATTERN",
                        help="run only the entries matching this shell pattern (repeatable; "
                             "the summary still covers the whole plan)")
    parser.add_argument("--retry-failed", action="store_true", help="run failed jobs again")
    parser.add_argument("--allow-changed", action="store_true",
                        help="add jobs at another commit than those already run")
    parser.add_argument("--dry-run", action="store_true",
                        help="list the jobs that would run, and run none")
    parser.add_argument("--json", action="store_true", help="print the evaluation's summary as JSON")
    parser.add_argument("--markdown", action="store_true",
                        help="print the summary's tables as Markdown (also written to <out>/evaluation.md)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from host_learner.evaluation.plan import read_plan
    from host_learner.evaluation.runner import check_commit, read_result, run_jobs
    from host_learner.evaluation.summary import evaluation_summary
    from protocol.files import write_atomic
    from protocol.versions import code_commit

    plan = read_plan(args.plan)
    root = args.out or Path("evaluations") / args.plan.stem
    chosen = plan.only(args.only)
    recorded = {job.name: read_result(root, job) for job in plan.jobs}
    todo = [job for job in chosen if recorded[job.name] is None
            or (args.retry_failed and recorded[job.name].exit != 0)]  # type: ignore[union-attr]
    if args.dry_run:
        for job in todo:
            print(f"{job.name}: g2p {' '.join(job.command)} --seed {job.seed} {' '.join(job.args)}"
                  + "".join(f" [rig {k}={v}]" for k, v in job.rig))
        print(f"{len(todo)} of {len(chosen)} jobs to run", file=sys.stderr)
        return 0
    if todo:  # summarising finished jobs again is no new measurement: any commit may
        check_commit([r for r in recorded.values() if r is not None], code_commit(), args.allow_changed)
        _check_rigs({job.rig for job in todo})
    workers = min(args.workers or os.cpu_count() or 1, max(1, len(todo)))
    root.mkdir(parents=True, exist_ok=True)
    if not args.quiet:
        print(f"evaluation {root}: {len(todo)} of {len(chosen)} jobs to run on {workers} workers",
              file=sys.stderr)
    from tqdm import tqdm

    t0 = time.monotonic()
    failures = 0
    with tqdm(total=len(todo), desc="evaluation", unit="job", disable=args.quiet or None,
              file=sys.stderr) as bar:
        plain = not args.quiet and not sys.stderr.isatty()  # a log: a line per job

        def arrived(result: Any) -> None:
            nonlocal failures
            failures += result.exit != 0
            status = f"{result.job.name}: {'ok' if result.exit == 0 else 'failed'} {result.wall_s:.0f} s"
            bar.set_postfix_str(status)
            bar.update()
            if plain:
                print(f"[{bar.n}/{len(todo)}] {status}", file=sys.stderr, flush=True)
        run_jobs(root, todo, workers=workers, on_result=arrived)
    wall = time.monotonic() - t0
    summary = evaluation_summary(root, plan, wall if todo else None)
    write_atomic(root / "evaluation.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    from host_learner.evaluation.figures import write_figures

    figures = write_figures(root, plan, summary)
    from host_learner.evaluation.tables import markdown

    tables = markdown(summary)
    write_atomic(root / "evaluation.md", tables)
    if args.json:
        print(json.dumps(summary, indent=1, sort_keys=True))
    elif args.markdown:
        print(tables, end="")
    else:
        for name, entry in summary["entries"].items():
            print(entry_line(name, entry))
        print(f"summary: {root / 'evaluation.json'}")
        if figures:
            print(f"figures: {figures[0].parent} ({len(figures)})")
    if failures:
        print(f"{failures} of {len(todo)} jobs failed (counted in the summary; --retry-failed "
              "runs them again)", file=sys.stderr)
    return 0


#: The number each command's line shows.
HEADLINES = {"treadmill": "best_reward_mm", "air single": "mse_change_pct",
             "air generalize": "median_percent_difference", "air track": None,
             "air coverage": "share_near_limits", "perturb": "median_return_cycles"}


def entry_line(name: str, entry: dict[str, Any]) -> str:
    """`name: finished F/N (failed X) headline median [low, high]`."""
    total = len(entry["seeds"])
    text = f"{name}: {entry['finished']}/{total} finished"
    if entry["failed"]:
        text += f", {len(entry['failed'])} failed"
    key = HEADLINES.get(" ".join(entry["command"]))
    number = entry["numbers"].get(key) if key else None
    if number and number.get("median") is not None:
        text += f"; {key} {number['median']:.4g}"
        if number["ci95"] is not None:
            text += f" [{number['ci95'][0]:.4g}, {number['ci95'][1]:.4g}]"
    return text


def _check_rigs(rigs: set[tuple[tuple[str, str], ...]]) -> None:
    """Every distinct rig of the jobs asked of the simulated daemon's own check first, so a
    bad parameter is one line before any job runs."""
    from host_learner.errors import LearnerError
    from host_learner.local_daemon import LocalDaemon

    for rig in sorted(rigs):
        if rig:
            try:
                LocalDaemon.check_rig(dict(rig))
            except LearnerError as exc:
                raise LearnerError(f"plan: rig {dict(rig)}: {exc}") from None
