"""`g2p sweep treadmill`: N independent treadmill sessions on simulated rigs, in parallel.

    g2p sweep treadmill --runs 15 --seed 101 --out sweeps/paper        a local process pool
    g2p sweep treadmill --runs 15 --seed 101 --out sweeps/paper --scheduler tcp://head:8786

Run k has seed S + k and runs against a simulated daemon of its own (virtual clock), so
each run is a pure function of (settings, seed). Running the same command again resumes
the sweep: finished runs are kept, unfinished ones continue from their session. The
session settings are those of `g2p treadmill`; `--rig-param KEY=VALUE` (or `--sim-param`)
sets a parameter of the simulated rig, passed to its daemon as text, which reads its type
(docs/sim.md). With --scheduler the runs go to a Dask
distributed cluster (`pip install 'g2p-rig[cluster]'`; dask-jobqueue can start one on
SLURM or PBS), whose workers need this package installed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from host_learner.commands import sweep_all
from host_learner.commands.treadmill import add_search_args, config_from_args
from host_learner.errors import LearnerError
from protocol.cli_args import key_value, positive_float, positive_int, seed_int
from protocol.versions import code_commit


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("sweep",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    experiments = parser.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    treadmill = experiments.add_parser("treadmill", help="the treadmill experiment", description=__doc__,
                                       formatter_class=argparse.RawDescriptionHelpFormatter)
    treadmill.add_argument("--runs", type=positive_int, required=True, help="number of sessions")
    treadmill.add_argument("--seed", type=seed_int, required=True, help="seed of the first session")
    treadmill.add_argument("--out", type=Path, help="sweep folder (default sweeps/treadmill-<seed>-<runs>)")
    treadmill.add_argument("--workers", type=positive_int,
                           help="local processes (default: the cores, at most --runs)")
    treadmill.add_argument("--scheduler", metavar="ADDRESS",
                           help="Dask scheduler address (e.g. tcp://host:8786) instead of a local pool")
    treadmill.add_argument("--connect-timeout-s", "--connect-timeout", dest="connect_timeout",
                           type=positive_float, default=5.0, metavar="S",
                           help="seconds to wait for the Dask scheduler (default %(default)s)")
    treadmill.add_argument("--rig-param", "--sim-param", dest="rig_params", type=key_value,
                           action="append", default=[], metavar="KEY=VALUE",
                           help="set a parameter of the simulated rig, e.g. belt_friction_n=0.45 or "
                                "solver_iterations=100 (repeatable; the daemon checks its type and "
                                "range, docs/sim.md)")
    treadmill.add_argument("--allow-changed", action="store_true",
                           help="resume a sweep begun at another commit of the code")
    treadmill.add_argument("--no-run-reports", action="store_true",
                           help="skip each run's own report (the sweep's report is still written)")
    treadmill.add_argument("--json", action="store_true", help="print the sweep's numbers as JSON")
    add_search_args(treadmill)
    treadmill.set_defaults(func=run)
    sweep_all.register(experiments)


def rig_overrides(items: list[tuple[str, str]]) -> dict[str, str]:
    """The --rig-param items as KEY → VALUE text, checked by the daemon's own `g2p-pi check`
    (the host does not import the simulated rig); a refusal is one LearnerError line."""
    from host_learner.local_daemon import LocalDaemon

    params = dict(items)
    if params:
        LocalDaemon.check_rig(params)
    return params


def run(args: argparse.Namespace) -> int:
    from host_learner.report import write_report
    from host_learner.sweep import (
        SweepPlan,
        connect_dask,
        create_sweep,
        open_sweep,
        run_dask,
        run_local,
        write_sweep_summary,
    )
    from host_learner.sweep_worker import run_treadmill

    if args.workers is not None and args.scheduler:
        raise LearnerError("--workers sizes the local pool; with --scheduler the cluster decides")
    if args.seed + args.runs - 1 > 2**32 - 1:
        raise LearnerError(f"--seed {args.seed} --runs {args.runs}: run k has seed {args.seed} + k, "
                           f"and the last would pass the largest seed, {2**32 - 1}")
    config = config_from_args(args)
    plan = SweepPlan("treadmill", args.seed, args.runs, config.to_dict(), rig_overrides(args.rig_params),
                     code_commit())
    root = args.out or Path("sweeps") / f"treadmill-{args.seed}-{args.runs}"
    resuming = open_sweep(root, plan, allow_changed=args.allow_changed)
    specs = plan.specs(root, report=not args.no_run_reports)
    if args.scheduler:  # connects (or fails) before anything is created
        client = connect_dask(args.scheduler, args.connect_timeout)
        where = f"Dask scheduler {args.scheduler}"
        outcomes = run_dask(client, specs, run_treadmill)
    else:
        workers = min(args.workers or os.cpu_count() or 1, args.runs)
        where = f"{workers} local processes"
        outcomes = run_local(specs, run_treadmill, workers)
    create_sweep(root, plan)
    if not args.quiet:
        print(f"sweep {root}: {args.runs} runs from seed {args.seed} on {where}"
              + (" (resuming)" if resuming else ""), file=sys.stderr)
    t0 = time.monotonic()
    summaries, failures = [], []
    from tqdm import tqdm

    with tqdm(total=args.runs, desc="sweep", unit="run", disable=args.quiet or None,
              file=sys.stderr) as bar:
        for spec, summary, error in outcomes:
            if summary is not None:
                summaries.append(summary)
                write_sweep_summary(root, plan, summaries, None)
                bar.set_postfix_str(f"{summary['session']}: best {summary['best_reward_mm']:.1f} mm")
            else:
                failures.append(f"{Path(spec.session_dir).name}: {error}")
            bar.update()
    wall = time.monotonic() - t0
    write_sweep_summary(root, plan, summaries, wall if not failures and not resuming else None)
    rendered, page = write_report(root)
    if args.json:
        print(json.dumps(rendered.to_json(page), indent=1, sort_keys=True, default=str))
    else:
        for row in rendered.headline:
            print(f"{row.label}: {row.value}")
        print(f"report: {page}")
    if failures:
        raise LearnerError(f"{len(failures)} of {args.runs} runs failed (run the same command to "
                           f"retry them): {'; '.join(failures)}")
    return 0
