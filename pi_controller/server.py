"""The daemon's server: ZeroMQ sockets, decode → handler → reply (docs/protocol.md).

`Dispatcher` turns one request's bytes into one reply envelope; it has no sockets, so
tests drive it directly. `Daemon` owns the ROUTER and PUB sockets and the serving loop:
it receives, dispatches, sends, and between messages lets the run lifecycle
(`pi_controller.runs`) publish telemetry, finish an ended run and apply the idle timeout.
All of this runs on the main thread; the run's ticks run in the loop process
(`pi_controller.loop_process`), its journal in a thread (docs/design.md §3).

The lifecycle answers in its own terms; the wire is built here: the run state body
(`Dispatcher.run_state`) and, in one table (`REFUSAL_CODES`), the error code of each of
its refusals (`pi_controller.errors.LifecycleRefusal`), whose message is the reply's.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zmq

import protocol
from pi_controller.calibration_store import write_calibration
from pi_controller.config import DaemonConfig
from pi_controller.errors import (
    Busy,
    ConfigError,
    EStopLatched,
    ExecutorDead,
    JournalUnwritable,
    LifecycleRefusal,
    NotRunning,
    OptionRefused,
    RunIdConflict,
    RunIdRetired,
    RunUnknown,
    SequenceRefused,
)
from pi_controller.journal import Journal, RunRecord
from pi_controller.logs import event
from pi_controller.loop_process import LoopProcess, LoopSpec
from pi_controller.run_plan import plan_run, rate_range
from pi_controller.run_telemetry import TelemetryPublisher
from pi_controller.runs import RunLifecycle
from pi_controller.watchdog import Watchdog
from protocol.columns import rows_to_columns
from protocol.endpoints import Endpoint, parse_endpoint
from protocol.errors import ErrorCode, ProtocolError
from protocol.files import write_atomic
from protocol.limits import DEFAULT_FETCH_ROWS, MAX_FETCH_ROWS, MAX_LIST_RUNS, MAX_MESSAGE_BYTES
from protocol.memory import keep_freed_memory
from protocol.messages import (
    DEFAULT_ESTOP_REASON,
    PROTOCOL_VERSION,
    SUPPORTED_VERSIONS,
    UNKNOWN_REQUEST_ID,
    Envelope,
    check_request,
    decode_envelope,
    error_reply,
    reply_to,
    salvage_estop,
)
from protocol.transport import ServerSockets, is_loopback

log = logging.getLogger("g2p.daemon")

#: The wire code of each refusal of the run lifecycle (docs/protocol.md §10.2), the one
#: place they are paired; `refusal_error` adds the details.
REFUSAL_CODES: dict[type[LifecycleRefusal], ErrorCode] = {
    RunUnknown: ErrorCode.UNKNOWN_RUN,
    RunIdConflict: ErrorCode.RUN_ID_CONFLICT,
    RunIdRetired: ErrorCode.RUN_ID_CONFLICT,
    EStopLatched: ErrorCode.ESTOPPED,
    Busy: ErrorCode.BUSY,
    JournalUnwritable: ErrorCode.JOURNAL_UNAVAILABLE,
    ExecutorDead: ErrorCode.INTERNAL,
    SequenceRefused: ErrorCode.BAD_ACTIVATIONS,
    OptionRefused: ErrorCode.BAD_OPTION,
    NotRunning: ErrorCode.NOT_RUNNING,
}


def refusal_error(refusal: LifecycleRefusal) -> ProtocolError:
    """The error reply's content for a refusal of the run lifecycle: its code from
    REFUSAL_CODES, its message, and the details docs/protocol.md §10.1 gives the code."""
    match refusal:
        case Busy(current_run=run_id):
            details: dict[str, Any] = {"current_run": run_id}
        case OptionRefused(option=option):
            details = {"option": option}
        case _:
            details = {}
    return ProtocolError(REFUSAL_CODES[type(refusal)], str(refusal), details)


class Dispatcher:
    """The request handlers of docs/protocol.md §4 over one run lifecycle."""

    def __init__(self, config: DaemonConfig, runs: RunLifecycle, telemetry_endpoint: str) -> None:
        self.config = config
        self.runs = runs
        self.caps = runs.caps
        self.telemetry_endpoint = telemetry_endpoint
        self.started = time.time()
        self.handlers: dict[str, Callable[[Envelope], dict[str, Any]]] = {
            "hello": self.on_hello,
            "start_run": self.on_start_run,
            "status": self.on_status,
            "fetch": self.on_fetch,
            "list_runs": self.on_list_runs,
            "abort": self.on_abort,
            "estop": self.on_estop,
            "clear_estop": self.on_clear_estop,
            "write_calibration": self.on_write_calibration,
        }

    def dispatch(self, data: bytes) -> Envelope:
        """Decode, validate and handle one request; every failure becomes an error reply."""
        request_id = UNKNOWN_REQUEST_ID
        try:
            env = decode_envelope(data, MAX_MESSAGE_BYTES)
            request_id = env.id
            check_request(env)
            return reply_to(env, self._handle(env))
        except ProtocolError as exc:
            salvaged = self._estop_anyway(data, exc)
            if salvaged is not None:
                return salvaged
            event(log, "request refused", event="refused", code=str(exc.code), error=exc.message)
            return error_reply(request_id, exc.code, exc.message, exc.details)
        except Exception as exc:
            log.exception("internal error handling a request")
            return error_reply(request_id, ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")

    def _handle(self, env: Envelope) -> dict[str, Any]:
        """The handler's reply body; a refusal of the lifecycle as the ProtocolError of its
        code (an unmapped one is a KeyError here, so an `internal` reply)."""
        try:
            return self.handlers[env.type](env)
        except LifecycleRefusal as refusal:
            raise refusal_error(refusal) from None

    def run_state(self, record: RunRecord) -> dict[str, Any]:
        """The run state body of docs/protocol.md §4.3."""
        body: dict[str, Any] = {
            "run_id": record.run_id,
            "state": record.state,
            "rows": self.runs.n_rows(record),
            "n_ticks": record.meta["n_ticks"],
            "created": record.meta["created"],
        }
        if record.summary is not None:
            body["summary"] = record.summary
        return body

    # -- handlers -------------------------------------------------------------------------

    def on_hello(self, env: Envelope) -> dict[str, Any]:
        run = self.config.run
        min_rate_hz, max_rate_hz = rate_range(run, self.caps)
        return {
            "protocol_version": PROTOCOL_VERSION,
            "supported_versions": sorted(SUPPORTED_VERSIONS),
            "software_version": protocol.__version__,
            "rig": self.caps.name,
            "rig_config_hash": self.runs.rig_config_hash,
            "rate_hz": run.rate_hz,
            "min_rate_hz": min_rate_hz,
            "max_rate_hz": max_rate_hz,
            "activation_min": run.activation_min,
            "activation_max": run.activation_max,
            "max_ticks": run.max_ticks,
            "max_message_bytes": MAX_MESSAGE_BYTES,
            "max_fetch_rows": MAX_FETCH_ROWS,
            "features": {name: spec.to_wire() for name, spec in self.caps.features.items()},
            "telemetry_endpoint": self.telemetry_endpoint,
            "telemetry_decimation": self.config.telemetry_decimation,
            "clock": self.config.clock,
            "estopped": self.runs.estop_reason is not None,
            "calibration": self.config.calibration.to_wire(self.config.config_path is not None),
        }

    def on_start_run(self, env: Envelope) -> dict[str, Any]:
        plan = plan_run(env.body, self.config.run, self.caps, self.config.safety)
        return self.run_state(self.runs.start(plan))

    def on_status(self, env: Envelope) -> dict[str, Any]:
        run_id = env.body.get("run_id")
        runs = self.runs
        if run_id is not None:
            return self.run_state(runs.record(run_id))
        active = runs.active
        return {
            "state": "estopped" if runs.estop_reason else ("running" if active else "idle"),
            "estop_reason": runs.estop_reason,
            "current_run": active.record.run_id if active else None,
            "outputs": runs.outputs.value,
            "uptime_s": time.time() - self.started,
            "runs": len(runs.journal.records),
            "journal_in_memory": runs.journal.held_in_memory,
        }

    def on_fetch(self, env: Envelope) -> dict[str, Any]:
        record = self.runs.record(env.body["run_id"])
        offset = env.body.get("offset", 0)
        max_rows = env.body.get("max_rows", DEFAULT_FETCH_ROWS)
        available = self.runs.n_rows(record)
        if not 0 <= offset <= available:
            raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                f"fetch: offset {offset} is outside 0..{available} (rows so far)",
                                {"field": "offset", "rows_available": available})
        if not 1 <= max_rows <= MAX_FETCH_ROWS:
            raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                f"fetch: max_rows {max_rows} is outside 1..{MAX_FETCH_ROWS}",
                                {"field": "max_rows"})
        stop = min(available, offset + max_rows)
        chunk = self.runs.read_rows(record, offset, stop)
        finished = record.summary is not None
        complete = finished and stop >= available
        if complete:
            self.runs.journal.mark_fetched(record.run_id)
        reply: dict[str, Any] = {
            "run_id": record.run_id,
            "state": record.state,
            "offset": offset,
            "rows": len(chunk),
            "rows_available": available,
            "n_ticks": record.meta["n_ticks"],
            "done": complete,
            "columns": rows_to_columns(chunk),
        }
        if finished:
            reply["summary"] = record.summary
        return reply

    def on_list_runs(self, env: Envelope) -> dict[str, Any]:
        """One page of the journal's runs, oldest first (docs/protocol.md 4.6)."""
        records = list(self.runs.journal)
        offset = env.body.get("offset", 0)
        max_runs = env.body.get("max_runs", MAX_LIST_RUNS)
        if not 0 <= offset <= len(records):
            raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                f"list_runs: offset {offset} is outside 0..{len(records)}",
                                {"field": "offset", "total": len(records)})
        if not 1 <= max_runs <= MAX_LIST_RUNS:
            raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                f"list_runs: max_runs {max_runs} is outside 1..{MAX_LIST_RUNS}",
                                {"field": "max_runs"})
        page = records[offset:offset + max_runs]
        return {
            "runs": [{"run_id": r.run_id, "state": r.state, "rows": self.runs.n_rows(r),
                      "n_ticks": r.meta["n_ticks"], "created": r.meta["created"],
                      "fetched": r.fetched} for r in page],
            "offset": offset,
            "total": len(records),
            "done": offset + len(page) >= len(records),
        }

    def on_abort(self, env: Envelope) -> dict[str, Any]:
        return self.run_state(self.runs.abort(env.body["run_id"]))

    def on_estop(self, env: Envelope) -> dict[str, Any]:
        reason = env.body.get("reason")
        if not isinstance(reason, str) or not reason:
            reason = DEFAULT_ESTOP_REASON
        aborted = self.runs.estop(reason)
        event(log, "e-stop latched", event="estop", reason=reason, aborted_run=aborted)
        return {"estopped": True, "reason": reason, "aborted_run": aborted}

    def _estop_anyway(self, data: bytes, refusal: ProtocolError) -> Envelope | None:
        """An e-stop is never refused: a message that names type "estop" latches whatever
        else is wrong with it (docs/protocol.md 4.8). None if it is not an e-stop."""
        env = salvage_estop(data)
        if env is None:
            return None
        event(log, "malformed e-stop accepted", event="estop_salvaged", problem=refusal.message)
        return reply_to(env, {**self.on_estop(env), "ignored": refusal.message})

    def on_clear_estop(self, env: Envelope) -> dict[str, Any]:
        was = self.runs.clear_estop()
        event(log, "e-stop cleared", event="clear_estop", was=was)
        return {"estopped": False, "was": was}

    def on_write_calibration(self, env: Envelope) -> dict[str, Any]:
        self.runs.refuse_if_busy()
        result = write_calibration(self.config.config_path, env.body)
        event(log, "calibration written", event="calibration", **result)
        return result


