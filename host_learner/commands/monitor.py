"""`g2p monitor --pi EP [--json]`: a live view of the daemon's telemetry stream (`--json`:
one object per line, for scripts).

Telemetry is best effort: the view counts what it missed (`seq` gaps). Stop with Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from host_learner.client import RigUnavailable
from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.errors import LearnerError
from protocol.cli_args import positive_float
from protocol.telemetry import TelemetrySubscriber


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("monitor")
    add_rig_args(parser)
    parser.add_argument("--duration-s", "--duration", dest="duration", type=positive_float,
                        help="stop after this many seconds")
    parser.add_argument("--lines", action="store_true",
                        help="print one line per message instead of redrawing one line")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object per line: each telemetry message's body with "
                             "`missed`, or {\"status\": …} between runs")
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
    """Print telemetry as it comes; between runs, ask the daemon how it is once a second
    (which also notices a daemon that has died: its heartbeats stop within 1.5 s)."""
    with connect(args, retries=0) as client:
        endpoint = client.hello()["telemetry_endpoint"]
        sub = TelemetrySubscriber(endpoint, client.keys)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        redraw = sys.stdout.isatty() and not args.lines and not args.json
        last_shown = ""
        try:
            print(f"telemetry from {endpoint} (Ctrl-C to stop)",
                  file=sys.stderr if args.json else sys.stdout, flush=True)
            while deadline is None or time.monotonic() < deadline:
                env = sub.receive(timeout_s=1.0)
                if env is not None:
                    sample = {**env.body, "missed": sub.missed}
                    text = json_line(sample) if args.json else format_sample(env.body, sub.missed)
                else:
                    try:
                        status = client.status()
                    except RigUnavailable as exc:
                        raise LearnerError(f"the daemon stopped answering: {exc}") from None
                    text = json_line({"status": status}) if args.json else format_status(status)
                    if text == last_shown:
                        continue
                last_shown = text
                print(f"\r{text}\033[K" if redraw else text, end="" if redraw else "\n", flush=True)
        except KeyboardInterrupt:
            pass
        finally:
            sub.close()
            if redraw:
                print()
    return 0


def json_line(obj: dict[str, Any]) -> str:
    """One object as a line of JSON (numpy scalars and arrays as numbers and lists)."""
    return json.dumps(obj, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v))


def format_status(status: dict[str, Any]) -> str:
    """The line shown while no telemetry arrives (between runs)."""
    if status["state"] == "running":
        return f"run {status['current_run']} running (no telemetry yet)"
    reason = f" ({status['estop_reason']})" if status["state"] == "estopped" else ""
    return f"{status['state']}{reason}: no run; outputs {status['outputs']}"
