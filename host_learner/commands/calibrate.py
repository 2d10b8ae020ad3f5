"""`g2p calibrate --pi EP`: zero the joints, check the tendon routing, find the joint range.

Three steps, each a few short runs through the daemon (so its safety limits and journal
apply), then one `write_calibration` request (docs/protocol.md §14) that writes the
results into the daemon's config, with a backup, for its next start:

1. zero: the user holds the leg at its zero posture; one second at idle tension; the
   mean angles are the zero (the hardware rig's encoder offsets absorb them).
2. directions: each motor alone ramps to `--tension`; the joints must move the way the
   paper's routing says (anticlockwise positive: M0 hip −, knee +; M1 hip +; M2 hip −,
   knee −). A joint that every motor moves the wrong way has its encoder counting
   backwards: its direction is flipped, which fixes the sign convention the learner's
   cycle direction depends on. A single motor against the others is reported.
3. range: each motor and each pair ramps slowly to `--tension` (default: the babble's
   maximum, so that the range found is the one babbling reaches) and back; the extremes
   reached become the joint range the experiments place their trajectories in
   (`[calibration]`, advertised in hello) and, widened by `--margin-deg`, the soft
   limits. An extreme still moving at the top of its ramp is a range that tension
   reached, not a stop of the joint: it is reported as a warning.

A daemon without a config file cannot keep a calibration: the command refuses before
moving anything (unless `--dry-run`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from host_learner.client import RigClient, RunFailed
from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.errors import LearnerError
from host_learner.progress import Reporter
from protocol.columns import FLAG_HIP_INVALID, FLAG_KNEE_INVALID

JOINTS = ("hip", "knee")
#: expected sign of each joint's motion when motor M0, M1, M2 pulls (anticlockwise positive)
ROUTING: dict[str, tuple[int, int, int]] = {"hip": (-1, 1, -1), "knee": (1, 0, -1)}
MIN_MOVE_DEG = 2.0  #: a smaller change does not count as a motion when checking directions
#: The babble's highest activation (host_learner/babble.py draws in [LOW, 1]): the default
#: tension of the sweeps, capped by the daemon's clamp.
BABBLE_MAX = 1.0
SWEEP_S = 3.0  #: default duration of each sweep's ramp up (and down), s
MARGIN_DEG = 5.0  #: default margin of the soft limits beyond the range reached, degrees
#: An extreme counts as a stop when, over the last STALL_SHARE of its ramp, the joint moved
#: less than STALL_SHARE × STALL_RATIO of the sweep's whole excursion (a joint pulled
#: against a spring or gravity keeps moving in proportion, about STALL_SHARE of it) and
#: less than STALL_MIN_DEG.
STALL_SHARE = 0.1
STALL_RATIO = 0.3
STALL_MIN_DEG = 1.0


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("calibrate")
    add_rig_args(parser)
    parser.add_argument("--tension", type=float,
                        help=f"activation reached by the checks and sweeps, [0, 1] (default: the "
                             f"babble's maximum, {BABBLE_MAX:g}, within the daemon's clamp)")
    parser.add_argument("--sweep-s", type=float, default=SWEEP_S,
                        help="duration of each sweep's ramp up (and down), s (default %(default)s)")
    parser.add_argument("--margin-deg", type=float, default=MARGIN_DEG,
                        help="soft limits = range reached ± this, degrees (default %(default)s)")
    parser.add_argument("--yes", action="store_true",
                        help="do not wait for Enter: the leg is already at its zero posture")
    parser.add_argument("--dry-run", action="store_true", help="measure and report; write nothing")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


@dataclass
class Calibration:
    """What the three steps measured, in the daemon's current calibration (degrees)."""

    zero_deg: dict[str, float]
    moved_deg: list[dict[str, float]]  #: per motor: joint change when it alone pulled
    flip: dict[str, bool]
    limits_deg: dict[str, list[float]]
    range_deg: dict[str, list[float]]  #: the extremes reached, without the margin
    warnings: list[str] = field(default_factory=list)


def check_args(args: argparse.Namespace, hello: dict[str, Any]) -> float:
    """The tension within the daemon's band, or a LearnerError naming the option or what the
    daemon lacks; checked before anything moves."""
    low, high = float(hello["activation_min"]), float(hello["activation_max"])
    tension = min(BABBLE_MAX, high) if args.tension is None else args.tension
    calibration = hello.get("calibration")
    if not args.dry_run and calibration is not None and not calibration["config_file"]:
        raise LearnerError("the daemon was started without --config, so it has no file to keep a "
                           "calibration in: restart it with --config FILE (its [rig] table naming "
                           "the rig), or measure only with --dry-run")
    if not low < tension <= high:
        raise LearnerError(f"--tension {args.tension}: must be above the idle tension {low} "
                           f"and at most {high}")
    if not args.sweep_s > 0:
        raise LearnerError(f"--sweep-s {args.sweep_s}: must be positive")
    if not args.margin_deg >= 0:
        raise LearnerError(f"--margin-deg {args.margin_deg}: must be zero or positive")
    if hello.get("estopped"):
        raise LearnerError("the daemon's e-stop is latched: clear it (g2p status shows why) first")
    return float(tension)


