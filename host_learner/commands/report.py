"""`g2p report PATH`: PNG figures, one self-contained HTML page and the headline numbers of a
session or a sweep.

    g2p report sessions/run-A           figures in sessions/run-A/figures/, sessions/run-A/report.html
    g2p report sweeps/paper --json      the same for a sweep, and its numbers as JSON on stdout
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("report",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, help="a session folder or a sweep folder")
    parser.add_argument("--json", action="store_true", help="print the numbers as one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from host_learner.report import write_report

    rendered, page = write_report(args.path)
    if args.json:
        print(json.dumps(rendered.to_json(page), indent=1, sort_keys=True, default=str))
    else:
        for row in rendered.headline:
            print(f"{row.label}: {row.value}")
        for note in rendered.notes:
            print(note)
        print(f"report: {page}")
    return 0
