"""`g2p monitor --pi EP`: a live view of the daemon's telemetry stream.

Telemetry is best effort: the view counts what it missed (`seq` gaps). Stop with Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from host_learner.client import load_client_keys
from host_learner.commands.rig_args import add_rig_args, connect
from protocol.telemetry import TelemetrySubscriber


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("monitor", help="live view of the telemetry stream")
    add_rig_args(parser)
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--lines", action="store_true",
                        help="print one line per message instead of redrawing one line")
    parser.set_defaults(func=run)


def format_sample(body: dict[str, Any], missed: int) -> str:
    if "hip_deg" not in body:
        return f"run {body['run_id']} {body['state']}"
    power = sum(body["power_w"])
    return (f"run {body['run_id']:<24} {body['state']:<9} tick {body['tick'] + 1:>6}/"
            f"{body['n_ticks']:<6} hip {body['hip_deg']:7.2f}° knee {body['knee_deg']:7.2f}° "
            f"belt {body['treadmill_mm']:8.1f} mm power {power:6.2f} W "
            f"late {body['lateness_ms']:5.2f} ms missed {missed}")


def run(args: argparse.Namespace) -> int:
    with connect(args) as client:
        endpoint = client.hello()["telemetry_endpoint"]
    keys = None if args.insecure else load_client_keys(args.keys, args.pi_key)
    sub = TelemetrySubscriber(endpoint, keys)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    redraw = sys.stdout.isatty() and not args.lines
    try:
        print(f"telemetry from {endpoint} (Ctrl-C to stop)", flush=True)
        while deadline is None or time.monotonic() < deadline:
            env = sub.receive(timeout_s=0.5)
            if env is None:
                continue
            text = format_sample(env.body, sub.missed)
            print(f"\r{text}" if redraw else text, end="" if redraw else "\n", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sub.close()
        if redraw:
            print()
    return 0
