"""Benchmark: the simulated rig's physics alone, a 5-minute babble through SimRig.

No daemon, clock, journal or protocol: `begin_run`, then `read` + `drive` per tick,
as the loop calls them, in the rig's default (`treadmill`) scene. Run directly
(`python -m bench.bench_sim`) or through the project's bench runner, which calls `run()`.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from sim_bridge.sim_rig import SimRig

RATE_HZ = 78.0
BABBLE_S = 300.0
REPEATS = 3
IDLE_TENSION = 0.15


def babble(n_ticks: int, seed: int) -> np.ndarray:
    """The paper's babbling: per motor, each tick jumps with probability 1/78 to U[0.15, 1]."""
    rng = np.random.default_rng(seed)
    jumps = rng.random((n_ticks, 3)) < 1.0 / RATE_HZ
    jumps[0] = True
    values = rng.uniform(IDLE_TENSION, 1.0, size=(n_ticks, 3))
    last_jump = np.maximum.accumulate(np.where(jumps, np.arange(n_ticks)[:, None], 0), axis=0)
    return np.take_along_axis(values, last_jump, axis=0)


def time_one_run(rig: SimRig, activations: np.ndarray, run_id: str) -> float:
    """Wall time of one run through the Rig interface, s."""
    start = time.perf_counter()
    rig.begin_run(run_id, activations, {}, RATE_HZ)
    for row in activations:
        rig.read()
        rig.drive(row)
    rig.idle(IDLE_TENSION)
    rig.end_run()
    return time.perf_counter() - start


def run() -> list[dict]:
    """One table row: the physics-only 300 s babble, repeated REPEATS times."""
    activations = babble(round(BABBLE_S * RATE_HZ), seed=0)
    rig = SimRig(seed=0)
    rig.idle(IDLE_TENSION)
    times = [time_one_run(rig, activations, f"bench-{i}") for i in range(REPEATS)]
    rig.close()
    median = statistics.median(times)
    return [{
        "bench": "sim",
        "case": "physics_only_300s",
        "median_s": median,
        "min_s": min(times),
        "max_s": max(times),
        "n": REPEATS,
        "sim_s_per_wall_s": BABBLE_S / median,
    }]


if __name__ == "__main__":
    for row in run():
        print(row)
