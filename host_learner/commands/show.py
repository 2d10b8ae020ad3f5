"""`g2p show SESSION`: one treadmill session's attempt table (the one `g2p treadmill`
prints as it goes), with its legend and headline numbers; --json for the numbers."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("show", description=__doc__)
    parser.add_argument("session", type=Path, help="a treadmill session folder")
    parser.add_argument("--json", action="store_true",
                        help="print the summary and every attempt as one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from host_learner.attempt_table import HEADER, format_row, legend
    from host_learner.report.summary import treadmill_summary
    from host_learner.session_index import attempt_records, open_treadmill, state_of

    session = open_treadmill(args.session)
    summary = treadmill_summary(session)
    records = attempt_records(session)
    if args.json:
        print(json.dumps({"summary": summary, "state": state_of(summary),
                          "attempts": [r.to_dict() for r in records]}, indent=1, sort_keys=True))
        return 0
    crossed = (f"crossed at attempt {summary['crossed_at']}" if summary["crossed_at"]
               else "not crossed")
    best = ("-" if summary["best_reward_mm"] is None else
            f"{summary['best_reward_mm']:.1f} mm (attempt {summary['best_attempt']})")
    print(f"session {session.name}: seed {session.seed}, {state_of(summary)}, "
          f"{summary['attempts']} attempts, {crossed}, best {best}")
    if not records:
        print("no attempts yet")
        return 0
    for line in [*legend(summary["threshold_mm"]), HEADER]:
        print(line)
    for record in records:
        print(format_row(record))
    for label, replay in summary["replay"].items():
        reward = "-" if replay["reward_mm"] is None else f"{replay['reward_mm']:.1f} mm"
        print(f"replay {label} (map {replay['map_version']}): {reward}")
    return 0
