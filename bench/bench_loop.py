"""Benchmark: the daemon's 78 Hz loop on the real clock, with the server idle and loaded.

The daemon (`g2p-pi serve --rig fake --clock real`, a LocalDaemon subprocess with CURVE;
its loop runs in a process of its own, pi_controller/loop_process.py) first stores a
23,400-row run (300 s of a 78 Hz run, stored at 1000 Hz): the previous run a host
fetches. Then, side by side in this one bench run:

  {rig}_78hz_60s_no_load   60 s at 78 Hz, as two runs of 30 s, one before and one after
                           the loaded run (so a drift of the machine's own load over the
                           three minutes weighs on both sides alike), their ticks pooled;
                           nothing but this process waiting for the run (status every
                           50 ms) and the stall probe;
  {rig}_78hz_60s_loaded    the same 60 s with three client processes beside it: one
                           fetching the stored run back to back (each fetch three
                           requests of ≤ 10,000 rows), one subscribed to telemetry, one
                           polling status at 20 Hz (G2P_BENCH_VIEW=1 adds a fourth: the
                           view's server with a headless Chromium page open on it, drawing
                           the telemetry, docs/view.md). Floor: lateness p99 ≤ 0.5 ms, and
                           ≤ 1.5× the no-load p99;
  {rig}_78hz_60s_loaded_stalls   the loaded run's overruns and late ticks against the
                           stall probe. Floor: no overrun the probe did not also see;
  {rig}_sweep_<R>hz_10s_loaded   10 s at each of SWEEP_RATES_HZ under the same load;
  {rig}_max_rate_no_overrun      the highest rate (78 Hz or sweep) with no overrun and
                           lateness p99 under 2 ms, under load.

The stall probe (bench/loop_load.py) is a process of its own beside every measured run:
it wakes every 1 ms with the loop's real-time settings and records how late, on the
clock of the loop's rows. An overrun or late tick of the loop is "seen by the probe"
when a probe wake more than 2 ms late overlaps [its deadline − one period, its end +
one period]: the whole machine paused. One not seen is a stall of ours.

A row's median/min/max are of the tick periods (differences of `t_start_s`); lateness
percentiles, late ticks and overruns come from the run summary (`summary["timing"]`).
Lateness is a tick's start minus its deadline: the loop sleeps, then spins the last 1 ms.

G2P_BENCH_LOOP_S=10 shortens the 78 Hz runs (the floors are stated for 60 s; the
case names carry the duration). Activations are held at the idle tension 0.15 (the
loop's timing does not depend on them; on hardware the leg stays still). The fake rig
has no power-sampling thread; on a Pi, G2P_BENCH_HARDWARE=1 with
G2P_BENCH_CONFIG=/path/to/rig.toml runs the same cases again with `--rig hardware`.

Run directly (`python -m bench.bench_loop`) or through `python -m bench`.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import failed_row, row
from bench.loop_load import PROBE_STALL_MS, Beside, Probe, load_main, probe_main
from host_learner.client import RigClient
from host_learner.local_daemon import KeySet, LocalDaemon
from protocol.columns import FLAG_LATE, FLAG_OVERRUN

BENCH = "loop"
RATE_HZ = 78.0
MAIN_S = float(os.environ.get("G2P_BENCH_LOOP_S", "60"))  #: each 78 Hz run, s
SWEEP_RATES_HZ = (150.0, 300.0, 500.0, 1000.0)
SWEEP_S = 10.0  #: each sweep run, s
STORED_ROWS = 23_400  #: rows of the run the fetching client fetches (300 s at 78 Hz)
STORED_RATE_HZ = 1000.0  #: its rate, to store it quickly (23.4 s)
IDLE_TENSION = 0.15
P99_FLOOR_MS = 0.5  #: the floor on the loaded run's lateness p99
RATIO_FLOOR = 1.5  #: the floor on loaded p99 / no-load p99
SUSTAINED_P99_MS = 2.0  #: a rate is sustained with no overrun and p99 under this
LOAD_ROLES = ("fetch", "telemetry", "status") + (("view",) if os.environ.get("G2P_BENCH_VIEW") == "1"
                                                 else ())

#: The fake rig allows up to 1000 Hz; the daemon's default cap is 200 Hz.
FAKE_CONFIG = "[run]\nmax_rate_hz = 1000.0\n"
POWER_SAMPLER = {
    "fake": "absent: the fake rig has no INA219 sampling thread; "
            "G2P_BENCH_HARDWARE=1 measures the hardware rig with it",
    "hardware": "present: the hardware rig's INA219 sampling thread",
}


@dataclass
class Measured:
    """One run on the real clock: its summary timing, its rows, what ran beside it."""

    rate_hz: float
    ticks: int
    wall_s: float
    timing: dict[str, Any]
    columns: dict[str, np.ndarray]
    t0_ns: int  #: the run's first deadline, CLOCK_MONOTONIC ns
    state: str
    probe: Probe
    load: list[dict[str, Any]]

    @property
    def periods_s(self) -> list[float]:
        """Differences of successive tick starts (a pooled run's restart is left out)."""
        periods = np.diff(self.columns["t_start_s"])
        return periods[periods > 0].tolist()

    @property
    def p99_ms(self) -> float:
        return float(self.timing["lateness_p99_ms"])

    def extend(self, other: Measured) -> Measured:
        """This run and `other` as one: ticks pooled, lateness statistics recomputed (the
        period statistics are of each run's own periods)."""
        columns = {k: np.concatenate([self.columns[k], other.columns[k]]) for k in self.columns}
        late, flags = columns["lateness_ms"], columns["flags"]
        timing = {
            "lateness_p50_ms": float(np.percentile(late, 50)),
            "lateness_p99_ms": float(np.percentile(late, 99)),
            "lateness_max_ms": float(late.max()),
            "late_ticks": int(np.count_nonzero(flags & FLAG_LATE)),
            "overruns": int(np.count_nonzero(flags & FLAG_OVERRUN)),
            "period_std_ms": float(np.std(self.periods_s + other.periods_s) * 1e3),
            "achieved_rate_hz": (self.timing["achieved_rate_hz"] + other.timing["achieved_rate_hz"]) / 2,
        }
        probe = Probe(np.concatenate([self.probe.stalls_ns, other.probe.stalls_ns]),
                      np.concatenate([self.probe.stalls_ms, other.probe.stalls_ms]),
                      self.probe.wakes + other.probe.wakes,
                      max(self.probe.late_p99_ms, other.probe.late_p99_ms),
                      max(self.probe.late_max_ms, other.probe.late_max_ms), self.probe.realtime)
        return Measured(self.rate_hz, self.ticks + other.ticks, self.wall_s + other.wall_s,
                        timing, columns, self.t0_ns, self.state if self.state == other.state
                        else f"{self.state}+{other.state}", probe, self.load + other.load)

    @property
    def sustained(self) -> bool:
        return (self.state == "complete" and self.timing["overruns"] == 0
                and self.p99_ms < SUSTAINED_P99_MS)

    def unseen(self, flag: int) -> tuple[int, int]:
        """(ticks with `flag`, those of them the stall probe did not see); of one run, not
        of a pooled one (its ticks count from its own t0)."""
        cols = self.columns
        ticks = np.flatnonzero(cols["flags"] & flag)
        period_ns = 1e9 / self.rate_hz
        missed = 0
        for k in ticks:
            deadline = self.t0_ns + cols["t_start_s"][k] * 1e9 - cols["lateness_ms"][k] * 1e6
            end = self.t0_ns + cols["t_end_s"][k] * 1e9
            if not self.probe.saw(int(deadline - period_ns), int(end + period_ns)):
                missed += 1
        return len(ticks), missed

    def extras(self) -> dict[str, Any]:
        t = self.timing
        extras: dict[str, Any] = {
            "rate_hz": self.rate_hz, "ticks": self.ticks, "state": self.state,
            "period_std_ms": t.get("period_std_ms"), "achieved_rate_hz": t.get("achieved_rate_hz"),
            "lateness_p50_ms": t["lateness_p50_ms"], "lateness_p99_ms": t["lateness_p99_ms"],
            "lateness_max_ms": t["lateness_max_ms"], "late_ticks": t["late_ticks"],
            "overruns": t["overruns"], "run_wall_s": round(self.wall_s, 2),
            "probe_wakes": self.probe.wakes, "probe_late_p99_ms": round(self.probe.late_p99_ms, 4),
            "probe_late_max_ms": round(self.probe.late_max_ms, 3),
            "probe_stalls": len(self.probe.stalls_ns),
        }
        for report in self.load:
            role = report["role"]
            extras |= {f"{role}_{k}": v for k, v in report.items() if k != "role"}
        return extras


def run_id_t0(daemon: LocalDaemon, run_id: str) -> int:
    """The run's first deadline (CLOCK_MONOTONIC ns), from the daemon's run_end event."""
    for e in daemon.log_events():
        if e.get("event") == "run_end" and e.get("run_id") == run_id:
            return int(e["t0_monotonic_ns"])
    raise RuntimeError(f"run {run_id}: no run_end event in the daemon's log")


def measure(daemon: LocalDaemon, client: RigClient, run_id: str, rate_hz: float,
            duration_s: float, loaded: bool,
            feedback: Callable[[int], dict[str, Any]] | None = None) -> Measured:
    """Run `duration_s` of idle-tension activations at `rate_hz` with the stall probe
    beside it, and with `loaded` the three load clients of the module docstring; with
    `feedback` (the `feedback` option of a run of N ticks), as a feedback run."""
    ticks = round(duration_s * rate_hz)
    options = None if feedback is None else {"feedback": feedback(ticks)}
    beside = Beside()
    beside.start(probe_main)
    if loaded:
        for role in LOAD_ROLES:
            beside.start(load_main, role, daemon.endpoint, daemon.keys, "stored")
    try:
        time.sleep(2.0)  # the processes beside it are up (spawn imports) before the run
        start = time.perf_counter()
        client.start_run(run_id, np.full((ticks, 3), IDLE_TENSION), options, rate_hz=rate_hz)
        client.wait(run_id, timeout_s=duration_s * 3 + 30)
        wall = time.perf_counter() - start
    finally:
        probe, *load = beside.stop()
    failed = [r for r in load if "error" in r]
    if failed:
        raise RuntimeError(f"the {failed[0]['role']} client failed: {failed[0]['error']}")
    if loaded and not next(r for r in load if r["role"] == "fetch")["fetches"]:
        raise RuntimeError(f"run {run_id}: the fetching client fetched nothing")
    result = client.fetch(run_id)
    return Measured(rate_hz, ticks, wall, dict(result.summary["timing"]), result.columns,
                    run_id_t0(daemon, run_id), result.state, probe, load)


def store(client: RigClient, ticks: int, rate_hz: float) -> None:
    """Store the run the fetching client fetches (before any measured run)."""
    client.start_run("stored", np.full((ticks, 3), IDLE_TENSION), rate_hz=rate_hz)
    client.wait("stored", timeout_s=ticks / rate_hz * 3 + 30)
    client.fetch("stored")


def realtime_lines(daemon: LocalDaemon) -> list[str]:
    """What the loop process reported about SCHED_FIFO / affinity (the serving event)."""
    for e in daemon.log_events():
        if e.get("event") == "serving":
            return list(e.get("realtime", []))
    return []


def bench_rig(rig: str, config: Path, workdir: Path) -> list[dict[str, Any]]:
    """Every case of the module docstring on one rig."""
    keys = KeySet.create(workdir)
    with LocalDaemon.start(workdir, keys, rig=rig, clock="real", config=config) as daemon, \
            RigClient(daemon.endpoint, keys.client_keys(), timeout_s=30.0) as client:
        max_rate = float(client.hello()["max_rate_hz"])
        stored_rate = min(STORED_RATE_HZ, max_rate)
        store(client, STORED_ROWS, stored_rate)
        before = measure(daemon, client, "no-load-78hz-a", RATE_HZ, MAIN_S / 2, loaded=False)
        loaded = measure(daemon, client, "loaded-78hz", RATE_HZ, MAIN_S, loaded=True)
        after = measure(daemon, client, "no-load-78hz-b", RATE_HZ, MAIN_S / 2, loaded=False)
        sweep = [measure(daemon, client, f"sweep-{r:g}hz", r, SWEEP_S, loaded=True)
                 for r in SWEEP_RATES_HZ if r <= max_rate]
        realtime = realtime_lines(daemon)

    quiet = before.extend(after)
    common = {"rig": rig, "clock": "real", "power_sampler": POWER_SAMPLER[rig],
              "activations": f"constant {IDLE_TENSION} (idle tension)",
              "stored_rows": STORED_ROWS, "realtime": realtime}
    ratio = loaded.p99_ms / quiet.p99_ms if quiet.p99_ms > 0 else float("inf")
    overruns, overruns_unseen = loaded.unseen(FLAG_OVERRUN)
    late, late_unseen = loaded.unseen(FLAG_LATE)
    name = f"{rig}_78hz_{MAIN_S:g}s"
    rows = [
        row(BENCH, f"{name}_no_load", quiet.periods_s, **quiet.extras(), **common,
            runs=f"{MAIN_S / 2:g} s before and {MAIN_S / 2:g} s after the loaded run, pooled",
            lateness_p99_ms_before_after=[before.p99_ms, after.p99_ms]),
        row(BENCH, f"{name}_loaded", loaded.periods_s, **loaded.extras(), **common,
            p99_over_no_load=round(ratio, 3),
            floor_met=loaded.p99_ms <= P99_FLOOR_MS and ratio <= RATIO_FLOOR,
            floor=f"78 Hz for {MAIN_S:g} s while a client fetches the {STORED_ROWS}-row run "
                  f"back to back, one subscribes to telemetry and one polls status at 20 Hz"
                  f"{', a view page open' if 'view' in LOAD_ROLES else ''}: "
                  f"lateness p99 ≤ {P99_FLOOR_MS:g} ms and ≤ {RATIO_FLOOR:g}× the no-load p99 "
                  f"(p99 {loaded.p99_ms:.4f} ms, no load {quiet.p99_ms:.4f} ms, "
                  f"{ratio:.2f}×)"),
        row(BENCH, f"{name}_loaded_stalls", loaded.periods_s,
            overruns=overruns, overruns_not_seen_by_probe=overruns_unseen,
            late_ticks=late, late_ticks_not_seen_by_probe=late_unseen,
            probe_stalls=len(loaded.probe.stalls_ns), probe_stall_ms=PROBE_STALL_MS,
            no_load_overruns=quiet.timing["overruns"],
            no_load_overruns_not_seen_by_probe=sum(m.unseen(FLAG_OVERRUN)[1] for m in (before, after)),
            floor_met=overruns_unseen == 0,
            floor=f"loaded 78 Hz run: no overrun the stall probe did not also see "
                  f"({overruns} overruns, {overruns_unseen} not seen by the probe)", rig=rig),
    ]
    rows += [row(BENCH, f"{rig}_sweep_{m.rate_hz:g}hz_{SWEEP_S:g}s_loaded", m.periods_s,
                 **m.extras(), sustained=m.sustained, rig=rig) for m in sweep]

    tested = [loaded, *sweep]
    passing = [m for m in tested if m.sustained]
    best = max(passing, key=lambda m: m.rate_hz) if passing else None
    shown = best or loaded
    rows.append(row(
        BENCH, f"{rig}_max_rate_no_overrun", shown.periods_s,
        max_rate_no_overrun_hz=best.rate_hz if best else None,
        criterion=f"no overrun and lateness p99 < {SUSTAINED_P99_MS:g} ms under the load, "
                  f"over {SWEEP_S:g} s ({MAIN_S:g} s at 78 Hz)",
        rates_tested_hz=[m.rate_hz for m in tested],
        rates_sustained_hz=[m.rate_hz for m in passing],
        a_lower_rate_failed=best is not None and any(
            not m.sustained and m.rate_hz < best.rate_hz for m in tested),
        top_rate_allowed_hz=max_rate,
        note=(f"periods of the {best.rate_hz:g} Hz run" if best
              else "no rate sustained; periods of the 78 Hz run"),
        rig=rig,
    ))
    return rows


def run() -> list[dict[str, Any]]:
    """Fake-rig rows; with G2P_BENCH_HARDWARE=1, then the same on the hardware rig."""
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as name:
        tmp = Path(name)
        fake_config = tmp / "fake.toml"
        fake_config.write_text(FAKE_CONFIG)
        rows = bench_rig("fake", fake_config, tmp / "fake")
        if os.environ.get("G2P_BENCH_HARDWARE") == "1":
            path = os.environ.get("G2P_BENCH_CONFIG")
            try:
                if not path:
                    raise RuntimeError("G2P_BENCH_HARDWARE=1 needs G2P_BENCH_CONFIG=/path/to/rig.toml")
                rows += bench_rig("hardware", Path(path).resolve(), tmp / "hardware")
            except Exception as exc:  # keep the fake rows; the hardware failure is a row
                rows.append(failed_row(BENCH, exc) | {"case": "hardware FAILED"})
    return rows


if __name__ == "__main__":
    for result in run():
        print(result)
