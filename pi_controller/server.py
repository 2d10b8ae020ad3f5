"""The daemon: a ZeroMQ ROUTER serving docs/protocol.md, a run thread, the journal.

Threads: the main thread owns both sockets and answers requests; a run thread
executes the loop; a journal thread writes its rows. The rig is used by the run
thread during a run and by the main thread only between runs (under `rig_lock`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import zmq

import protocol
from pi_controller.calibration_store import write_calibration
from pi_controller.clock import Clock, RealClock, VirtualClock
from pi_controller.config import DaemonConfig
from pi_controller.errors import ConfigError, RunRefused
from pi_controller.journal import Journal, JournalError, MemoryCopy, RowWriter, RunRecord, summarise
from pi_controller.logs import event
from pi_controller.loop import GcPaused, LoopResult, RunPlan, apply_realtime, run_loop
from pi_controller.rig import Rig
from pi_controller.rigs import create_rig
from pi_controller.safety import SafetyGuard, clamp, validate_activations
from pi_controller.watchdog import Watchdog
from protocol.columns import empty_rows, rows_to_columns
from protocol.endpoints import Endpoint, parse_endpoint
from protocol.errors import ErrorCode, ProtocolError
from protocol.files import write_atomic
from protocol.limits import DEFAULT_FETCH_ROWS, MAX_FETCH_ROWS, MAX_LIST_RUNS, MAX_MESSAGE_BYTES
from protocol.messages import (
    DEFAULT_ESTOP_REASON,
    PROTOCOL_VERSION,
    SUPPORTED_VERSIONS,
    UNKNOWN_REQUEST_ID,
    Envelope,
    activations_hash,
    check_request,
    decode_envelope,
    error_reply,
    reply_to,
    salvage_estop,
)
from protocol.transport import ServerSockets, is_loopback

log = logging.getLogger("g2p.daemon")

_WIRE_KINDS: dict[str, tuple[type, ...]] = {
    "str": (str,), "float": (int, float), "int": (int,), "bool": (bool,), "map": (dict, list),
}


def config_hash(config: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of a rig's config (a session compares it on resume)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()


@dataclass
class ActiveRun:
    """The run in progress."""

    record: RunRecord
    plan: RunPlan
    rows: np.ndarray
    writer: RowWriter
    stop: threading.Event
    stop_reason: str = "aborted on request"
    thread: threading.Thread | None = None
    result: LoopResult | None = None
    published: int = 0  #: next tick to publish on telemetry
    run_seq: int = 0  #: telemetry messages published for this run so far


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
        self.rig: Rig = create_rig(config.rig_name, config.rig, seed=config.seed)
        try:
            self.caps = self.rig.capabilities()
            self.rig_config_hash = config_hash(self.caps.config)
            self.clock: Clock = VirtualClock() if config.clock == "virtual" else RealClock()
            # sockets before the journal: a bad endpoint or key leaves nothing on disk
            self.sockets = ServerSockets(bind, telemetry, config.keys)
        except BaseException:
            self.rig.close()
            raise
        try:
            self.journal = Journal(config.journal, retention_days=config.retention_days,
                                   retention_mb=config.retention_mb)
        except BaseException:
            self.sockets.close()
            self.rig.close()
            raise
        self.rig_lock = threading.Lock()
        self.active: ActiveRun | None = None
        self.estopped: str | None = None
        self.outputs = "off"
        self.idle_since = time.monotonic()
        self.shutdown_requested = threading.Event()
        self.telemetry_seq = 0
        self.started = time.time()
        self.watchdog = Watchdog()  # systemd READY=1 / WATCHDOG=1 (no-op outside systemd)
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
            "rig": self.caps.name,
        }
        write_atomic(self.config.ready_file, json.dumps(info))

    def serve(self) -> None:
        """Answer requests until SIGTERM/SIGINT; then stop the run, idle, close."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.shutdown_requested.set())
        # The loop thread waits for the GIL whenever the main thread runs Python; a 1 ms
        # switch interval (default 5 ms) bounds that wait well under one 12.8 ms tick.
        sys.setswitchinterval(0.001)
        self.journal.apply_retention()
        event(log, "serving", event="serving", endpoint=self.sockets.endpoint,
              telemetry=self.sockets.telemetry_endpoint, rig=self.caps.name,
              clock=self.config.clock, curve=self.config.keys is not None)
        self.write_ready_file()
        self.watchdog.ready()
        poller = zmq.Poller()
        poller.register(self.sockets.router, zmq.POLLIN)
        try:
            while not self.shutdown_requested.is_set():
                if poller.poll(20):
                    self._receive()
                self._housekeeping()
                active = self.active  # pings only while this loop runs and the run progresses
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
        reply = self.dispatch(data)
        if not self.sockets.send(peer, reply):
            event(log, "reply undeliverable (peer gone)", event="reply_lost", type=reply.type)

    def dispatch(self, data: bytes) -> Envelope:
        """Decode, validate and handle one request; every failure becomes an error reply."""
        request_id = UNKNOWN_REQUEST_ID
        try:
            env = decode_envelope(data, MAX_MESSAGE_BYTES)
            request_id = env.id
            check_request(env)
            return reply_to(env, self.handlers[env.type](env))
        except ProtocolError as exc:
            salvaged = self._estop_anyway(data, exc)
            if salvaged is not None:
                return salvaged
            event(log, "request refused", event="refused", code=str(exc.code), error=exc.message)
            return error_reply(request_id, exc.code, exc.message, exc.details)
        except Exception as exc:
            log.exception("internal error handling a request")
            return error_reply(request_id, ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")

    def _housekeeping(self) -> None:
        active = self.active
        if active is not None:
            self._publish_progress(active)
            if active.thread is not None and not active.thread.is_alive():
                self._finish(active)
        elif (self.outputs == "idle"
              and time.monotonic() - self.idle_since > self.config.run.idle_timeout_s):
            with self.rig_lock:
                self.rig.off()
            self.outputs = "off"
            event(log, "outputs off after idle timeout", event="outputs", state="off")

    # -- handlers -------------------------------------------------------------------------

    def on_hello(self, env: Envelope) -> dict[str, Any]:
        run = self.config.run
        return {
            "protocol_version": PROTOCOL_VERSION,
            "supported_versions": sorted(SUPPORTED_VERSIONS),
            "software_version": protocol.__version__,
            "rig": self.caps.name,
            "rig_config_hash": self.rig_config_hash,
            "rate_hz": run.rate_hz,
            "min_rate_hz": max(run.min_rate_hz, self.caps.min_rate_hz),
            "max_rate_hz": min(run.max_rate_hz, self.caps.max_rate_hz),
            "activation_min": run.activation_min,
            "activation_max": run.activation_max,
            "max_ticks": run.max_ticks,
            "max_message_bytes": MAX_MESSAGE_BYTES,
            "max_fetch_rows": MAX_FETCH_ROWS,
            "features": {name: spec.to_wire() for name, spec in self.caps.features.items()},
            "telemetry_endpoint": self.sockets.telemetry_endpoint,
            "telemetry_decimation": self.config.telemetry_decimation,
            "clock": self.config.clock,
            "estopped": self.estopped is not None,
        }

    def on_start_run(self, env: Envelope) -> dict[str, Any]:
        body = env.body
        run_id: str = body["run_id"]
        requested = validate_activations(body["activations"], self.config.run.max_ticks)
        rate_hz = float(body.get("rate_hz", self.config.run.rate_hz))
        self._check_rate(rate_hz)
        options = self._check_options(body.get("options", {}))
        digest = activations_hash(requested)
        known = self.journal.get(run_id)
        if known is not None:  # idempotence before busy
            differs = [name for name, same in (
                ("activations", known.activations_sha256 == digest),
                ("options", self._with_defaults(known.meta.get("options", {}))
                 == self._with_defaults(options)),
                ("rate_hz", known.meta.get("rate_hz") == rate_hz)) if not same]
            if differs:
                raise ProtocolError(
                    ErrorCode.RUN_ID_CONFLICT,
                    f"run_id {run_id!r} is already used for a run with different "
                    f"{', '.join(differs)}",
                )
            return self._run_state(known)
        if self.journal.is_retired(run_id):
            raise ProtocolError(ErrorCode.RUN_ID_CONFLICT,
                                f"run_id {run_id!r} was run, fetched and removed by retention")
        if self.estopped is not None:
            raise ProtocolError(ErrorCode.ESTOPPED,
                                f"e-stop latched ({self.estopped}); send clear_estop first")
        self._refuse_if_busy()
        self._check_journal()
        run = self.config.run
        applied, clamped = clamp(requested, run.activation_min, run.activation_max)
        with self.rig_lock:
            try:
                self.rig.begin_run(run_id, applied, options, rate_hz)
            except RunRefused as exc:
                code = {"rate_hz": ErrorCode.BAD_RATE, "activations": ErrorCode.BAD_ACTIVATIONS
                        }.get(exc.field or "", ErrorCode.BAD_OPTION)
                raise ProtocolError(code, str(exc)) from None
        meta = {
            "run_id": run_id,
            "created": time.time(),
            "activations_sha256": digest,
            "n_ticks": len(requested),
            "rate_hz": rate_hz,
            "options": options,
            "rig": self.caps.name,
            "rig_config_hash": self.rig_config_hash,
            "activation_band": [run.activation_min, run.activation_max],
            "clock": self.config.clock,
            "software_version": protocol.__version__,
        }
        try:
            record = self.journal.create(run_id, meta, requested)
        except BaseException as exc:
            with self.rig_lock:
                self.rig.end_run()
            if isinstance(exc, JournalError):
                raise ProtocolError(ErrorCode.JOURNAL_UNAVAILABLE, f"{exc}; nothing was run") from None
            raise
        plan = RunPlan(run_id, requested, applied, clamped, rate_hz, run.activation_min,
                       settle_ticks=math.floor(run.settle_s * rate_hz + 0.5),
                       late_tolerance_ms=run.late_tolerance_ms)
        rows = empty_rows(len(requested))
        row_queue: queue.SimpleQueue[int] = queue.SimpleQueue()
        stop = threading.Event()  # the journal thread sets it too: no motion without a record
        active = ActiveRun(record, plan, rows,
                           RowWriter(self.journal, record, rows, row_queue, lambda _: stop.set()), stop)
        active.thread = threading.Thread(target=self._execute, args=(active, row_queue),
                                         name=f"run-{run_id}", daemon=True)
        self.active = active
        self.outputs = "running"
        active.writer.start()
        active.thread.start()
        event(log, "run started", event="run_start", run_id=run_id, ticks=len(requested),
              rate_hz=rate_hz, clamped_ticks=int(clamped.sum()), options=options)
        return self._run_state(record)

    def _refuse_if_busy(self) -> None:
        """`busy` while a run is in progress (one run at a time; nothing else while it runs)."""
        if self.active is not None:
            raise ProtocolError(ErrorCode.BUSY, f"run {self.active.record.run_id!r} is in progress",
                                {"current_run": self.active.record.run_id})

    def _check_journal(self) -> None:
        """Refuse a new run while the journal cannot be written (never move the motors
        without a record); a successful probe also writes out runs held in memory."""
        if not self.journal.held_in_memory:
            return  # journal.create is the test
        try:
            self.journal.check_writable()
        except JournalError as exc:
            raise ProtocolError(ErrorCode.JOURNAL_UNAVAILABLE,
                                f"{exc}; new runs are refused until it can be written") from None

    def _check_rate(self, rate_hz: float) -> None:
        lo = max(self.config.run.min_rate_hz, self.caps.min_rate_hz)
        hi = min(self.config.run.max_rate_hz, self.caps.max_rate_hz)
        if not (np.isfinite(rate_hz) and lo <= rate_hz <= hi):
            raise ProtocolError(ErrorCode.BAD_RATE,
                                f"rate_hz {rate_hz} is outside the allowed {lo}..{hi} Hz",
                                {"min_rate_hz": lo, "max_rate_hz": hi})

    def _check_options(self, options: dict[str, Any]) -> dict[str, Any]:
        for name, value in options.items():
            spec = self.caps.features.get(name)
            if spec is None:
                offered = ", ".join(sorted(self.caps.features)) or "none"
                raise ProtocolError(
                    ErrorCode.UNSUPPORTED_FEATURE,
                    f"options.{name}: the {self.caps.name} rig does not support this feature "
                    f"(it offers: {offered})",
                    {"option": name, "offered": sorted(self.caps.features)},
                )
            kinds = _WIRE_KINDS.get(spec.kind, ())
            if (isinstance(value, bool) and spec.kind != "bool") or not isinstance(value, kinds):
                raise ProtocolError(ErrorCode.BAD_OPTION,
                                    f"options.{name}: must be {spec.kind}, got {type(value).__name__}",
                                    {"option": name})
            if spec.choices and value not in spec.choices:
                raise ProtocolError(ErrorCode.BAD_OPTION,
                                    f"options.{name}: {value!r} is not one of {list(spec.choices)}",
                                    {"option": name, "choices": list(spec.choices)})
        return dict(options)

    def _with_defaults(self, options: Mapping[str, Any]) -> dict[str, Any]:
        """Options with every advertised default filled in: for idempotence, an option given
        with its default value is the same run as the option left out."""
        return {**{n: s.default for n, s in self.caps.features.items()}, **options}

    def on_status(self, env: Envelope) -> dict[str, Any]:
        run_id = env.body.get("run_id")
        if run_id is not None:
            return self._run_state(self._record(run_id))
        active = self.active
        return {
            "state": "estopped" if self.estopped else ("running" if active else "idle"),
            "estop_reason": self.estopped,
            "current_run": active.record.run_id if active else None,
            "outputs": self.outputs,
            "uptime_s": time.time() - self.started,
            "runs": len(self.journal.records),
            "journal_in_memory": self.journal.held_in_memory,
        }

    def on_fetch(self, env: Envelope) -> dict[str, Any]:
        record = self._record(env.body["run_id"])
        offset = env.body.get("offset", 0)
        max_rows = env.body.get("max_rows", DEFAULT_FETCH_ROWS)
        available = record.rows
        if not 0 <= offset <= available:
            raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                f"fetch: offset {offset} is outside 0..{available} (rows so far)",
                                {"field": "offset", "rows_available": available})
        if not 1 <= max_rows <= MAX_FETCH_ROWS:
            raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                f"fetch: max_rows {max_rows} is outside 1..{MAX_FETCH_ROWS}",
                                {"field": "max_rows"})
        stop = min(available, offset + max_rows)
        if self.active is not None and self.active.record is record:
            chunk = self.active.rows[offset:stop].copy()
        else:
            chunk = self.journal.read_rows(record.run_id, offset, stop)
        finished = record.summary is not None
        complete = finished and stop >= available
        if complete:
            self.journal.mark_fetched(record.run_id)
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
        records = list(self.journal)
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
            "runs": [{"run_id": r.run_id, "state": r.state, "rows": r.rows,
                      "n_ticks": r.meta["n_ticks"], "created": r.meta["created"],
                      "fetched": r.fetched} for r in page],
            "offset": offset,
            "total": len(records),
            "done": offset + len(page) >= len(records),
        }

    def on_abort(self, env: Envelope) -> dict[str, Any]:
        record = self._record(env.body["run_id"])
        active = self.active
        if active is None or active.record is not record:
            raise ProtocolError(ErrorCode.NOT_RUNNING,
                                f"run {record.run_id!r} is not running (state {record.state})")
        active.stop_reason = "aborted on request"
        active.stop.set()
        event(log, "abort requested", event="abort", run_id=record.run_id)
        return self._run_state(record)

    def on_estop(self, env: Envelope) -> dict[str, Any]:
        reason = env.body.get("reason")
        if not isinstance(reason, str) or not reason:
            reason = DEFAULT_ESTOP_REASON
        self.estopped = reason
        aborted = None
        if self.active is not None:
            aborted = self.active.record.run_id
            self.active.stop_reason = f"e-stop: {reason}"
            self.active.stop.set()
        else:
            with self.rig_lock:
                self.rig.off()
            self.outputs = "off"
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
        was = self.estopped
        self.estopped = None
        event(log, "e-stop cleared", event="clear_estop", was=was)
        return {"estopped": False, "was": was}

    def on_write_calibration(self, env: Envelope) -> dict[str, Any]:
        self._refuse_if_busy()
        result = write_calibration(self.config.config_path, env.body)
        event(log, "calibration written", event="calibration", **result)
        return result

    # -- runs -----------------------------------------------------------------------------

    def _record(self, run_id: str) -> RunRecord:
        record = self.journal.get(run_id)
        if record is None:
            raise ProtocolError(ErrorCode.UNKNOWN_RUN, f"no run with run_id {run_id!r}")
        return record

    def _run_state(self, record: RunRecord) -> dict[str, Any]:
        body: dict[str, Any] = {
            "run_id": record.run_id,
            "state": record.state,
            "rows": record.rows,
            "n_ticks": record.meta["n_ticks"],
            "created": record.meta["created"],
        }
        if record.summary is not None:
            body["summary"] = record.summary
        return body

    def _execute(self, active: ActiveRun, row_queue: queue.SimpleQueue[int]) -> None:
        """The run thread: real-time settings, the loop, idle outputs."""
        for line in apply_realtime(self.config.realtime and self.config.clock == "real",
                                   self.config.cpu):
            log.info("run %s: %s", active.record.run_id, line)
        guard = SafetyGuard(self.config.safety)
        with self.rig_lock, GcPaused(self.config.realtime):
            try:
                active.result = run_loop(self.rig, self.clock, active.plan, active.rows,
                                         row_queue, active.stop, guard)
            finally:
                try:
                    self.rig.end_run()
                except Exception:
                    log.exception("run %s: end_run failed", active.record.run_id)

    def _finish(self, active: ActiveRun) -> None:
        """Main thread, after the run thread ended: wait for the journal, write the summary."""
        active.writer.join()
        result = active.result or LoopResult("faulted", 0, "internal", "the run thread died")
        journal_error = active.writer.error
        if self.estopped is not None or journal_error is not None:
            # after an e-stop, or with no record being kept, the outputs go off
            with self.rig_lock:
                self.rig.off()
        state = result.state
        fault = None
        if result.fault_code:
            fault = {"code": result.fault_code, "message": result.message}
        message = active.stop_reason if state == "aborted" else result.message
        memory = None
        n_rows = min(result.rows, active.writer.written)  # what is on disk
        if journal_error is not None:
            message = f"journal write failed: {journal_error}"
            state, fault = "faulted", {"code": "journal_error", "message": message}
            n_rows = result.rows  # every row the loop logged is kept, in memory
            memory = MemoryCopy(active.plan.requested, active.rows[:n_rows])
        rows = active.rows[:n_rows]
        summary = summarise(rows, state, {
            "fault": fault,
            "message": message,
            "n_ticks": len(active.plan.applied),
            "clamped_ticks": int(active.plan.clamped[:n_rows].sum()),
            "settle_ticks": active.plan.settle_ticks,
            "timing": result.timing,
            "ended_at": time.time(),
        })
        self.journal.finish(active.record, summary, memory)
        self._publish_progress(active, final=True)
        self.active = None
        off = self.estopped or journal_error is not None or result.fault_code == "idle_failed"
        self.outputs = "off" if off else "idle"
        self.idle_since = time.monotonic()
        event(log, "run ended", event="run_end", run_id=active.record.run_id, state=state,
              rows=n_rows, reward_mm=summary["reward_mm"], fault=fault,
              outputs=self.outputs, timing=result.timing,
              in_memory=active.record.memory is not None)
        try:
            self.journal.apply_retention()
        except OSError as exc:
            log.error("journal retention failed: %s", exc)

    def _publish_progress(self, active: ActiveRun, final: bool = False) -> None:
        """Publish ticks 0, d, 2d, … that are on disk; with `final`, every one still pending
        and then the last message (the final state and the last row)."""
        done = active.record.rows if final else active.writer.written
        step = max(1, self.config.telemetry_decimation)
        while active.published < done:
            self._publish(active, active.published, "running", active.rows[active.published])
            active.published += step
        if final:
            self._publish(active, max(done - 1, 0), active.record.state,
                          active.rows[done - 1] if done else None)

    def _publish(self, active: ActiveRun, tick: int, state: str, row: np.void | None) -> None:
        self.telemetry_seq += 1
        body: dict[str, Any] = {
            "seq": self.telemetry_seq,
            "run_seq": active.run_seq,
            "run_id": active.record.run_id,
            "state": state,
            "tick": tick,
            "n_ticks": len(active.plan.applied),
        }
        active.run_seq += 1
        if row is not None:
            body.update({
                "t_s": float(row["t_start_s"]),
                "hip_deg": float(row["hip_deg"]),
                "knee_deg": float(row["knee_deg"]),
                "treadmill_mm": float(row["treadmill_mm"]),
                "activations": [float(row[f"act_m{m}"]) for m in range(3)],
                "power_w": [float(row[f"power_m{m}_w"]) for m in range(3)],
                "lateness_ms": float(row["lateness_ms"]),
            })
        try:
            self.sockets.pub.send(Envelope("telemetry", body).encode(), flags=zmq.NOBLOCK)
        except zmq.Again:
            pass  # best effort: a slow subscriber loses samples (seq shows it), the journal keeps them

    # -- shutdown -------------------------------------------------------------------------

    def shutdown(self) -> None:
        """Abort the active run, wait for it (outputs idle), close everything. Idempotent."""
        active = self.active
        try:
            if active is not None:
                active.stop_reason = "aborted: daemon shutting down"
                active.stop.set()
                if active.thread is not None:
                    active.thread.join()
                self._finish(active)
        finally:
            with self.rig_lock:
                self.rig.close()
            self.outputs = "off"
            event(log, "daemon stopped; outputs idled then closed", event="stopped")
            self.sockets.close()

