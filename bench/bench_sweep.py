"""Benchmark: sweeps on a local process pool.

(a) Speed-up from 1 to 2 workers: the same small sweep (SMALL_RUNS short sessions, seeds
    SEED…, each against its own simulated daemon) run by `g2p sweep treadmill` with
    `--workers 1` and with `--workers 2`, side by side in PAIRS pairs (1 then 2, 2 then 1,
    ...); the figure is the median over the pairs of the ratio of the sweeps' own wall
    times (`sweep_wall_s`: from the pool's start to the last run's end). One pair's ratio
    ranged 1.5–1.88 on the shared 2-core VM. Floor: ≥ 1.7×. The load average before and
    after is in the row: other processes on the cores lower it; so does what each worker
    pays once, in parallel and so not halved: its start (a fresh interpreter, then its
    first daemon: `worker_start_s`) and its first session's imports of scipy and torch,
    ~2 s together. With 8 sessions that capped the speed-up near 1.86, with 12 near 1.9;
    in a sweep of docs/results.md's size (15 sessions of 5-minute babbling) it is noise.
(b) One session's cost, split from its events and summary (the 1-worker sweep's first
    run): babbling (the babble run), training (the babble-only map and every refinement),
    attempts (their runs), and I/O and the rest (fetching logs, writing the session's
    files, deciding: the session's wall time less the other three); and beside it the
    start of a simulated daemon, which every session of a sweep pays once.
(c) The full-size sweep of docs/results.md (15 runs, 5-minute babbling, the default
    settings): about ten minutes on the shared 2-core development machine, so it runs only
    when asked (`G2P_BENCH_SWEEP=1 python -m bench sweep`); otherwise the row says it was
    skipped. Information, no floor.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench.common import REPO, row
from host_learner.local_daemon import KeySet, LocalDaemon

BENCH = "sweep"
ENABLE = "G2P_BENCH_SWEEP"
RUNS, SEED = 15, 101
SMALL_RUNS = 12
PAIRS = 3
#: Settings of the small sweep's sessions: 30 s of babbling and five attempts, every session
#: alike (a threshold none reaches), so that no run outlasts the others.
SMALL_SETTINGS = ("--babble-s", "30", "--max-explore", "5", "--exploit", "0",
                  "--threshold", "1000000")
MIN_SPEEDUP = 1.7
TIMEOUT_S = 4 * 3600.0


def sweep_command(out: Path, runs: int, extra: Sequence[str] = ()) -> list[str]:
    script = Path(sys.executable).parent / "g2p"
    head = [str(script)] if script.exists() else [
        sys.executable, "-c", "from host_learner.cli import main; raise SystemExit(main())"]
    return [*head, "sweep", "treadmill", "--runs", str(runs), "--seed", str(SEED), "--out", str(out),
            "--quiet", "--json", "--no-run-reports", *extra]


def run_sweep(out: Path, runs: int, extra: Sequence[str] = ()) -> tuple[float, dict[str, Any]]:
    """Wall time (s) of the whole command, and its --json numbers."""
    start = time.perf_counter()
    proc = subprocess.run(sweep_command(out, runs, extra), cwd=REPO, capture_output=True,
                          text=True, timeout=TIMEOUT_S)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"g2p sweep exited {proc.returncode}: {proc.stderr.strip()[-300:]}")
    return wall, json.loads(proc.stdout)["numbers"]


def session_cost(session: Path, wall_s: float) -> dict[str, float]:
    """The parts of one session's wall time `wall_s`, s, from its events.jsonl."""
    events = [json.loads(line) for line in (session / "events.jsonl").read_text().splitlines()]
    babble = sum(e["run_s"] for e in events if e["kind"] == "babble_run")
    training = (sum(e["wall_s"] for e in events if e["kind"] == "babble_map")
                + sum(e.get("refine_s", 0.0) for e in events if e["kind"] == "attempt"))
    attempts = sum(e["run_s"] for e in events if e["kind"] == "attempt")
    return {"babble_s": babble, "training_s": training, "attempts_s": attempts,
            "io_and_other_s": wall_s - babble - training - attempts,
            "attempt_count": sum(1 for e in events if e["kind"] == "attempt")}


def worker_start_s(sweep: Path) -> float:
    """From the sweep folder's creation to its first session's, s: a pool worker's start
    (interpreter, torch, scipy) and its first daemon's, which every worker pays once."""
    first = min((run / "session.json").stat().st_mtime for run in (sweep / "runs").iterdir())
    return first - (sweep / "sweep.json").stat().st_mtime


