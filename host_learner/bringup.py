"""Bring-up of a new rig (`g2p bringup`): the measurements every experiment on it depends
on, taken in one guided pass (docs/bringup.md).

The measuring steps live here: reading every device once, and probe attempts through a
babble's map on the belt in both cycle directions, which give the
activation-to-kinematics lag (attempts change their activations every tick, a babble
does not) and show which way the cycles drive the belt. The command
(`host_learner/commands/bringup.py`) runs them in order with calibration and the
daemon's restart between.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from host_learner.client import RigClient
from host_learner.cycle_shape import DIRECTIONS, N_SPOKES, CycleShape
from host_learner.errors import LearnerError
from protocol.columns import FLAG_HIP_INVALID, FLAG_KNEE_INVALID, FLAG_POWER_INVALID, MOTORS, POWER

#: A probe's belt travel below this (mm, either way) counts as the belt not moving.
STILL_MM = 5.0


def check_devices(client: RigClient, hello: Mapping[str, Any], run_id: str) -> dict[str, str]:
    """One second at idle tension: every device must read (both encoders valid on most
    ticks, belt travel finite, no power sensor silent). Returns device → what it read; a
    device that does not read is a LearnerError naming it."""
    ticks = max(2, round(float(hello["rate_hz"])))
    idle = float(hello["activation_min"])
    result = client.run(run_id, np.full((ticks, 3), idle))
    if result.state != "complete":
        raise LearnerError(f"device check run {run_id} ended {result.state}: "
                           f"{result.summary.get('message')}")
    cols = result.columns
    read: dict[str, str] = {}
    for joint, flag in (("hip", FLAG_HIP_INVALID), ("knee", FLAG_KNEE_INVALID)):
        valid = (cols["flags"] & flag) == 0
        if valid.mean() < 0.9:
            raise LearnerError(f"the {joint} encoder read on {valid.mean():.0%} of {ticks} ticks: "
                               "check its SPI wiring and chip select (g2p-pi selftest on the Pi)")
        read[joint] = f"{np.median(cols[f'{joint}_deg'][valid]):+.1f}°"
    belt = cols["treadmill_mm"]
    if not np.all(np.isfinite(belt)):
        raise LearnerError("the belt encoder gave no reading: check the quadrature wiring")
    read["belt"] = f"{belt[-1] - belt[0]:+.1f} mm"
    if np.any(cols["flags"] & FLAG_POWER_INVALID):
        raise LearnerError("a power sensor did not answer: check the INA219s (I²C addresses, "
                           "wiring)")
    for motor, name in zip(MOTORS, POWER, strict=True):
        read[f"power {motor}"] = f"{np.median(cols[name]):.2f} W"
    return read


@dataclass(frozen=True)
class Probe:
    """One probe attempt: a random cycle in one direction, run once on the belt."""

    run_id: str
    direction: str
    reward_mm: float


def direction_verdict(probes: list[Probe], default: str) -> dict[str, Any]:
    """Which cycle direction drives the belt further, from the probes' median belt travel,
    and what to do about it.

    Both senses of a cycle move the belt (on the simulated rig both mostly push it
    backward, one much further than the other), so the evidence is which goes further. A
    belt encoder counting backwards makes every reward negative: both medians below
    −STILL_MM. Neither median beyond STILL_MM either way: the foot is not on the belt."""
    medians = {d: float(np.median([p.reward_mm for p in probes if p.direction == d]))
               for d in DIRECTIONS}
    best = max(medians, key=lambda d: medians[d])
    other = next(d for d in DIRECTIONS if d != best)
    shown = f"{best} {medians[best]:+.0f} mm, {other} {medians[other]:+.0f} mm"
    if max(medians.values()) < -STILL_MM:
        verdict, ok = (f"every direction reads as pulling the belt ({shown}): the belt encoder "
                       "counts backwards. Set [rig.treadmill] direction to the opposite sign in "
                       "the Pi's config and restart the daemon"), False
    elif max(abs(m) for m in medians.values()) < STILL_MM:
        verdict, ok = (f"no probe moved the belt ({shown}): lower the carriage so that the foot "
                       "rests on the belt, and check that the belt runs freely"), False
    elif best == default:
        verdict, ok = (f"{best} drives the belt further (median {shown}): the learner's default "
                       "direction is right for this rig"), True
    else:
        verdict, ok = (f"{best} drives the belt further (median {shown}): run this rig's "
                       f"experiments with --cycle-direction {best}"), True
    return {"median_reward_mm": medians, "best": best, "ok": ok, "verdict": verdict}


def probe_features(seed: int, low: float, high: float, n: int) -> np.ndarray:
    """n random feature vectors within the search's bounds, (n, N_SPOKES)."""
    return np.random.default_rng(seed).uniform(low, high, (n, N_SPOKES))


def probe_shapes() -> list[CycleShape]:
    """The cycle shapes probed: the default's, once in each direction."""
    return [CycleShape(direction=d) for d in DIRECTIONS]

