"""`g2p pull --pi EP (RUN … | --session NAME) [--out DIR] [--force]`: copy runs from the
daemon's journal to this computer.

Every run the daemon made stays in its journal on the Pi (docs/journal.md) until
retention removes it (only fetched runs are removed). `pull` fetches runs over the same
protocol as any client (`list_runs`, then `fetch` in chunks) and writes each as a
session keeps its runs, `RUN_ID.csv` and `RUN_ID.json` (docs/sessions.md), so that
`g2p export`, `g2p train-map` and a session's `runs/` folder take them: a run a crashed
laptop never fetched, or every run of a session (`--session NAME`: the runs whose
run_id begins `NAME-`) for a session folder lost on the laptop.

Everything is checked before anything is written: every named run must be in the
journal and finished, and no file it would write may exist (`--force` replaces them).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.errors import LearnerError
from host_learner.progress import Reporter


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("pull", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_args(parser)
    parser.add_argument("runs", nargs="*", metavar="RUN", help="run_ids to copy")
    parser.add_argument("--session", metavar="NAME",
                        help="copy every run whose run_id begins NAME- (a session's folder name)")
    parser.add_argument("--out", type=Path,
                        help="folder to write into (default: ./NAME-runs with --session, else .)")
    parser.add_argument("--force", action="store_true", help="replace files that exist")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.set_defaults(func=run)


def chosen(journal: list[dict[str, Any]], names: list[str], session: str | None) -> list[str]:
    """The run_ids to copy, in the journal's order; a LearnerError names a run the journal
    does not hold, one still running, or a session with no run."""
    known = {r["run_id"]: r for r in journal}
    missing = [name for name in names if name not in known]
    if missing:
        extra = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise LearnerError(f"run {missing[0]!r} is not in the daemon's journal{extra}: "
                           "`g2p status` lists the recent runs")
    ids = list(dict.fromkeys(names))
    if session is not None:
        ids += [r["run_id"] for r in journal
                if r["run_id"].startswith(f"{session}-") and r["run_id"] not in ids]
        if not ids:
            raise LearnerError(f"--session {session}: the journal holds no run named {session}-…")
    running = [run_id for run_id in ids if known[run_id]["state"] == "running"]
    if running:
        raise LearnerError(f"run {running[0]} is still running: pull it once it has ended")
    return ids


def run(args: argparse.Namespace) -> int:
    if not args.runs and args.session is None:
        raise LearnerError("name the runs to copy, or --session NAME")
    from host_learner.session import write_run

    out: Path = args.out or (Path(f"{args.session}-runs") if args.session else Path("."))
    if out.exists() and not out.is_dir():
        raise LearnerError(f"--out: {out} is not a folder")
    reporter = Reporter(quiet=args.quiet or args.json)
    with connect(args) as client:
        ids = chosen(client.list_runs(), args.runs, args.session)
        taken = [out / f"{run_id}{suffix}" for run_id in ids for suffix in (".csv", ".json")
                 if (out / f"{run_id}{suffix}").exists()]
        if taken and not args.force:
            raise LearnerError(f"--out: {taken[0]} exists (give --force to replace it)")
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for i, run_id in enumerate(ids, 1):
            result = client.fetch(run_id)
            written.append(str(write_run(out, run_id, result.columns, result.summary)))
            reporter.bar("pull", i, len(ids))
    if args.json:
        print(json.dumps({"out": str(out), "runs": ids, "files": written}))
    else:
        print(f"pulled {len(ids)} run(s) into {out}")
    return 0