class Runner:
    """Short runs with unique ids; returns the (hip, knee) angles of the valid ticks."""

    def __init__(self, client: RigClient, rate_hz: float, idle: float,
                 reporter: Reporter | None = None) -> None:
        self.client = client
        self.reporter = reporter or Reporter()
        self.rate_hz = rate_hz
        self.idle = idle
        now = time.time()  # to the millisecond: two calibrations a second apart stay apart
        self.stamp = time.strftime("%Y%m%dT%H%M%S", time.localtime(now)) + f"{int(now * 1000) % 1000:03d}"

    def ticks(self, seconds: float) -> int:
        return max(2, round(seconds * self.rate_hz))

    def angles(self, name: str, activations: np.ndarray) -> np.ndarray:
        run_id = f"calibrate-{self.stamp}-{name}"
        try:
            result = self.client.run(run_id, activations,
                                     progress=lambda done, total: self.reporter.bar(name, done, total))
        except RunFailed as exc:
            raise LearnerError(f"calibration run {name} refused: {exc}") from None
        if result.state != "complete":
            raise LearnerError(f"calibration run {name} ended {result.state}: "
                               f"{result.summary.get('message')}")
        cols = result.columns
        valid = (cols["flags"] & (FLAG_HIP_INVALID | FLAG_KNEE_INVALID)) == 0
        return np.column_stack([cols["hip_deg"], cols["knee_deg"]])[valid]


def ramp(n_hold: int, n_ramp: int, idle: float, tension: float, motors: tuple[int, ...],
         back: bool) -> np.ndarray:
    """Idle for n_hold ticks, then `motors` ramp to `tension` over n_ramp (and back if asked)."""
    up = np.linspace(idle, tension, n_ramp)
    profile = np.concatenate([np.full(n_hold, idle), up, up[::-1] if back else np.full(n_hold, tension)])
    acts = np.full((len(profile), 3), idle)
    for m in motors:
        acts[:, m] = profile
    return acts


