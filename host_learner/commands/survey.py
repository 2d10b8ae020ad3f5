"""`g2p reward-survey`: how often random feature vectors cross the threshold with a fixed map.

This is the calibration check of the simulated rig (docs/calibration.md): with the
babble-only map, uniform random features in [0.1, 1] should cross 64 mm in a few
per cent of attempts, and good attempts should reach hundreds of mm — then the
paper's threshold and σ schedule mean on the simulated rig what they meant on
the real one. The map is not refined between attempts.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.client import scene_option
from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.commands.treadmill import add_cycle_args, cycle_from_args
from host_learner.errors import LearnerError
from host_learner.progress import Reporter
from host_learner.session import Session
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
    parser.add_argument("-n", type=positive_int, default=200, help="attempts (default %(default)s)")
    parser.add_argument("--seed", type=seed_int, default=0,
                        help="seed of the random features (default %(default)s)")
    parser.add_argument("--out", type=Path, help="write the figures as JSON here")
    add_cycle_args(parser, inherit=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # scipy and torch are imported here, not at start-up, so `g2p --help` stays quick
    from host_learner.search import N_FEATURES, SearchConfig
    from host_learner.trajectory import JointRange, attempt_activations
    from host_learner.treadmill import TreadmillConfig

    session = Session.open(args.session)
    config = TreadmillConfig.from_dict(session.meta["config"])
    shape = cycle_from_args(args, config.cycle)
    inverse_map = session.load_map(0)
    babble_map = next((e for e in session.events() if e["kind"] == "babble_map"), None)
    if babble_map is None:
        raise LearnerError(f"{session.events_path}: no babble-only map in this session")
    joint_range = JointRange.from_dict(babble_map["joint_range"])
    search = SearchConfig()
    rng = np.random.default_rng(args.seed)
    report = Reporter()
    rewards, powers = [], []
    # run_ids are fixed by session and seed: the same command re-fetches the runs already done
    args.resume_command = ["g2p", *args.argv]
    with connect(args) as client:
        options = scene_option(client.hello()["features"], config.scene)
        for i in range(args.n):
            features = rng.uniform(search.low, search.high, N_FEATURES)
            acts = attempt_activations(features, inverse_map, joint_range, config.rate_hz, config.cycles,
                                       shape)
            result = client.run(f"{session.name}-survey{args.seed}-{i:04d}", acts, options=options)
            rewards.append(result.reward_mm)
            powers.append(result.mean_power_w)
            report.bar("survey", i + 1, args.n)
    r = np.asarray(rewards)
    figures = {
        "n": args.n,
        "seed": args.seed,
        "threshold_mm": search.threshold_mm,
        "crossing_fraction": float(np.mean(r >= search.threshold_mm)),
        "reward_mm_quantiles": {q: float(np.percentile(r, q)) for q in (5, 25, 50, 75, 95)},
        "reward_mm_max": float(r.max()),
        "reward_mm_min": float(r.min()),
        "mean_power_w_median": float(np.median(powers)),
        "cycle": shape.to_dict(),
        "rig": session.meta["hello"].get("rig"),
        "rig_config_hash": session.meta["hello"].get("rig_config_hash"),
    }
    text = json.dumps(figures, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0
