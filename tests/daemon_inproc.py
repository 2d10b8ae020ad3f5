"""The daemon's dispatch in this process: bytes in, reply envelope out, no sockets.

`InProcessDaemon` wires the real `Dispatcher`, `RunLifecycle`, journal and in-thread
executor to the fake rig on a `GatedClock`, and stands in for the serving loop: every
request is encoded, dispatched and its reply decoded back from bytes, and `poll` does
what the server does between messages. Telemetry goes to a list.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from pi_controller.clock import VirtualClock
from pi_controller.config import DaemonConfig
from pi_controller.executor import ThreadExecutor
from pi_controller.journal import Journal
from pi_controller.rigs import create_rig
from pi_controller.run_telemetry import TelemetryPublisher
from pi_controller.runs import RunLifecycle
from pi_controller.server import Dispatcher
from protocol.errors import RemoteError
from protocol.messages import Envelope, decode_envelope

WAIT_S = 10.0  #: longest wait for a run thread or the journal thread on a loaded machine


class GatedClock(VirtualClock):
    """Lockstep virtual time whose ticks each wait for the test's permission.

    Open (the default), it is a plain `VirtualClock`; closed, every `sleep_until` (one per
    tick) takes one permit from `allow`, so a test holds a run at an exact tick.
    """

    def __init__(self, gated: bool = False) -> None:
        super().__init__()
        self._permits = threading.Semaphore(0)
        self._open = threading.Event()
        if not gated:
            self._open.set()

    def allow(self, ticks: int) -> None:
        """Let `ticks` more ticks start."""
        self._permits.release(ticks)

    def open(self) -> None:
        """Let every tick start from now on."""
        self._open.set()

    def sleep_until(self, deadline_ns: int) -> None:
        while not self._open.is_set() and not self._permits.acquire(timeout=0.005):
            pass
        super().sleep_until(deadline_ns)


class InProcessDaemon:
    """One fake-rig daemon core over a fresh journal in `root`."""

    def __init__(self, root: Path, config: DaemonConfig | None = None, *, gated: bool = False,
                 rig_config: dict[str, Any] | None = None) -> None:
        self.config = config or DaemonConfig(journal=root / "journal", clock="virtual",
                                             realtime=False)
        self.clock = GatedClock(gated)
        rig = create_rig("fake", rig_config or {}, seed=self.config.seed)
        self.telemetry: list[dict[str, Any]] = []
        executor = ThreadExecutor(rig, self.clock, self.config.safety, realtime=False,
                                  gc_off=False)
        publisher = TelemetryPublisher(
            lambda data: self.telemetry.append(decode_envelope(data).body),
            self.config.telemetry_decimation)
        self.runs = RunLifecycle(self.config, rig.capabilities(), Journal(self.config.journal),
                                 executor, publisher)
        self.dispatcher = Dispatcher(self.config, self.runs, "tcp://127.0.0.1:1")

    def send(self, data: bytes) -> Envelope:
        """Dispatch raw request bytes; the reply as a client decodes it."""
        return decode_envelope(self.dispatcher.dispatch(data).encode())

    def request(self, mtype: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
        """One request; the reply body, or RemoteError for an error reply."""
        request = Envelope(mtype, body or {})
        reply = self.send(request.encode())
        assert reply.id == request.id
        if reply.type == "error":
            raise RemoteError(reply.body["code"], reply.body["message"], reply.body.get("details"))
        assert reply.type == f"{mtype}_reply"
        return reply.body

    def poll(self) -> None:
        """What the serving loop does between messages."""
        self.runs.poll()

    def wait_done(self, run_id: str) -> dict[str, Any]:
        """Poll until the run has finished; its final state."""
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            self.poll()
            state = self.request("status", {"run_id": run_id})
            if state["state"] != "running":
                return state
            time.sleep(0.001)
        raise AssertionError(f"run {run_id} did not finish")

    def wait_rows(self, run_id: str, n_rows: int) -> dict[str, Any]:
        """Poll until at least `n_rows` rows of the run are on disk; its state."""
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            self.poll()
            state = self.request("status", {"run_id": run_id})
            if state["rows"] >= n_rows:
                return state
            time.sleep(0.001)
        raise AssertionError(f"run {run_id} did not reach {n_rows} rows")

    def close(self) -> None:
        """As at SIGTERM: stop a run in progress, finish it, close the rig."""
        self.clock.open()
        self.runs.shutdown()
