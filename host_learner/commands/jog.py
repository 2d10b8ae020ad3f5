"""`g2p jog --pi EP`: drive the three activations from the keyboard, watching the joint angles.

Keys (one press = one `--step`):

    q / a   M0 up / down        w / s   M1 up / down        e / d   M2 up / down
    space   every motor back to idle tension

Any other key, Ctrl-C, or losing the daemon stops: the current run is aborted (outputs
back to idle tension) and jog exits. The motors are driven by chained runs of
`--chunk-s` seconds at the current activations, so a laptop that vanishes leaves them
pulling for at most that long: the daemon ends the run and idles them by itself.
Activations stay within the daemon's band and at most `--max`.
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import termios
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO

import numpy as np

from host_learner.client import RigClient, RigUnavailable, RunFailed
from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.errors import LearnerError
from protocol.telemetry import TelemetrySubscriber

#: key → (motor, direction of the step)
KEYS: dict[str, tuple[int, int]] = {"q": (0, 1), "a": (0, -1), "w": (1, 1), "s": (1, -1),
                                     "e": (2, 1), "d": (2, -1)}


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("jog")
    add_rig_args(parser)
    parser.add_argument("--step", type=float, default=0.05,
                        help="activation change per key press (default %(default)s)")
    parser.add_argument("--max", type=float, default=0.6,
                        help="highest activation jog will ask for, [0, 1] (default %(default)s)")
    parser.add_argument("--chunk-s", type=float, default=0.5,
                        help="length of each chained run, s (default %(default)s)")
    parser.set_defaults(func=run)


@contextmanager
def raw_terminal(fd: int) -> Iterator[None]:
    """Single key presses without echo; Ctrl-C arrives as the byte 0x03."""
    saved = termios.tcgetattr(fd)
    try:
        tty.setraw(fd)
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


class Jog:
    """The activations, the run in flight and the view."""

    def __init__(self, client: RigClient, hello: dict[str, Any], args: argparse.Namespace,
                 out: TextIO) -> None:
        self.client = client
        self.low = float(hello["activation_min"])
        self.high = min(float(hello["activation_max"]), args.max)
        self.step = args.step
        self.ticks = max(2, round(args.chunk_s * float(hello["rate_hz"])))
        self.act = np.full(3, self.low)
        self.out = out
        self.count = 0
        self.run_id: str | None = None
        self.stamp = time.strftime("%Y%m%dT%H%M%S")

    def start(self) -> None:
        """Start the next chunk at the current activations."""
        self.count += 1
        self.run_id = f"jog-{self.stamp}-{self.count}"
        self.client.start_run(self.run_id, np.tile(self.act, (self.ticks, 1)))

    def restart(self) -> None:
        """New activations: abort the chunk in flight and start one with them."""
        self.stop()
        self.start()

    def keep_going(self) -> None:
        """Chain a new chunk when the current one has ended."""
        if self.run_id is None or self.client.status(self.run_id)["state"] != "running":
            self.start()

    def stop(self) -> None:
        if self.run_id is None:
            return
        try:
            self.client.abort(self.run_id)
        except RunFailed as exc:
            if exc.code != "not_running":
                raise
        self.client.wait(self.run_id, timeout_s=10.0)
        self.run_id = None

    def key(self, char: str) -> bool:
        """Apply one key; False means stop."""
        if char == " ":
            self.act[:] = self.low
        elif char in KEYS:
            motor, sign = KEYS[char]
            self.act[motor] = float(np.clip(self.act[motor] + sign * self.step, self.low, self.high))
        else:
            return False
        self.restart()
        return True

    def draw(self, sample: dict[str, Any] | None) -> None:
        angles = (f"hip {sample['hip_deg']:7.2f}°  knee {sample['knee_deg']:7.2f}°"
                  if sample and "hip_deg" in sample else "hip     ---   knee     ---  ")
        acts = "  ".join(f"m{m} {a:.2f}" for m, a in enumerate(self.act))
        self.out.write(f"\r{acts}   {angles}\033[K")
        self.out.flush()


def read_key(fd: int, timeout_s: float) -> str | None:
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        return None
    data = os.read(fd, 1)
    return data.decode(errors="replace") if data else "\x04"  # end of input stops too


def run(args: argparse.Namespace) -> int:
    if not 0 < args.step <= 0.5 or not 0 < args.max <= 1 or not args.chunk_s > 0:
        raise LearnerError("need 0 < --step ≤ 0.5, 0 < --max ≤ 1 and --chunk-s > 0")
    if not sys.stdin.isatty():
        raise LearnerError("g2p jog reads single key presses: run it in a terminal")
    fd = sys.stdin.fileno()
    with connect(args) as client:
        hello = client.hello()
        if hello.get("estopped"):
            raise LearnerError("the daemon's e-stop is latched: clear it first")
        sub = TelemetrySubscriber(hello["telemetry_endpoint"], client.keys)
        jog = Jog(client, hello, args, sys.stdout)
        print("jog: q/a w/s e/d raise/lower m0 m1 m2, space: idle; any other key stops\r")
        reason = "stopped"
        sample: dict[str, Any] | None = None
        try:
            with raw_terminal(fd):
                jog.start()
                while True:
                    char = read_key(fd, 0.05)
                    if char is not None and not jog.key(char):
                        reason = "Ctrl-C" if char == "\x03" else f"key {char!r}"
                        break
                    env = sub.receive(timeout_s=0.0)
                    if env is not None:
                        sample = env.body
                    jog.keep_going()
                    jog.draw(sample)
        except KeyboardInterrupt:
            reason = "Ctrl-C"
        except RigUnavailable as exc:
            raise LearnerError(f"lost the daemon ({exc}); its current run ends by itself within "
                               f"{args.chunk_s:g} s and the outputs go back to idle") from None
        finally:
            sub.close()
        jog.stop()
        print(f"\r\njog: {reason}: motors back to idle tension ({jog.low:g})")
    return 0

