"""`g2p sessions [DIR]`: the sessions under DIR (default sessions/) with their headline
numbers: seed, attempts, the attempt that crossed the threshold, the best reward and the
state (running: not finished, still going or stopped and resumable; finished; failed: the
exploration ran out without crossing). Sweeps' runs are listed too."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("sessions", description=__doc__)
    parser.add_argument("dir", type=Path, nargs="?", default=Path("sessions"),
                        help="folder to look in (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the list as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from host_learner.session_index import find_sessions, format_headlines, headline

    rows = [headline(root) for root in find_sessions(args.dir)]
    if args.json:
        print(json.dumps(rows, indent=1, sort_keys=True))
    elif not rows:
        print(f"no sessions under {args.dir}")
    else:
        print("\n".join(format_headlines(rows)))
    return 0
