"""`g2p bringup --pi EP`: a new rig from unboxed to ready for experiments, in one pass.

    g2p bringup --pi @/run/g2p/ready.json [--session DIR] [--babble-s 300] [--probes 10] [--yes]

Steps (each printed as it starts; docs/bringup.md):

1. devices: one second at idle tension; every sensor must read. In a terminal, bring-up
   then offers `g2p jog` on the same daemon, to look at each tendon before the sweeps.
2. calibrate: zero, tendon directions and the joint range (as `g2p calibrate`), written
   into the daemon's config.
3. restart: the daemon loads its config only at start: restart it (on the Pi,
   `sudo systemctl restart g2p-pi`); bring-up waits until it serves the new calibration.
4. babble: a short babble in the air and map 0, as `g2p babble` (a session of kind
   `babble` in DIR, which a treadmill session may reuse with --babble-session).
5. probes: random cycles through map 0 on the belt, in both cycle directions.
6. lag: the lag whose pairing a map explains best on the probes (as `g2p lag-scan`).
7. directions: which cycle direction drove the belt further (and whether the learner's
   default is it); a belt counting backwards, or a foot off the belt, is said.
8. write: the lag into the daemon's config (`[calibration] lag_ticks`); it applies, and
   every experiment takes it as its default, after the next restart.

DIR holds the babble session, the probes' runs (`probes/`) and `bringup.json`, every
step's result. `--skip-calibrate` starts at step 4 (a rig calibrated before).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from host_learner.bringup import check_devices
from host_learner.client import RigUnavailable
from host_learner.commands.calibrate import BABBLE_MAX, MARGIN_DEG, SWEEP_S, Runner
from host_learner.commands.calibrate import measure as measure_calibration
from host_learner.commands.rig_args import add_rig_args, add_yes_arg, connect, connection_argv
from host_learner.errors import LearnerError
from host_learner.operator import Operator
from host_learner.progress import Reporter
from protocol.cli_args import positive_float, positive_int, seed_int

#: How a lab restarts its daemon (docs/deploy.md).
RESTART_HOW = "from the checkout: make restart PI=user@host; on the Pi: sudo systemctl restart g2p-pi"
STEPS = ("devices", "calibrate", "restart", "babble", "probes", "lag", "directions", "write")
MAX_LAG_TICKS = 5  #: the largest lag the scan tries, ticks (g2p lag-scan's default)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("bringup", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_args(parser)
    parser.add_argument("--session", type=Path,
                        help="folder for the bring-up's runs and results (default "
                             "sessions/bringup-<time>)")
    parser.add_argument("--babble-s", type=positive_float, default=300.0,
                        help="babbling duration, s (default %(default)s, the paper's: the babble "
                             "is then one a treadmill session reuses)")
    parser.add_argument("--probes", type=positive_int, default=10,
                        help="probe attempts in each cycle direction (default %(default)s)")
    parser.add_argument("--seed", type=seed_int, default=0,
                        help="seed of the babble and the probes (default %(default)s)")
    parser.add_argument("--skip-calibrate", action="store_true",
                        help="start at the babble: the rig's calibration is already loaded")
    parser.add_argument("--restart-timeout-s", type=positive_float, default=600.0,
                        help="how long to wait for the restarted daemon, s (default %(default)s)")
    add_yes_arg(parser)
    parser.add_argument("--json", action="store_true", help="print bringup.json's object at the end")
    parser.set_defaults(func=run)


def step(k: int, what: str) -> None:
    print(f"[{k}/{len(STEPS)}] {STEPS[k - 1]}: {what}", file=sys.stderr, flush=True)


def check_start(args: argparse.Namespace, hello: dict[str, Any]) -> Path:
    """Everything that would stop the bring-up half-way, checked before anything moves; the
    folder to create."""
    from host_learner.commands.air_common import session_root

    calibration = hello.get("calibration")
    if calibration is None or not calibration["config_file"]:
        raise LearnerError("the daemon was started without --config, so it cannot keep what "
                           "bring-up measures: restart it with --config FILE (docs/daemon.md)")
    if hello.get("estopped"):
        raise LearnerError("the daemon's e-stop is latched: clear it (g2p status shows why) first")
    if not args.yes and not sys.stdin.isatty():
        raise LearnerError("bring-up asks the operator to hold the leg and restart the daemon: "
                           "run it in a terminal, or pass --yes")
    return session_root(args, "bringup")


def wait_for_restart(args: argparse.Namespace, written: dict[str, list[float]]) -> dict[str, Any]:
    """Ask for the daemon's restart, then poll until a daemon answers whose hello carries
    the range just written (its new config); the hello reply."""
    if args.yes:
        print(f"restart the daemon now so that it loads the calibration ({RESTART_HOW}); waiting "
              f"up to {args.restart_timeout_s:g} s", file=sys.stderr, flush=True)
    else:
        input(f"Restart the daemon so that it loads the calibration ({RESTART_HOW}), then press "
              "Enter… ")
    deadline = time.monotonic() + args.restart_timeout_s
    while True:
        try:
            with connect(args, retries=0) as client:
                hello = client.hello()
            limits = (hello.get("calibration") or {}).get("joint_limits_deg")
            if limits is not None and all(
                    abs(a - b) < 0.01 for j in ("hip", "knee") for a, b in zip(limits[j], written[j],
                                                                              strict=True)):
                return hello
        except (RigUnavailable, LearnerError, OSError):
            pass  # not back yet (or its ready file is being rewritten)
        if time.monotonic() > deadline:
            raise LearnerError(f"no daemon with the new calibration answered within "
                               f"{args.restart_timeout_s:g} s: restart it, then run g2p bringup "
                               "--skip-calibrate")
        time.sleep(1.0)


def run(args: argparse.Namespace) -> int:
    results: dict[str, Any] = {}
    with connect(args) as client:
        hello = client.hello()
        root = check_start(args, hello)
        operator = Operator.for_rig(hello, yes=args.yes)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        step(1, "one second at idle tension")
        results["devices"] = devices = check_devices(client, hello, f"bringup-{stamp}-devices")
        print("  " + ", ".join(f"{k} {v}" for k, v in devices.items()), file=sys.stderr)
        if not args.yes and input("Jog the motors first (g2p jog)? [y/N] ").strip().lower() == "y":
            from host_learner.cli import main

            main(["jog", *connection_argv(args)])
        if not args.skip_calibrate:
            step(2, "zero, tendon directions, joint range")
            operator.place("air")
            if not args.yes:
                input("Hold the leg at its zero posture (thigh and shank straight down), then "
                      "press Enter… ")
            runner = Runner(client, float(hello["rate_hz"]), float(hello["activation_min"]))
            cal = measure_calibration(runner, min(BABBLE_MAX, float(hello["activation_max"])),
                                      SWEEP_S, MARGIN_DEG)
            client.request("write_calibration", {"zero_deg": cal.zero_deg, "flip": cal.flip,
                                                 "limits_deg": cal.limits_deg,
                                                 "range_deg": cal.range_deg})
            results["calibrate"] = asdict(cal)
            for line in cal.warnings:
                print(f"  warning: {line}", file=sys.stderr)
    if not args.skip_calibrate:
        step(3, "the daemon loads its config at start")
        hello = wait_for_restart(args, results["calibrate"]["range_deg"])
    with connect(args) as client:
        results.update(measure_on_belt(args, client, hello, root, operator))
    (root / "bringup.json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    if args.json:
        print(json.dumps(results, sort_keys=True))
    else:
        print(f"lag {results['lag']['lag_ticks']} ticks; {results['directions']['verdict']}")
        print(f"bring-up: {root}")
    return 0 if results["directions"]["ok"] else 1


def measure_on_belt(args: argparse.Namespace, client: Any, hello: dict[str, Any], root: Path,
                    operator: Operator) -> dict[str, Any]:
    """Steps 4–8: babble and map 0, probes, lag, directions, the lag written."""
    from host_learner.bringup import Probe, direction_verdict, probe_features, probe_shapes
    from host_learner.lag_scan import best_lag, scan_lags
    from host_learner.run_sources import LiveRuns, RunRequest
    from host_learner.session import write_run
    from host_learner.trajectory import JointRange, attempt_activations
    from host_learner.treadmill import live_experiment
    from host_learner.treadmill_config import TreadmillConfig
    from host_learner.treadmill_session import SessionRequest, open_treadmill_session

    step(4, f"{args.babble_s:g} s of babbling in the air and map 0")
    config = TreadmillConfig(babble_s=args.babble_s)
    session, config = open_treadmill_session(
        SessionRequest(root=root, config=config, seed=args.seed, kind="babble"), hello)
    reporter = Reporter()
    live_experiment(client, session, config, reporter, operator).babble()
    babble_map = next(e for e in session.events() if e["kind"] == "babble_map")
    joint_range = JointRange.from_dict(babble_map["joint_range"])
    inverse_map = session.load_map(0)
    step(5, f"{args.probes} random cycles in each direction on the belt")
    (root / "probes").mkdir()
    # a probe is a run like any other: the operator asked first, the scene and noise seed sent
    runs = LiveRuns(client, session, rate_hz=config.rate_hz,
                    max_fault_retries=config.max_fault_retries, reporter=reporter, operator=operator)
    probes, logs = [], []
    features = probe_features(args.seed, config.search.low, config.search.high, args.probes)
    for shape in probe_shapes():
        for k, f in enumerate(features):
            run_id = f"{session.name}-{shape.direction}-{k:03d}"  # within MAX_SESSION_NAME's room
            acts = attempt_activations(f, inverse_map, joint_range, config.rate_hz, config.cycles, shape)
            result = runs.run(RunRequest(k, run_id, acts, "treadmill", retry=False,
                                         name=f"probe {run_id}")).result
            if result.state != "complete":
                raise LearnerError(f"probe {run_id} ended {result.state}: {result.summary.get('message')}")
            write_run(root / "probes", run_id, result.columns, result.summary)
            probes.append(Probe(run_id, shape.direction, result.reward_mm))
            logs.append(result.columns)
            reporter.line(f"  {run_id}: belt {result.reward_mm:+.1f} mm")
    step(6, f"the pairing a map explains best, lags 0–{MAX_LAG_TICKS}")
    fits = scan_lags(logs, config.rate_hz, range(MAX_LAG_TICKS + 1),
                     drop_fraction=config.drop_fraction, config=config.map, seed=args.seed)
    best = best_lag(fits)
    print("  " + ", ".join(f"lag {f.lag_ticks}: R² {f.r2:.3f}" for f in fits), file=sys.stderr)
    step(7, "which way the cycles drove the belt")
    from host_learner.cycle_shape import CycleShape

    verdict = direction_verdict(probes, CycleShape().direction)
    print(f"  {verdict['verdict']}", file=sys.stderr)
    step(8, f"lag {best.lag_ticks} ticks into the daemon's config")
    written = client.request("write_calibration", {"lag_ticks": best.lag_ticks})
    print(f"  wrote {written['config']}; applies {written['applies']}", file=sys.stderr)
    return {"babble_session": str(session.root), "probes": [asdict(p) for p in probes],
            "lag": {"lag_ticks": best.lag_ticks, "fits": [asdict(f) for f in fits]},
            "directions": verdict, "written": written}
