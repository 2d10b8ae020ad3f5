"""Benchmark: what a feedback run's controller (pi_controller/feedback.py) costs the loop, on
the fake rig.

  controller_tick_h15         one `Controller.tick` (delay 3, the default gains, a 6 → 15 → 3
                              map: the map's shape as g2p trains it), per call; floor ≤ 0.2 ms
  loop_tick_fake_open_loop    one tick of `run_loop` on the fake rig and the virtual clock, an
                              open-loop run of the same length
  loop_tick_fake_feedback     the same run as a feedback run
  controller_cost_in_loop     the difference of the two medians: the controller's cost in
                              the loop; floor ≤ 0.2 ms
  fake_78hz_60s_loaded_feedback   bench_loop's loaded case with its run a feedback run: the
                              daemon on the real clock (fake rig, CURVE), 60 s at 78 Hz of
                              a feedback run (the map below, delay 3) while three clients
                              fetch, subscribe to telemetry and poll status; then 30 s of
                              the same feedback run without load. Floor: bench_loop's,
                              lateness p99 ≤ 0.5 ms and ≤ 1.5× the no-load p99

Each virtual-clock loop row is the per-tick wall time of one run of N_TICKS ticks (the
run's wall time / N_TICKS), REPEATS runs; `controller_tick_h15` times batches of N_TICKS
calls. Medians are reported. The loaded row's median/min/max are of its tick periods,
as bench_loop's rows (G2P_BENCH_LOOP_S shortens it likewise); an open-loop run's tick
does no more than before feedback runs but pack four NaN columns.

Run directly (`python -m bench.bench_feedback`) or through `python -m bench`.
"""

from __future__ import annotations

import queue
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import row
from pi_controller.clock import VirtualClock
from pi_controller.config import RunLimits
from pi_controller.feedback import Controller, parse_feedback, with_feedback
from pi_controller.loop import run_loop
from pi_controller.rigs.fake import FakeParams, FakeRig
from pi_controller.run_plan import plan_run
from pi_controller.safety import SafetyGuard, SafetyLimits
from protocol.columns import empty_rows

BENCH = "feedback"
N_TICKS = 7800  #: 100 s at 78 Hz
REPEATS = 7
HIDDEN = 15
FLOOR_S = 0.2e-3


def _option(n: int) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    t = np.arange(n) / 78.0
    w = 2 * np.pi
    desired = np.stack([20 * np.sin(w * t), 20 * w * np.cos(w * t), -20 * w * w * np.sin(w * t),
                        15 + 10 * np.cos(w * t), -10 * w * np.sin(w * t),
                        -10 * w * w * np.cos(w * t)], axis=1)
    return {"map": {"w1": rng.normal(0, 0.5, (HIDDEN, 7)), "w2": rng.normal(0, 0.3, (3, HIDDEN + 1)),
                    "x_min": desired.min(axis=0) - 1, "x_max": desired.max(axis=0) + 1,
                    "y_min": np.full(3, 0.2), "y_max": np.full(3, 0.8)},
            "desired": desired, "delay_ticks": 3}


def _loop_tick_s(feedback: bool) -> float:
    """Wall time per tick of one run of N_TICKS on the fake rig, s."""
    rig = FakeRig(FakeParams())
    options = {"feedback": _option(N_TICKS)} if feedback else {}
    body = {"run_id": "bench", "activations": np.full((N_TICKS, 3), 0.5), "options": options}
    plan = plan_run(body, RunLimits(), with_feedback(rig.capabilities()), SafetyLimits())
    rig.begin_run(plan.run_id, plan.applied, plan.options, plan.rate_hz)
    rows = empty_rows(N_TICKS)
    started = time.perf_counter()
    result = run_loop(rig, VirtualClock(), plan, rows, queue.SimpleQueue(), threading.Event(),
                      SafetyGuard(SafetyLimits()))
    elapsed = time.perf_counter() - started
    if result.state != "complete":
        raise RuntimeError(f"bench run ended {result.state}: {result.message}")
    return elapsed / N_TICKS


def _controller_tick_s() -> float:
    feedback = parse_feedback(_option(N_TICKS), N_TICKS, SafetyLimits())
    controller = Controller(feedback, 78.0, (0.15, 1.0))
    angles = feedback.desired[:, [0, 3]] + 1.0
    started = time.perf_counter()
    for k in range(N_TICKS):
        controller.tick(k, float(angles[k, 0]), float(angles[k, 1]))
    return (time.perf_counter() - started) / N_TICKS


def _loaded_loop_row() -> dict[str, Any]:
    """bench_loop's loaded 78 Hz case, its run a feedback run, with a no-load feedback run
    of half its length to compare with."""
    from bench import bench_loop as loop
    from host_learner.client import RigClient
    from host_learner.local_daemon import KeySet, LocalDaemon

    with tempfile.TemporaryDirectory(prefix="bench-feedback-") as name:
        tmp = Path(name)
        config = tmp / "fake.toml"
        config.write_text(loop.FAKE_CONFIG)
        keys = KeySet.create(tmp / "keys")
        with LocalDaemon.start(tmp / "daemon", keys, rig="fake", clock="real", config=config) as daemon, \
                RigClient(daemon.endpoint, keys.client_keys(), timeout_s=30.0) as client:
            loop.store(client, loop.STORED_ROWS, loop.STORED_RATE_HZ)
            loaded = loop.measure(daemon, client, "feedback-loaded", loop.RATE_HZ, loop.MAIN_S,
                                  loaded=True, feedback=_option)
            quiet = loop.measure(daemon, client, "feedback-no-load", loop.RATE_HZ, loop.MAIN_S / 2,
                                 loaded=False, feedback=_option)
    ratio = loaded.p99_ms / quiet.p99_ms if quiet.p99_ms > 0 else float("inf")
    floor_met = loaded.p99_ms <= loop.P99_FLOOR_MS and ratio <= loop.RATIO_FLOOR
    return row(BENCH, f"fake_78hz_{loop.MAIN_S:g}s_loaded_feedback", loaded.periods_s,
               **loaded.extras(), no_load_lateness_p99_ms=quiet.p99_ms,
               no_load_overruns=quiet.timing["overruns"], p99_over_no_load=round(ratio, 3),
               floor_met=floor_met,
               floor=f"a 78 Hz feedback run for {loop.MAIN_S:g} s under bench_loop's load: "
                     f"lateness p99 ≤ {loop.P99_FLOOR_MS:g} ms and ≤ {loop.RATIO_FLOOR:g}× the "
                     f"no-load feedback run's p99 (p99 {loaded.p99_ms:.4f} ms, no load "
                     f"{quiet.p99_ms:.4f} ms, {ratio:.2f}×)")


def run() -> list[dict[str, Any]]:
    tick = [_controller_tick_s() for _ in range(REPEATS)]
    open_loop, closed = [], []
    for _ in range(REPEATS):  # interleaved, so the machine's load weighs on both alike
        open_loop.append(_loop_tick_s(False))
        closed.append(_loop_tick_s(True))
    cost = float(np.median(closed) - np.median(open_loop))
    return [
        row(BENCH, f"controller_tick_h{HIDDEN}", tick, floor_s=FLOOR_S,
            ok=bool(np.median(tick) <= FLOOR_S)),
        row(BENCH, "loop_tick_fake_open_loop", open_loop),
        row(BENCH, "loop_tick_fake_feedback", closed),
        row(BENCH, "controller_cost_in_loop", [cost], floor_s=FLOOR_S, ok=cost <= FLOOR_S),
        _loaded_loop_row(),
    ]


if __name__ == "__main__":
    for r in run():
        print(r)