def measure(runner: Runner, tension: float, sweep_s: float, margin_deg: float) -> Calibration:
    idle = runner.idle
    zero_rows = runner.angles("zero", np.full((runner.ticks(1.0), 3), idle))
    zero = zero_rows[len(zero_rows) // 2:].mean(axis=0)
    seen = [zero_rows]
    moved = []
    n_hold, n_ramp = runner.ticks(0.5), runner.ticks(1.0)
    for m in range(3):
        rows = runner.angles(f"m{m}", ramp(n_hold, n_ramp, idle, tension, (m,), back=False))
        seen.append(rows)
        k = max(2, runner.ticks(0.3))
        moved.append(dict(zip(JOINTS, (rows[-k:].mean(axis=0) - rows[:k].mean(axis=0)).tolist(),
                              strict=True)))
    flip, warnings = decide_directions(moved)
    n_sweep = runner.ticks(sweep_s)
    sweeps = []
    for motors in [*((m,) for m in range(3)), *itertools.combinations(range(3), 2)]:
        name = "sweep-" + "".join(f"m{m}" for m in motors)
        sweeps.append(runner.angles(name, ramp(n_hold, n_sweep, idle, tension, motors, back=True)))
    every = np.concatenate([*seen, *sweeps])
    reached = {j: [float(every[:, i].min()), float(every[:, i].max())] for i, j in enumerate(JOINTS)}
    limits = {j: [low - margin_deg, high + margin_deg] for j, (low, high) in reached.items()}
    warnings += unstopped_extremes(sweeps, n_hold, n_sweep, reached, tension)
    return Calibration(dict(zip(JOINTS, zero.tolist(), strict=True)), moved, flip, limits,
                       reached, warnings)


def unstopped_extremes(sweeps: list[np.ndarray], n_hold: int, n_ramp: int,
                       reached: dict[str, list[float]], tension: float) -> list[str]:
    """A warning for each end of a joint's range that no sweep reached at a stop: in the
    sweep that went furthest that way, the joint was still moving over the last
    STALL_SHARE of the ramp (rows are the sweep's valid ticks, n_hold idle ticks, then
    n_ramp rising)."""
    warnings = []
    top = n_hold + n_ramp
    tail = max(2, round(STALL_SHARE * n_ramp))
    for i, joint in enumerate(JOINTS):
        for end in ("lower", "upper"):
            furthest = [s[:top, i].min() if end == "lower" else s[:top, i].max() for s in sweeps]
            best = int(np.argmin(furthest) if end == "lower" else np.argmax(furthest))
            rising = sweeps[best][:top, i]
            excursion = float(rising.max() - rising.min())
            moved_late = abs(float(rising[-1] - rising[-tail]))
            if moved_late >= max(STALL_MIN_DEG, STALL_SHARE * STALL_RATIO * excursion):
                value = reached[joint][0 if end == "lower" else 1]
                warnings.append(f"the {joint}'s {end} end ({value:.1f}°) was still moving "
                                f"{moved_late:.1f}° over the top of its sweep: no stop was reached, "
                                f"so the range is what tension {tension:g} reaches (babbling goes "
                                f"to {BABBLE_MAX:g}: raise --tension)")
    return warnings


def decide_directions(moved: list[dict[str, float]]) -> tuple[dict[str, bool], list[str]]:
    """Flip a joint whose motions disagree with the routing overall; warn about single motors."""
    flip: dict[str, bool] = {}
    warnings: list[str] = []
    for joint in JOINTS:
        expected = ROUTING[joint]
        counted = [(m, expected[m], moved[m][joint]) for m in range(3)
                   if expected[m] and abs(moved[m][joint]) >= MIN_MOVE_DEG]
        if not counted:
            raise LearnerError(f"no motor moved the {joint} by {MIN_MOVE_DEG}° or more: is the motor "
                               "supply on (hardware e-stop released) and are the tendons attached?")
        agreement = sum(sign * delta for _, sign, delta in counted)
        flip[joint] = agreement < 0
        for m, sign, delta in counted:
            if (sign * delta < 0) != flip[joint]:
                way = "anticlockwise (+)" if sign > 0 else "clockwise (−)"
                warnings.append(f"m{m} moved the {joint} {delta:+.1f}° where the routing says {way}: "
                                f"check its tendon, or the {joint} was at its stop")
    return flip, warnings


def report(args: argparse.Namespace, cal: Calibration, written: dict[str, Any] | None) -> None:
    if args.json:
        print(json.dumps({"zero_deg": cal.zero_deg, "moved_deg": cal.moved_deg, "flip": cal.flip,
                          "limits_deg": cal.limits_deg, "range_deg": cal.range_deg,
                          "warnings": cal.warnings, "written": written}))
        return
    print(f"zero     hip {cal.zero_deg['hip']:+.2f}°, knee {cal.zero_deg['knee']:+.2f}° "
          "(read at the zero posture)")
    for m, moved in enumerate(cal.moved_deg):
        print(f"m{m}       hip {moved['hip']:+6.1f}°, knee {moved['knee']:+6.1f}°")
    for joint in JOINTS:
        (r0, r1), (l0, l1) = cal.range_deg[joint], cal.limits_deg[joint]
        print(f"{joint:<8} encoder direction {'FLIPPED' if cal.flip[joint] else 'as routed'}; "
              f"reached {r0:.1f}..{r1:.1f}°, soft limits {l0:.1f}..{l1:.1f}° "
              f"(±{args.margin_deg:g}°)")
    for line in cal.warnings:
        print(f"warning: {line}")
    if written is None:
        print("dry run: nothing written")
        return
    for key, value in written["written"].items():
        print(f"note     {value}" if isinstance(value, str) else f"wrote    {key} = {value}")
    print(f"config   {written['config']} (backup {written['backup']}); applies {written['applies']}")


def run(args: argparse.Namespace) -> int:
    with connect(args) as client:
        hello = client.hello()
        tension = check_args(args, hello)
        if not args.yes:
            if not sys.stdin.isatty():
                raise LearnerError("hold the leg at its zero posture and confirm: run in a terminal, "
                                   "or pass --yes")
            input("Hold the leg at its zero posture (thigh and shank straight down), "
                  "then press Enter… ")
        runner = Runner(client, float(hello["rate_hz"]), float(hello["activation_min"]))
        cal = measure(runner, tension, args.sweep_s, args.margin_deg)
        written = None
        if not args.dry_run:
            try:
                written = client.request("write_calibration", {
                    "zero_deg": cal.zero_deg, "flip": cal.flip, "limits_deg": cal.limits_deg,
                    "range_deg": cal.range_deg})
            except RunFailed as exc:
                raise LearnerError(f"the daemon did not write the calibration: {exc}") from None
    report(args, cal, written)
    return 0
