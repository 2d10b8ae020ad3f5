"""`g2p lag-scan SESSION`: measure the rig's activation-to-kinematics lag from a session.

Fits an inverse map to the session's movements through a map alone (a treadmill session's
attempts, an air session's runs but its babble) at each lag from 0 to --max-lag
ticks and prints the test R² of each; the best (the largest lag within 0.01 of the top
R²) is the value to pass as --lag-ticks to new sessions on that rig (docs/learner.md).
The session needs a few such runs (a babble alone cannot show the lag).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from host_learner.air.config import AirConfig
from host_learner.errors import LearnerError
from host_learner.map_config import DEFAULT_LAG_TICKS
from host_learner.recording import base_run_id
from host_learner.session import Session
from host_learner.treadmill_config import TreadmillConfig
from protocol.cli_args import non_negative_int, seed_int


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "lag-scan",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("session", type=Path, help="a session with attempts (g2p treadmill)")
    parser.add_argument("--max-lag-ticks", "--max-lag", dest="max_lag", type=non_negative_int,
                        default=5,
                        help="largest lag tried, ticks (default %(default)s)")
    parser.add_argument("--seed", type=seed_int, default=0,
                        help="split and initial-weight seed (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    session = Session.open_recorded(args.session)
    config, run_ids = _movements(session)
    if not run_ids:
        raise LearnerError(f"{session.events_path}: no movements through a map yet (attempts, or "
                           "an air experiment's runs); the lag shows only in those")
    from host_learner.lag_scan import R2_TOLERANCE, best_lag, scan_lags  # imports torch

    logs = [session.load_run(run_id)[0] for run_id in run_ids]
    report = (lambda fit: None) if args.json else (
        lambda fit: print(f"  lag {fit.lag_ticks}: test R² {fit.r2:.4f}  (MSE {fit.test_mse:.5f}, "
                          f"{fit.epochs} epochs, {fit.n_samples} samples)", flush=True))
    if not args.json:
        print(f"{session.root}: {len(run_ids)} runs through a map, lags 0–{args.max_lag} ticks")
    fits = scan_lags(logs, config.rate_hz, range(args.max_lag + 1), drop_fraction=config.drop_fraction,
                     config=config.map, seed=args.seed, on_lag=report)
    best = best_lag(fits)
    if args.json:
        print(json.dumps({"session": str(session.root), "attempts": len(run_ids),
                          "session_lag_ticks": config.lag_ticks, "best_lag_ticks": best.lag_ticks,
                          "r2_tolerance": R2_TOLERANCE, "fits": [asdict(fit) for fit in fits]}))
    else:
        print(f"best: lag {best.lag_ticks} ticks, the largest within {R2_TOLERANCE} of the top R² "
              f"(this session used {config.lag_ticks}; the learner's default is {DEFAULT_LAG_TICKS})")
    return 0


def _movements(session: Session) -> tuple[TreadmillConfig | AirConfig, list[str]]:
    """The session's recorded settings and the run_ids of its runs through a map: a
    treadmill session's attempts, an air session's runs other than its babble."""
    events = session.events()
    if session.kind in ("treadmill", "babble"):
        return (TreadmillConfig.from_dict(session.meta["config"]),
                [e["run_id"] for e in events if e["kind"] == "attempt"])
    return (AirConfig.from_dict(session.meta["config"]),
            [e["run_id"] for e in events
             if e["kind"] == "air_run" and not base_run_id(e["run_id"]).endswith("-babble")])
