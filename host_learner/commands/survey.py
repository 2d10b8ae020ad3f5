"""`g2p reward-survey`: how often random feature vectors cross the threshold with a fixed
map (host_learner/reward_survey.py; the calibration check of docs/calibration.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from host_learner.commands.out_path import refuse_existing
from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.commands.treadmill import add_cycle_args
from host_learner.cycle_shape import CYCLE_OPTIONS
from host_learner.progress import Reporter
from host_learner.session import Session
from host_learner.settings import from_args
from protocol.cli_args import positive_int, seed_int


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "reward-survey",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_rig_args(parser)
    parser.add_argument(
        "--session", type=Path, required=True, help="a session with a babble-only map (from g2p babble)"
    )
    parser.add_argument("--attempts", "-n", dest="attempts", type=positive_int, default=200,
                        help="attempts (default %(default)s)")
    parser.add_argument("--seed", type=seed_int, default=0,
                        help="seed of the random features (default %(default)s)")
    parser.add_argument("--out", type=Path, help="write the figures as JSON here")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    add_cycle_args(parser, inherit=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # scipy and torch are imported here, not at start-up, so `g2p --help` stays quick
    from host_learner.reward_survey import reward_survey
    from host_learner.treadmill_config import TreadmillConfig

    refuse_existing(args.out, args.force)
    session = Session.open(args.session)
    shape = from_args(TreadmillConfig.from_dict(session.meta["config"]).cycle, args, CYCLE_OPTIONS)
    args.resume_command = ["g2p", *args.argv]  # the same command re-fetches the runs done
    with connect(args) as client:
        figures = reward_survey(client, session, shape, n=args.attempts, seed=args.seed,
                                reporter=Reporter())
    text = json.dumps(figures, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0
