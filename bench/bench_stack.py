"""Benchmark: a 300 s babble, physics alone against the whole stack, side by side.

  physics_only_300s  bench_sim's measurement (`time_one_run`: SimRig begin_run, read +
                     drive per tick, idle, end_run) in this process, no daemon;
  whole_stack_300s   `g2p-pi serve --rig sim --clock virtual` (a LocalDaemon subprocess,
                     CURVE on), RigClient start_run + wait + fetch — what RigClient.run
                     does — timed from start_run to the last fetched chunk.

Both get the same 23,400-tick babble (host_learner.babble.babble_sequence, seed 0) in
the sim rig's default `treadmill` scene; each side first runs a 1 s warm-up that is not
timed; then REPEATS timed runs, interleaved (physics, stack, physics, stack, ...).
`wait` polls status every 50 ms (the client's default) and sooner once the rows'
progress says the run ends before the next poll, so the stack time includes a few ms of
polling granularity. The daemon's loop runs in its own process
(pi_controller/loop_process.py) with the rig, and hands the rows over through shared
memory, a report every 20 ms on the virtual clock: the physics side runs in this
process, the stack's in the daemon's loop process.

`over_physics` is the median over the repeats of physics time / stack time of the same
repeat (neighbours in time, so a change of the machine's load hits both sides of a pair).
On the shared development VM one pair's ratio ranged 0.62–1.16 within an hour (the
host's speed drifts by ±20 % in seconds): with five pairs the median moved by ±0.05
between runs, so the bench takes nine.

Floor: the whole stack at least 0.85 of the physics-only speed, and at
least 50× real time.

Run directly (`python -m bench.bench_stack`) or through `python -m bench`.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.bench_sim import IDLE_TENSION, time_one_run
from bench.common import row
from host_learner.babble import babble_sequence
from host_learner.client import RigClient
from host_learner.local_daemon import KeySet, LocalDaemon
from sim_bridge.sim_rig import SimRig

BENCH = "stack"
RATE_HZ = 78.0
BABBLE_S = 300.0
REPEATS = 9
WARMUP_TICKS = 78
MIN_REAL_TIME = 50.0
MIN_OVER_PHYSICS = 0.85


def time_stack_run(client: RigClient, run_id: str, activations: np.ndarray) -> dict[str, float]:
    """Wall times (s) of start_run, wait and fetch of one run, and their total."""
    t0 = time.perf_counter()
    client.start_run(run_id, activations)
    t1 = time.perf_counter()
    state = client.wait(run_id)
    t2 = time.perf_counter()
    result = client.fetch(run_id)
    t3 = time.perf_counter()
    if state["state"] != "complete" or len(result.columns["tick"]) != len(activations):
        raise RuntimeError(f"run {run_id} ended {state['state']} with "
                           f"{len(result.columns['tick'])} of {len(activations)} rows")
    return {"total": t3 - t0, "start": t1 - t0, "run": t2 - t1, "fetch": t3 - t2}


def run() -> list[dict[str, Any]]:
    """Two rows: physics only and the whole stack, REPEATS interleaved runs each."""
    activations = babble_sequence(np.random.default_rng(0), duration_s=BABBLE_S, rate_hz=RATE_HZ)
    warmup = activations[:WARMUP_TICKS]
    physics: list[float] = []
    stack: list[dict[str, float]] = []
    rig = SimRig(seed=0)
    try:
        rig.idle(IDLE_TENSION)
        with tempfile.TemporaryDirectory(prefix="bench-stack-") as name:
            tmp = Path(name)
            keys = KeySet.create(tmp)
            with LocalDaemon.start(tmp, keys, rig="sim", clock="virtual") as daemon, \
                    RigClient(daemon.endpoint, keys.client_keys(), timeout_s=30.0) as client:
                time_one_run(rig, warmup, "warmup")
                time_stack_run(client, "warmup", warmup)
                for i in range(REPEATS):
                    physics.append(time_one_run(rig, activations, f"bench-{i}"))
                    stack.append(time_stack_run(client, f"bench-{i}", activations))
    finally:
        rig.close()

    totals = [s["total"] for s in stack]
    physics_speed = BABBLE_S / statistics.median(physics)
    stack_speed = BABBLE_S / statistics.median(totals)
    ratio = statistics.median(p / t for p, t in zip(physics, totals, strict=True))
    ticks = len(activations)
    return [
        row(BENCH, "physics_only_300s", physics, sim_s_per_wall_s=round(physics_speed, 1),
            ticks=ticks, per_repeat_s=physics, measured_by="bench.bench_sim.time_one_run"),
        row(BENCH, "whole_stack_300s", totals, sim_s_per_wall_s=round(stack_speed, 1),
            over_physics=round(ratio, 3), ticks=ticks, per_repeat_s=totals,
            start_run_median_s=statistics.median(s["start"] for s in stack),
            run_median_s=statistics.median(s["run"] for s in stack),
            fetch_median_s=statistics.median(s["fetch"] for s in stack),
            over_physics_per_repeat=[round(p / t, 3) for p, t in zip(physics, totals, strict=True)],
            floor_met=stack_speed >= MIN_REAL_TIME and ratio >= MIN_OVER_PHYSICS,
            floor=f"whole stack ≥ {MIN_REAL_TIME:g}× real time and ≥ {MIN_OVER_PHYSICS:g} of "
                  f"physics-only speed ({stack_speed:.0f}×, {ratio:.2f} of physics)",
            interleaved=True, repeats=REPEATS),
    ]


if __name__ == "__main__":
    for result in run():
        print(result)
