"""`g2p lag-scan SESSION`: measure the rig's activation-to-kinematics lag from a session.

Fits an inverse map to the session's attempts alone at each lag from 0 to --max-lag
ticks and prints the test R² of each; the best (the largest lag within 0.01 of the top
R²) is the value to pass as --lag-ticks to new sessions on that rig (docs/learner.md).
The session needs a few attempts (a babble alone cannot show the lag).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from host_learner.errors import LearnerError
from host_learner.map_config import DEFAULT_LAG_TICKS
from host_learner.session import Session
from protocol.cli_args import non_negative_int, seed_int


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "lag-scan",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("session", type=Path, help="a session with attempts (g2p treadmill)")
    parser.add_argument("--max-lag", type=non_negative_int, default=5,
                        help="largest lag tried, ticks (default %(default)s)")
    parser.add_argument("--seed", type=seed_int, default=0,
                        help="split and initial-weight seed (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.max_lag < 0:
        raise LearnerError(f"--max-lag must be ≥ 0, got {args.max_lag}")
    session = Session.open(args.session)
    attempts = [e for e in session.events() if e["kind"] == "attempt"]
    if not attempts:
        raise LearnerError(f"{session.events_path}: no attempts yet; the lag shows only in attempts")
    from host_learner.lag_scan import R2_TOLERANCE, best_lag, scan_lags  # imports torch
    from host_learner.treadmill import TreadmillConfig

    config = TreadmillConfig.from_dict(session.meta["config"])
    logs = [session.load_run(e["run_id"])[0] for e in attempts]
    report = (lambda fit: None) if args.json else (
        lambda fit: print(f"  lag {fit.lag_ticks}: test R² {fit.r2:.4f}  (MSE {fit.test_mse:.5f}, "
                          f"{fit.epochs} epochs, {fit.n_samples} samples)", flush=True))
    if not args.json:
        print(f"{session.root}: {len(attempts)} attempts, lags 0–{args.max_lag} ticks")
    fits = scan_lags(logs, config.rate_hz, range(args.max_lag + 1), drop_fraction=config.drop_fraction,
                     config=config.map, seed=args.seed, on_lag=report)
    best = best_lag(fits)
    if args.json:
        print(json.dumps({"session": str(session.root), "attempts": len(attempts),
                          "session_lag_ticks": config.lag_ticks, "best_lag_ticks": best.lag_ticks,
                          "r2_tolerance": R2_TOLERANCE, "fits": [asdict(fit) for fit in fits]}))
    else:
        print(f"best: lag {best.lag_ticks} ticks, the largest within {R2_TOLERANCE} of the top R² "
              f"(this session used {config.lag_ticks}; the learner's default is {DEFAULT_LAG_TICKS})")
    return 0