def daemon_start_times(tmp: Path, repeats: int = 3) -> list[float]:
    """Wall times (s) from launching a simulated daemon to its ready file."""
    keys = KeySet.create(tmp / "keys")
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        with LocalDaemon.start(tmp / f"daemon-{i}", keys, rig="sim"):
            times.append(time.perf_counter() - start)
    return times


def small_sweep_rows() -> list[dict[str, Any]]:
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as name:
        tmp = Path(name)
        walls: dict[int, list[float]] = {1: [], 2: []}
        numbers: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
        starts: dict[int, list[float]] = {1: [], 2: []}
        for i in range(PAIRS):
            for workers in ((1, 2) if i % 2 == 0 else (2, 1)):
                out = tmp / f"w{workers}-{i}"
                wall, result = run_sweep(out, SMALL_RUNS,
                                         [*SMALL_SETTINGS, "--workers", str(workers)])
                walls[workers].append(wall)
                numbers[workers].append(result)
                starts[workers].append(worker_start_s(out))
        first = numbers[1][0]["per_run"][0]
        cost = session_cost(tmp / "w1-0" / "runs" / first["session"], float(first["wall_s"]))
        daemon = daemon_start_times(tmp)
    sweep_s = {w: [float(n["sweep_wall_s"]) for n in numbers[w]] for w in (1, 2)}
    per_pair = [one / two for one, two in zip(sweep_s[1], sweep_s[2], strict=True)]
    speedup = statistics.median(per_pair)
    rewards = {w: [[r["best_reward_mm"] for r in n["per_run"]] for n in numbers[w]] for w in (1, 2)}
    same = all(r == rewards[1][0] for r in rewards[1] + rewards[2])
    return [
        row(BENCH, f"sweep_{SMALL_RUNS}_runs_1_worker", sweep_s[1],
            command_wall_s=statistics.median(walls[1]),
            worker_start_s=round(statistics.median(starts[1]), 2)),
        row(BENCH, f"sweep_{SMALL_RUNS}_runs_2_workers", sweep_s[2],
            command_wall_s=statistics.median(walls[2]),
            speedup_vs_peer=round(speedup, 2), speedup_per_pair=[round(x, 2) for x in per_pair],
            same_results=same, worker_start_s=round(statistics.median(starts[2]), 2),
            run_wall_s=[round(float(r["wall_s"]), 2) for r in numbers[2][0]["per_run"]],
            load_before=[round(x, 2) for x in load_before],
            load_after=[round(x, 2) for x in os.getloadavg()],
            floor_met=speedup >= MIN_SPEEDUP,
            floor=f"2 workers ≥ {MIN_SPEEDUP}× faster than 1 on the same {SMALL_RUNS} sessions "
                  f"(median of {PAIRS} pairs)", interleaved=True, repeats=PAIRS),
        row(BENCH, "one_session_cost", [float(first["wall_s"])],
            **{k: round(v, 3) for k, v in cost.items()},
            sweep_s_per_session_1_worker=round(statistics.median(sweep_s[1]) / SMALL_RUNS, 3)),
        row(BENCH, "sim_daemon_start", daemon, per_session="paid once by every session of a sweep"),
    ]


def full_sweep_rows() -> list[dict[str, Any]]:
    if os.environ.get(ENABLE) != "1":
        print(f"[bench] sweep skipped: set {ENABLE}=1 to run the {RUNS}-run sweep", file=sys.stderr)
        return [{"bench": BENCH, "case": f"sweep_{RUNS}_runs", "median_s": None, "min_s": None,
                 "max_s": None, "n": 0, "skipped": f"set {ENABLE}=1 to run it (about 10 minutes on 2 cores)"}]
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as name:
        wall, numbers = run_sweep(Path(name) / "sweep", RUNS)
    runs = [float(r["wall_s"]) for r in numbers["per_run"]]
    return [row(BENCH, f"sweep_{RUNS}_runs", [wall], per_run_median_s=numbers["median_run_wall_s"],
                per_run_max_s=max(runs), per_run_spread_s=round(statistics.pstdev(runs), 2),
                crossed=numbers["crossed"], median_final_best_mm=numbers["median_final_best_mm"],
                workers=os.cpu_count())]


def run() -> list[dict[str, Any]]:
    """1 vs 2 workers, one session's cost, a daemon's start; then the full sweep if asked."""
    return small_sweep_rows() + full_sweep_rows()


if __name__ == "__main__":
    for result in run():
        print(result)
