"""The processes that run beside a measured loop run in bench_loop: the clients that load
the daemon's server, and the stall probe.

Each is a `spawn`ed process of its own (its own interpreter lock, like a separate host
or tool), started before the measured run and stopped after it, reporting its counts
through a pipe.

The stall probe wakes on an absolute grid of PROBE_PERIOD_NS with the loop's real-time
settings and records how late each wake was, on CLOCK_MONOTONIC (`perf_counter_ns`, the
clock of the loop's rows): a pause of the whole machine delays both; a stall of the
daemon only the loop.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.synchronize import Event
from typing import Any

import numpy as np

PROBE_PERIOD_NS = 1_000_000  #: the probe wakes every 1 ms: a pause of ≥ 2 ms shows in it
PROBE_STALL_MS = 2.0  #: a probe wake this late (ms) is a stall of the machine
STATUS_HZ = 20.0  #: the status poller's rate


@dataclass
class Probe:
    """What the stall probe saw: its stalls as (start_ns, late_ms) and its realtime lines."""

    stalls_ns: np.ndarray  #: deadlines (CLOCK_MONOTONIC ns) of the wakes later than PROBE_STALL_MS
    stalls_ms: np.ndarray  #: how late those wakes were, ms
    wakes: int
    late_p99_ms: float
    late_max_ms: float
    realtime: list[str] = field(default_factory=list)

    def saw(self, start_ns: int, end_ns: int) -> bool:
        """True if a probe stall overlaps [start_ns, end_ns]."""
        late_end = self.stalls_ns + (self.stalls_ms * 1e6).astype(np.int64)
        return bool(np.any((self.stalls_ns <= end_ns) & (late_end >= start_ns)))


def probe_main(conn: Connection, stop: Event) -> None:
    """The stall probe: sleep to each 1 ms deadline, note how late the wake was."""
    from pi_controller.loop import apply_realtime

    realtime = apply_realtime(True)
    late_ms: list[float] = []
    stalls_ns: list[int] = []
    t0 = time.perf_counter_ns()
    k = 0
    while not stop.is_set():
        k += 1
        deadline = t0 + k * PROBE_PERIOD_NS
        pause = (deadline - time.perf_counter_ns()) / 1e9
        if pause > 0:
            time.sleep(pause)
        late = (time.perf_counter_ns() - deadline) / 1e6
        late_ms.append(late)
        if late > PROBE_STALL_MS:
            stalls_ns.append(deadline)
        if late > PROBE_PERIOD_NS / 1e6:  # keep the grid: skip the slots a stall swallowed
            k += int(late * 1e6 // PROBE_PERIOD_NS)
    late = np.asarray(late_ms)
    stalls = np.asarray(stalls_ns, dtype=np.int64)
    conn.send(Probe(stalls, late[late > PROBE_STALL_MS], len(late),
                    float(np.percentile(late, 99)), float(late.max()), realtime))


def load_main(role: str, endpoint: str, keys: Any, run_id: str, conn: Connection,
              stop: Event) -> None:
    """A client loading the server: "fetch" (the whole of `run_id`, back to back),
    "telemetry" (subscribed, counting messages), "status" (polled at STATUS_HZ) or "view"
    (the view's server subscribed, a headless Chromium page drawing from it)."""
    try:
        conn.send(_load(role, endpoint, keys, run_id, stop))
    except Exception as exc:  # reported by bench_loop, which fails the measurement
        conn.send({"role": role, "error": f"{type(exc).__name__}: {exc}"})


def _load(role: str, endpoint: str, keys: Any, run_id: str, stop: Event) -> dict[str, Any]:
    from host_learner.client import RigClient
    from protocol.telemetry import TelemetrySubscriber

    counts: dict[str, Any] = {"role": role}
    if role == "view":
        return counts | _view(_telemetry_endpoint(endpoint, keys), keys.client_keys(), stop)
    if role == "telemetry":
        sub = TelemetrySubscriber(_telemetry_endpoint(endpoint, keys), keys.client_keys())
        messages = 0
        try:
            while not stop.is_set():
                if sub.receive(0.1) is not None:
                    messages += 1
        finally:
            sub.close()
        counts |= {"messages": messages, "missed": sub.missed}
    else:
        with RigClient(endpoint, keys.client_keys(), timeout_s=30.0) as client:
            done, rows, busy_s = 0, 0, []
            while not stop.is_set():
                start = time.perf_counter()
                if role == "fetch":
                    rows += len(client.fetch(run_id).columns["tick"])
                else:
                    client.status()
                busy_s.append(time.perf_counter() - start)
                done += 1
                if role == "status":
                    stop.wait(max(0.0, 1.0 / STATUS_HZ - busy_s[-1]))
        counts |= {"fetches" if role == "fetch" else "requests": done, "rows": rows,
                   "median_s": float(np.median(busy_s)) if busy_s else None}
    return counts


def _view(endpoint: str, keys: Any, stop: Event) -> dict[str, Any]:
    """The view (host_learner/view) on `endpoint`'s telemetry with a page open until `stop`:
    the page's counts of messages received and samples drawn, and the median and p95 of
    its publication-to-draw latency, ms."""
    from host_learner.view.feed import TelemetryFeed
    from host_learner.view.server import ViewServer
    from tests.view_browser import browser_page

    server = ViewServer(0, TelemetryFeed(endpoint, keys), None)
    server.start()
    try:
        with browser_page() as page:
            page.goto(server.url)
            stop.wait()
            stats = page.evaluate("window.g2pView.stats")
    finally:
        server.stop()
    latency = np.asarray(stats["latencies_ms"]) if stats["latencies_ms"] else np.zeros(1)
    return {"received": stats["received"], "drawn": stats["drawn"], "missed": stats["missed"],
            "latency_p50_ms": float(np.median(latency)),
            "latency_p95_ms": float(np.percentile(latency, 95))}


def _telemetry_endpoint(endpoint: str, keys: Any) -> str:
    from host_learner.client import RigClient

    with RigClient(endpoint, keys.client_keys(), timeout_s=30.0) as client:
        return str(client.hello()["telemetry_endpoint"])


class Beside:
    """Processes started beside one measured run; `stop()` returns their reports."""

    def __init__(self) -> None:
        self.ctx = multiprocessing.get_context("spawn")
        self.stop_event = self.ctx.Event()
        self._procs: list[tuple[multiprocessing.process.BaseProcess, Connection]] = []

    def start(self, target: Any, *args: Any) -> None:
        mine, theirs = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=target, args=(*args, theirs, self.stop_event), daemon=True)
        proc.start()
        theirs.close()
        self._procs.append((proc, mine))

    def stop(self, timeout_s: float = 60.0) -> list[Any]:
        self.stop_event.set()
        reports = []
        for proc, conn in self._procs:
            if not conn.poll(timeout_s):
                proc.kill()
                raise RuntimeError(f"a {proc.name} beside the measured run did not report")
            reports.append(conn.recv())
            proc.join(timeout_s)
        return reports
