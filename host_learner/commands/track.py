"""`g2p track`: point-to-point and non-cyclical tracking in the air from trajectory files.

    g2p track --pi EP                                   both shipped trajectories
    g2p track --pi EP --trajectory my.g2pt --repeats 3  a lab's own file (format: docs/air.md)

Babbles, trains the babble-only map and runs each trajectory open loop `--repeats` times.
A posture outside the rig's joint limits is refused before anything runs; one outside the
babbling range (known after the babble) is reported with its distance.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.air.config import TrackSettings
from host_learner.air.waypoints import check_within, load
from host_learner.commands.air_common import (
    add_air_args,
    air_config,
    experiment_settings,
    joint_limits_arg,
    limits_from_args,
    run_experiment,
)
from host_learner.commands.rig_args import add_rig_args
from host_learner.errors import LearnerError
from host_learner.rig_defaults import rig_joint_limits
from host_learner.settings import add_options

SHIPPED = Path(__file__).resolve().parent.parent / "air" / "trajectories"
DEFAULT_FILES = (SHIPPED / "point_to_point.g2pt", SHIPPED / "non_cyclical.g2pt")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("track",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_args(parser)
    add_air_args(parser, features=False)
    joint_limits_arg(parser)
    parser.add_argument("--trajectory", type=Path, action="append",
                        help="a trajectory file (repeatable; default: the shipped point-to-point "
                             "and non-cyclical ones)")
    add_options(parser, TrackSettings, ("repeats",))
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = air_config(args)
    given_limits = limits_from_args(args)
    files = args.trajectory or list(DEFAULT_FILES)
    trajectories = [load(path) for path in files]
    from host_learner.air.tracking import trajectory_label

    labels = [trajectory_label(w) for w in trajectories]
    if len(set(labels)) != len(labels):
        raise LearnerError(f"--trajectory: two files share the name {labels} (run_ids come from it)")

    def within_limits(settings: TrackSettings, hello: dict[str, Any]) -> None:
        """Every posture inside --joint-limits, else the rig's calibrated range, else the
        simulated rig's; checked before the session is made."""
        limits = given_limits if args.joint_limits is not None else (
            rig_joint_limits(hello) or given_limits)
        lows, highs = np.array(limits).T
        problems = [p for w in trajectories for p in check_within(w, lows, highs,
                                                                  "outside the joint limits")]
        if problems:
            extra = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise LearnerError(problems[0] + extra)

    if args.joint_limits is not None:  # known now: refused before connecting
        within_limits(TrackSettings(), {})
    resolved = tuple(str(Path(f).resolve()) for f in files)
    settings = experiment_settings(args, TrackSettings(trajectories=resolved), ("repeats",))
    return run_experiment(args, config, "track", settings, within_limits)