class Daemon:
    """One rig, one journal, one pair of sockets."""

    def __init__(self, config: DaemonConfig) -> None:
        self.config = config
        bind = parse_endpoint(str(config.bind), "--bind", bind=True)
        telemetry = self._telemetry_bind(bind)
        if config.keys is None and not config.insecure:
            for endpoint in (bind, telemetry):
                if not is_loopback(endpoint.text):
                    raise ConfigError(
                        f"{endpoint.option}: refusing to serve {endpoint.text} without CURVE keys "
                        "(give --keys DIR, or --insecure to accept plain TCP)"
                    )
        # sockets, then the rig, then the journal: a bad endpoint, key or rig leaves
        # nothing on disk and no loop process behind
        self.sockets = ServerSockets(bind, telemetry, config.keys)
        try:
            self.loop = LoopProcess(LoopSpec(  # the rig is built there, outputs off
                config.rig_name, config.rig, config.seed, config.clock, config.safety,
                config.realtime, config.cpu, config.spin_ms, config.run.max_ticks))
        except BaseException:
            self.sockets.close()
            raise
        try:
            journal = Journal(config.journal, retention_days=config.retention_days,
                              retention_mb=config.retention_mb)
        except BaseException:
            self.sockets.close()
            self.loop.close()
            raise
        publisher = TelemetryPublisher(self._send_telemetry, config.telemetry_decimation)
        self.runs = RunLifecycle(config, self.loop.caps, journal, self.loop, publisher)
        self.dispatcher = Dispatcher(config, self.runs, self.sockets.telemetry_endpoint)
        self.shutdown_requested = threading.Event()
        self.watchdog = Watchdog()  # systemd READY=1 / WATCHDOG=1 (no-op outside systemd)

    def _telemetry_bind(self, bind: Endpoint) -> Endpoint:
        """The PUB endpoint: as configured, else the command port + 1 (a free port for 0)."""
        if self.config.telemetry_bind:
            return parse_endpoint(str(self.config.telemetry_bind), "--telemetry-bind", bind=True)
        if bind.port is None or bind.port == 65535:
            raise ConfigError(f"--telemetry-bind: give it explicitly for --bind {bind.text}")
        derived = bind.text if bind.port == 0 else \
            f"{bind.text.rsplit(':', 1)[0]}:{bind.port + 1}"
        return parse_endpoint(derived, "--telemetry-bind (--bind's port + 1)", bind=True)

    # -- serving --------------------------------------------------------------------------

    def write_ready_file(self) -> None:
        if self.config.ready_file is None:
            return
        info = {
            "endpoint": self.sockets.endpoint,
            "telemetry_endpoint": self.sockets.telemetry_endpoint,
            "pid": os.getpid(),
            "public_key": self.sockets.public_key.decode() if self.sockets.public_key else None,
            "rig": self.runs.caps.name,
        }
        write_atomic(self.config.ready_file, json.dumps(info))

    def connect_line(self) -> str:
        """The line printed once serving: the `g2p` command that reaches this daemon."""
        endpoint = self.sockets.endpoint.replace("tcp://0.0.0.0:", "tcp://HOST:")
        if self.config.keys is None:
            how = f"g2p status --pi {endpoint} --insecure"
        else:
            how = (f"g2p status --pi {endpoint} --pi-key DIR/daemon.key (the copy of "
                   f"{self.config.keys / 'daemon.key'} on the host; its host.key allowed here)")
        ready = "" if self.config.ready_file is None else \
            f"; on this machine: g2p status --pi @{self.config.ready_file.resolve()}"
        return f"g2p-pi: serving the {self.runs.caps.name} rig; connect with: {how}{ready}"

    def serve(self) -> None:
        """Answer requests until SIGTERM/SIGINT; then stop the run, idle, close."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.shutdown_requested.set())
        # The loop pipe's reader and the journal writer wait for the GIL whenever the main
        # thread runs Python; a 1 ms switch interval (default 5 ms) bounds that wait, so a
        # dead loop process or a journal failure is acted on within a tick.
        sys.setswitchinterval(0.001)
        malloc = keep_freed_memory()  # fetch replies of big runs without page faults
        self.runs.journal.apply_retention()
        event(log, "serving", event="serving", endpoint=self.sockets.endpoint,
              telemetry=self.sockets.telemetry_endpoint, rig=self.runs.caps.name,
              clock=self.config.clock, curve=self.config.keys is not None,
              loop_pid=self.loop.proc.pid, realtime=self.loop.realtime, malloc=malloc)
        self.write_ready_file()
        print(self.connect_line(), flush=True)
        self.watchdog.ready()
        poller = zmq.Poller()
        poller.register(self.sockets.router, zmq.POLLIN)
        try:
            while not self.shutdown_requested.is_set():
                if poller.poll(20):
                    self._receive()
                self.runs.poll()
                active = self.runs.active  # pings only while this loop runs and the run progresses
                self.watchdog.feed((active.record.run_id, active.writer.written) if active else None)
        finally:
            self.watchdog.stopping()
            self.shutdown()

    def _receive(self) -> None:
        try:
            frames = self.sockets.router.recv_multipart(flags=zmq.NOBLOCK)
        except zmq.Again:
            return
        if len(frames) != 2:
            log.warning("dropped a message of %d frames", len(frames))
            return
        peer, data = frames
        reply = self.dispatcher.dispatch(data)
        if not self.sockets.send(peer, reply):
            event(log, "reply undeliverable (peer gone)", event="reply_lost", type=reply.type)

    def _send_telemetry(self, message: bytes) -> None:
        try:
            self.sockets.pub.send(message, flags=zmq.NOBLOCK)
        except zmq.Again:
            pass  # best effort: a slow subscriber loses samples (seq shows it), the journal keeps them

    def shutdown(self) -> None:
        """Abort the active run, wait for it (outputs idle), close everything."""
        try:
            self.runs.shutdown()
        finally:
            event(log, "daemon stopped; outputs idled then closed", event="stopped")
            self.sockets.close()
