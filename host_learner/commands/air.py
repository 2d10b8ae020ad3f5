"""`g2p air single|generalize|coverage|track|perturb`: movements in the air on a rig with an `air` scene.

    g2p air single     --pi EP [--replicates 50]   Task A: one trajectory, 5 attempts, refined after each
    g2p air generalize --pi EP                     Task B: refine over 30 trajectories, test 30 unseen
    g2p air coverage   --pi EP                     where babbling goes against a task's cycles (Fig. 6)
    g2p air track      --pi EP                     point-to-point and non-cyclical tracking
    g2p air perturb    --pi EP [--runs 50]         strike the limb mid-movement (also `g2p perturb`)

Each writes a session folder with its runs, `figures/*.png` and `summary.json`.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from host_learner.air.config import (
    AirConfig,
    CoverageSettings,
    GeneralizeSettings,
    SingleSettings,
)
from host_learner.commands.air_common import (
    add_air_args,
    air_config,
    experiment_settings,
    joint_limits_arg,
    limits_from_args,
    run_experiment,
)
from host_learner.commands.rig_args import add_rig_args
from host_learner.settings import add_options

SINGLE_OPTIONS = ("replicates", "attempts", "trajectory", "shared_babble", "error")
GENERALIZE_OPTIONS = ("train", "test")


def register(subparsers: Any) -> None:
    air = subparsers.add_parser("air", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    tasks = air.add_subparsers(dest="air_command", required=True, metavar="TASK")
    single = tasks.add_parser("single", help="Task A: one trajectory refined over 5 attempts")
    add_rig_args(single)
    add_air_args(single)
    add_options(single, SingleSettings, SINGLE_OPTIONS)
    single.set_defaults(func=run_single)
    general = tasks.add_parser("generalize", help="Task B: refined vs babble-only map on unseen "
                                                  "trajectories")
    add_rig_args(general)
    add_air_args(general)
    add_options(general, GeneralizeSettings, GENERALIZE_OPTIONS)
    general.set_defaults(func=run_generalize)
    cover = tasks.add_parser("coverage", help="babbling joint-angle coverage against a task's cycles")
    add_rig_args(cover)
    add_air_args(cover, base=replace(AirConfig(), cycles=15))
    joint_limits_arg(cover)
    cover.set_defaults(func=run_coverage)
    from host_learner.cli import Subcommands
    from host_learner.commands import perturb, track

    track.register(Subcommands(tasks, {"track": "point-to-point and non-cyclical tracking"}))
    perturb.register(Subcommands(tasks, {"perturb": "strike the limb mid-movement: return time "
                                                    "and Floquet multipliers"}))


def run_single(args: argparse.Namespace) -> int:
    """Task A."""
    return run_experiment(args, air_config(args), "air-single",
                          experiment_settings(args, SingleSettings(), SINGLE_OPTIONS))


def run_generalize(args: argparse.Namespace) -> int:
    """Task B."""
    return run_experiment(args, air_config(args), "air-generalize",
                          experiment_settings(args, GeneralizeSettings(), GENERALIZE_OPTIONS))


def run_coverage(args: argparse.Namespace) -> int:
    """Babbling coverage against the joint limits."""
    return run_experiment(args, air_config(args), "coverage",
                          CoverageSettings(joint_limits_deg=limits_from_args(args)))
