"""`g2p demo`: a full G2P treadmill session against a simulated daemon started here.

The daemon (`g2p-pi serve --rig sim --clock virtual`) gets fresh CURVE keys in a
temporary folder, binds a free loopback port and is stopped on every exit path
(success, error, Ctrl-C, SIGTERM). The session is kept under sessions/, with its report
(figures/ and report.html).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from host_learner.client import RigClient
from host_learner.commands.treadmill import add_session_args, print_outcome, run_session
from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.progress import Reporter
from host_learner.treadmill_session import default_root

#: The demo session seed unless --seed is given (why this one: docs/calibration.md).
DEFAULT_SEED = 5


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("demo",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_session_args(parser, seed_help=f"session seed (default {DEFAULT_SEED}, fixed so that demos "
                                       "are comparable; docs/calibration.md)")
    parser.add_argument("--rig", default="sim", help="rig of the local daemon (default sim)")
    parser.set_defaults(func=run, babble_only=False)


def run(args: argparse.Namespace) -> int:
    if args.seed is None:
        args.seed = DEFAULT_SEED
        fixed = True
    else:
        fixed = False
    if args.session is None:
        args.session = default_root("demo")
    reporter = Reporter(quiet=args.quiet)
    if fixed and not args.resume:  # a resumed session keeps the seed it was made with
        reporter.line(f"seed {DEFAULT_SEED}: the demo's fixed seed (--seed N for another)")
    t0 = time.monotonic()
    # Ctrl-C and SIGTERM (a KeyboardInterrupt, host_learner.cli) abort the run in flight,
    # then leave these blocks, which stop the daemon.
    with tempfile.TemporaryDirectory(prefix="g2p-demo-") as tmp:
        keys = KeySet.create(Path(tmp))
        reporter.line(f"starting a simulated daemon (rig {args.rig}, virtual clock)")
        with LocalDaemon.start(Path(tmp), keys, rig=args.rig, clock="virtual") as daemon:
            reporter.line(f"daemon at {daemon.endpoint} (CURVE on)")
            with RigClient(daemon.endpoint, keys.client_keys()) as client:
                session = run_session(client, args, reporter)
    print_outcome(args, session, wall_s=round(time.monotonic() - t0, 1))
    return 0
