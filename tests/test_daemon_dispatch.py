"""Every request handler in-process: the real dispatch, lifecycle, journal and loop thread
with the fake rig on a gated virtual clock; no sockets, no subprocess (tests/daemon_inproc.py).

The same behaviours end to end, over CURVE in a daemon process, are in tests/test_daemon.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pi_controller.config import DaemonConfig, RunLimits
from pi_controller.errors import RigError
from pi_controller.runs import REPLACE_INTERVAL_S
from protocol import codec
from protocol.columns import COLUMN_NAMES, FLAG_FAULT, FLAG_KNEE_INVALID
from protocol.errors import RemoteError
from protocol.limits import MAX_FETCH_ROWS, MAX_LIST_RUNS, MAX_MESSAGE_BYTES
from protocol.messages import DEFAULT_ESTOP_REASON, UNKNOWN_REQUEST_ID, Envelope
from tests.daemon_inproc import InProcessDaemon
from tests.test_daemon import BAD_INPUTS


def acts(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 3))


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[InProcessDaemon]:
    """A daemon whose runs go as fast as the CPU allows."""
    d = InProcessDaemon(tmp_path)
    yield d
    d.close()


@pytest.fixture
def gated(tmp_path: Path) -> Iterator[InProcessDaemon]:
    """A daemon whose runs advance only by `clock.allow(ticks)`."""
    d = InProcessDaemon(tmp_path, gated=True)
    yield d
    d.close()


def error_of(daemon: InProcessDaemon, mtype: str, body: dict | None = None) -> RemoteError:
    with pytest.raises(RemoteError) as info:
        daemon.request(mtype, body)
    assert info.value.message
    return info.value


def fetch_all(daemon: InProcessDaemon, run_id: str, chunk: int) -> tuple[dict, list[dict]]:
    offset, pages = 0, []
    while True:
        page = daemon.request("fetch", {"run_id": run_id, "offset": offset, "max_rows": chunk})
        pages.append(page)
        offset += page["rows"]
        if page["done"] or page["rows"] == 0:
            break
    columns = {name: np.concatenate([p["columns"][name] for p in pages]) for name in COLUMN_NAMES}
    return columns, pages


# -- hello and status -------------------------------------------------------------------------

def test_hello_describes_the_rig_and_the_limits(daemon: InProcessDaemon) -> None:
    hello = daemon.request("hello")
    assert hello["rig"] == "fake" and hello["rate_hz"] == 78.0 and hello["max_ticks"] == 46800
    assert (hello["min_rate_hz"], hello["max_rate_hz"]) == (10.0, 200.0)  # the daemon's range
    assert set(hello["features"]) == {"fault", "feedback", "noise_seed"} and hello["estopped"] is False
    assert hello["max_message_bytes"] == MAX_MESSAGE_BYTES
    assert hello["max_fetch_rows"] == MAX_FETCH_ROWS
    assert len(hello["rig_config_hash"]) == 64


def test_status_follows_a_run_and_the_idle_timeout(tmp_path: Path) -> None:
    config = DaemonConfig(journal=tmp_path / "j", clock="virtual", realtime=False,
                          run=RunLimits(idle_timeout_s=0.05))
    d = InProcessDaemon(tmp_path, config, gated=True)
    try:
        status = d.request("status")
        assert (status["state"], status["outputs"], status["current_run"]) == ("idle", "off", None)
        d.request("start_run", {"run_id": "s", "activations": acts(20)})
        status = d.request("status")
        assert (status["state"], status["outputs"], status["current_run"]) == \
            ("running", "running", "s")
        d.clock.open()
        d.wait_done("s")
        assert d.request("status")["outputs"] == "idle"
        d.runs.idle_since -= 1.0  # the timeout has passed
        d.poll()
        status = d.request("status")
        assert (status["state"], status["outputs"], status["runs"]) == ("idle", "off", 1)
    finally:
        d.close()


# -- start_run, fetch, list_runs --------------------------------------------------------------

def test_a_run_is_fetched_in_pages(daemon: InProcessDaemon) -> None:
    seq = acts(2500)
    state = daemon.request("start_run", {"run_id": "r1", "activations": seq})
    assert state["state"] == "running" and state["n_ticks"] == 2500 and state["rows"] <= 2500
    final = daemon.wait_done("r1")
    assert final["state"] == "complete" and final["rows"] == 2500
    columns, pages = fetch_all(daemon, "r1", 1000)
    assert [(p["offset"], p["rows"], p["done"]) for p in pages] == \
        [(0, 1000, False), (1000, 1000, False), (2000, 500, True)]
    assert all(p["rows_available"] == 2500 and p["summary"] == final["summary"] for p in pages)
    np.testing.assert_array_equal(columns["tick"], np.arange(2500))
    np.testing.assert_array_equal(np.stack([columns[f"req_m{m}"] for m in range(3)], 1), seq)
    applied = np.stack([columns[f"act_m{m}"] for m in range(3)], 1)
    np.testing.assert_array_equal(applied, np.clip(seq, 0.15, 1.0))
    summary = final["summary"]
    assert summary["clamped_ticks"] == int(np.any(seq < 0.15, axis=1).sum())
    assert summary["belt_travel_mm"] == pytest.approx(columns["treadmill_mm"][-1])
    assert summary["reward_mm"] == summary["belt_travel_mm"]  # the deprecated name, version 1
    runs = daemon.request("list_runs")["runs"]
    assert [(r["run_id"], r["state"], r["rows"], r["fetched"]) for r in runs] == \
        [("r1", "complete", 2500, True)]


def test_fetching_a_run_in_progress_gives_the_rows_so_far(gated: InProcessDaemon) -> None:
    gated.request("start_run", {"run_id": "p", "activations": acts(100)})
    gated.clock.allow(30)
    state = gated.wait_rows("p", 30)
    assert state["state"] == "running" and state["rows"] == 30  # tick 30 waits for its permit
    page = gated.request("fetch", {"run_id": "p", "offset": 10, "max_rows": 50})
    assert (page["offset"], page["rows"], page["rows_available"], page["done"]) == (10, 20, 30, False)
    assert "summary" not in page
    np.testing.assert_array_equal(page["columns"]["tick"], np.arange(10, 30))
    error = error_of(gated, "fetch", {"run_id": "p", "offset": 31})
    assert error.code == "bad_message" and error.details == {"field": "offset", "rows_available": 30}
    assert gated.request("fetch", {"run_id": "p", "offset": 30})["rows"] == 0
    assert not gated.runs.journal.get("p").fetched  # type: ignore[union-attr]


@pytest.mark.parametrize(("body", "field"), [
    ({"offset": -1}, "offset"), ({"max_rows": 0}, "max_rows"),
    ({"max_rows": MAX_FETCH_ROWS + 1}, "max_rows"), ({"offset": 21}, "offset"),
])
def test_fetch_refuses_bad_pages(daemon: InProcessDaemon, body: dict, field: str) -> None:
    daemon.request("start_run", {"run_id": "c1", "activations": acts(20)})
    daemon.wait_done("c1")
    error = error_of(daemon, "fetch", {"run_id": "c1", **body})
    assert error.code == "bad_message" and error.details["field"] == field
    assert error_of(daemon, "fetch", {"run_id": "nobody"}).code == "unknown_run"


def test_list_runs_pages_oldest_first(daemon: InProcessDaemon) -> None:
    for i in range(5):
        daemon.request("start_run", {"run_id": f"l{i}", "activations": acts(3, i)})
        daemon.wait_done(f"l{i}")
    pages = [daemon.request("list_runs", {"offset": o, "max_runs": 2}) for o in (0, 2, 4)]
    assert [[r["run_id"] for r in p["runs"]] for p in pages] == [["l0", "l1"], ["l2", "l3"], ["l4"]]
    assert [(p["offset"], p["total"], p["done"]) for p in pages] == \
        [(0, 5, False), (2, 5, False), (4, 5, True)]
    assert daemon.request("list_runs", {"offset": 5}) == \
        {"runs": [], "offset": 5, "total": 5, "done": True}
    for body, field in (({"offset": 6}, "offset"), ({"offset": -1}, "offset"),
                        ({"max_runs": 0}, "max_runs"), ({"max_runs": MAX_LIST_RUNS + 1}, "max_runs")):
        error = error_of(daemon, "list_runs", body)
        assert error.code == "bad_message" and error.details["field"] == field, body


# -- idempotence and busy ---------------------------------------------------------------------

def test_idempotent_resend_conflict_and_busy(gated: InProcessDaemon) -> None:
    seq = acts(50)
    gated.request("start_run", {"run_id": "a", "activations": seq})
    again = gated.request("start_run", {"run_id": "a", "activations": seq, "rate_hz": 78.0})
    assert again["run_id"] == "a" and again["state"] == "running"
    for body, differs in (({"activations": acts(10)}, "activations"),
                          ({"activations": seq, "rate_hz": 100.0}, "rate_hz"),
                          ({"activations": seq, "options": {"fault": {"kind": "stuck",
                                                                      "device": "hip"}}}, "options")):
        error = error_of(gated, "start_run", {"run_id": "a", **body})
        assert error.code == "run_id_conflict" and differs in error.message
    busy = error_of(gated, "start_run", {"run_id": "b", "activations": acts(10)})
    assert busy.code == "busy" and busy.details == {"current_run": "a"}
    calibration = error_of(gated, "write_calibration", {"zero_deg": {"hip": 0.0, "knee": 0.0}})
    assert calibration.code == "busy" and calibration.details == {"current_run": "a"}
    gated.clock.open()
    done = gated.wait_done("a")
    assert done["state"] == "complete"
    resent = gated.request("start_run", {"run_id": "a", "activations": seq})
    assert resent["state"] == "complete" and resent["summary"] == done["summary"]
    assert [r["run_id"] for r in gated.request("list_runs")["runs"]] == ["a"]


# -- abort and e-stop -------------------------------------------------------------------------

def test_abort_stops_its_run_between_ticks(gated: InProcessDaemon) -> None:
    gated.request("start_run", {"run_id": "old", "activations": acts(5)})
    gated.clock.allow(5)
    gated.wait_done("old")
    gated.request("start_run", {"run_id": "new", "activations": acts(780)})
    assert error_of(gated, "abort", {"run_id": "old"}).code == "not_running"
    assert error_of(gated, "abort", {"run_id": "never"}).code == "unknown_run"
    gated.clock.allow(20)
    gated.wait_rows("new", 20)
    assert gated.request("abort", {"run_id": "new"})["state"] == "running"  # until the loop stops
    gated.clock.open()  # tick 20 was waiting for its deadline: the stop ends that wait
    final = gated.wait_done("new")
    assert final["state"] == "aborted" and final["rows"] == 20
    assert final["summary"]["message"] == "aborted on request"
    columns, _ = fetch_all(gated, "new", 1000)
    np.testing.assert_array_equal(columns["tick"], np.arange(20))
    assert gated.request("status")["outputs"] == "idle"


def test_estop_latches_until_cleared(gated: InProcessDaemon) -> None:
    gated.request("start_run", {"run_id": "e1", "activations": acts(780)})
    gated.clock.allow(10)
    gated.wait_rows("e1", 10)
    assert gated.request("estop", {"reason": "test"}) == \
        {"estopped": True, "reason": "test", "aborted_run": "e1"}
    gated.clock.open()
    final = gated.wait_done("e1")
    assert final["state"] == "aborted" and final["summary"]["message"] == "e-stop: test"
    status = gated.request("status")
    assert (status["state"], status["estop_reason"], status["outputs"]) == ("estopped", "test", "off")
    assert gated.request("hello")["estopped"] is True
    refused = error_of(gated, "start_run", {"run_id": "e2", "activations": acts(5)})
    assert refused.code == "estopped" and "test" in refused.message
    assert gated.request("clear_estop") == {"estopped": False, "was": "test"}
    assert gated.request("clear_estop") == {"estopped": False, "was": None}
    gated.request("start_run", {"run_id": "e2", "activations": acts(5)})
    assert gated.wait_done("e2")["state"] == "complete"


def test_estop_between_runs_sets_the_outputs_off(daemon: InProcessDaemon) -> None:
    daemon.request("start_run", {"run_id": "i", "activations": acts(5)})
    daemon.wait_done("i")
    assert daemon.request("status")["outputs"] == "idle"
    reply = daemon.request("estop", {"reason": ""})
    assert reply == {"estopped": True, "reason": DEFAULT_ESTOP_REASON, "aborted_run": None}
    assert daemon.request("status")["outputs"] == "off"


@pytest.mark.parametrize("message", [
    {"v": 99, "type": "estop", "id": "x1", "body": {"reason": "v99"}},
    {"v": 1, "type": "estop", "body": "not a map"},
    {"v": 1, "type": "estop", "id": "x3", "body": {"reason": 5}},
])
def test_a_malformed_estop_still_latches(gated: InProcessDaemon, message: dict) -> None:
    gated.request("start_run", {"run_id": "m", "activations": acts(100)})
    reply = gated.send(codec.encode(message))
    assert reply.type == "estop_reply" and reply.id == message.get("id", UNKNOWN_REQUEST_ID)
    assert reply.body["estopped"] is True and reply.body["aborted_run"] == "m"
    assert reply.body["ignored"]
    gated.clock.open()
    assert gated.wait_done("m")["state"] == "aborted"
    assert gated.request("status")["state"] == "estopped"


# -- bad requests -----------------------------------------------------------------------------

@pytest.mark.parametrize(("name", "body", "code"), BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_start_runs_never_move_the_motors(daemon: InProcessDaemon, name: str, body: dict,
                                              code: str) -> None:
    error = error_of(daemon, "start_run", {"run_id": f"bad-{name}", **body})
    assert error.code == code
    status = daemon.request("status")
    assert status["outputs"] == "off" and status["state"] == "idle"
    assert daemon.request("list_runs")["runs"] == []
    assert not list(daemon.runs.journal.runs_dir.iterdir())


def test_the_details_of_start_run_refusals(daemon: InProcessDaemon) -> None:
    seq = acts(10)
    rate = error_of(daemon, "start_run", {"run_id": "x", "activations": seq, "rate_hz": 1.0})
    assert rate.details == {"min_rate_hz": 10.0, "max_rate_hz": 200.0}
    assert error_of(daemon, "start_run", {"run_id": "x", "activations": seq,
                                          "rate_hz": float("nan")}).code == "bad_rate"
    feature = error_of(daemon, "start_run", {"run_id": "x", "activations": seq,
                                             "options": {"warp": 1}})
    assert feature.details == {"option": "warp", "offered": ["fault", "feedback", "noise_seed"]}
    refused = error_of(daemon, "start_run", {"run_id": "x", "activations": seq,
                                             "options": {"fault": {"kind": "gremlins"}}})
    assert refused.code == "bad_option" and refused.details == {"option": "fault"}
    long = error_of(daemon, "start_run", {"run_id": "x", "activations": np.full((46801, 3), 0.5)})
    assert long.details == {"n_ticks": 46801, "max_ticks": 46800}


@pytest.mark.parametrize(("data", "code", "reply_id"), [
    (b"\xc1 not msgpack", "bad_message", UNKNOWN_REQUEST_ID),
    (codec.encode([1, 2, 3]), "bad_message", UNKNOWN_REQUEST_ID),
    (Envelope("warp", {}, id="w").encode(), "unknown_type", "w"),
    (Envelope("hello", {}, id="v", v=7).encode(), "unsupported_version", "v"),
    (Envelope("start_run", {"activations": np.zeros((1, 3))}, id="m").encode(), "bad_message", "m"),
    (Envelope("abort", {"run_id": 5}, id="t").encode(), "bad_message", "t"),
    (Envelope("status", {"run_id": "../x"}, id="i").encode(), "bad_run_id", "i"),
    (b"\x00" * (MAX_MESSAGE_BYTES + 1), "too_large", UNKNOWN_REQUEST_ID),
    # Named ids: the encoded envelopes hold a timestamp, and pytest-xdist needs every worker
    # to collect the same test ids.
], ids=["not-msgpack", "not-a-map", "unknown-type", "unsupported-version", "bad-body",
        "bad-run-id-type", "bad-run-id", "too-large"])
def test_bad_envelopes_get_one_error_reply(daemon: InProcessDaemon, data: bytes, code: str,
                                           reply_id: str) -> None:
    reply = daemon.send(data)
    assert reply.type == "error" and reply.id == reply_id
    assert reply.body["code"] == code and reply.body["message"]


def test_stray_fields_are_ignored(daemon: InProcessDaemon) -> None:
    state = daemon.request("start_run", {"run_id": "s", "activations": acts(5), "colour": "red"})
    assert state["run_id"] == "s"
    assert daemon.wait_done("s")["state"] == "complete"


# -- the end of a run -------------------------------------------------------------------------

def test_a_faulted_run_is_recorded_and_the_next_one_runs(daemon: InProcessDaemon) -> None:
    fault = {"kind": "encoder_timeout", "device": "knee", "from_tick": 30}
    daemon.request("start_run", {"run_id": "f1", "activations": acts(200), "options": {"fault": fault}})
    final = daemon.wait_done("f1")
    assert final["state"] == "faulted" and final["summary"]["fault"]["code"] == "encoder_failure"
    assert final["rows"] == 35  # 30 good ticks, 4 bad reads, and the 5th, which ended the run
    columns, _ = fetch_all(daemon, "f1", 1000)
    assert columns["flags"][34] & FLAG_FAULT and columns["flags"][34] & FLAG_KNEE_INVALID
    assert not np.any(columns["flags"][:34] & FLAG_FAULT)
    daemon.request("start_run", {"run_id": "f2", "activations": acts(20)})
    assert daemon.wait_done("f2")["state"] == "complete"


def test_a_dead_executor_is_replaced_before_a_run_or_the_run_is_refused_naming_why(
        daemon: InProcessDaemon, monkeypatch: pytest.MonkeyPatch) -> None:
    executor = daemon.runs.executor
    attempts: list[str] = []

    def replace_fails() -> None:
        attempts.append(str(executor.death))
        raise RigError("no loop process could be started")

    monkeypatch.setattr(executor, "death", "killed by SIGKILL", raising=False)
    monkeypatch.setattr(executor, "replace", replace_fails)
    refused = error_of(daemon, "start_run", {"run_id": "d1", "activations": acts(10)})
    assert refused.code == "internal" and "killed by SIGKILL" in refused.message
    assert attempts == ["killed by SIGKILL"]
    assert daemon.runs.journal.get("d1") is None  # nothing journaled, nothing moved
    error_of(daemon, "start_run", {"run_id": "d1", "activations": acts(10)})
    assert len(attempts) == 1  # at most one attempt every REPLACE_INTERVAL_S

    def replace_works() -> None:
        attempts.append("replaced")
        executor.death = None

    monkeypatch.setattr(executor, "replace", replace_works)
    daemon.runs.replaced_at -= REPLACE_INTERVAL_S
    daemon.request("start_run", {"run_id": "d1", "activations": acts(10)})
    assert attempts[-1] == "replaced" and daemon.wait_done("d1")["state"] == "complete"


def test_a_run_ends_only_when_the_main_thread_has_written_its_summary(gated: InProcessDaemon) -> None:
    gated.request("start_run", {"run_id": "w", "activations": acts(10)})
    active = gated.runs.active
    assert active is not None
    gated.clock.open()
    assert active.execution.ended.wait(10)
    # ended, but nothing is finished until the main thread's poll
    assert gated.runs.active is active and active.record.summary is None
    assert gated.dispatcher.dispatch(Envelope("status", {"run_id": "w"}).encode()).body["state"] \
        == "running"
    gated.poll()
    assert gated.runs.active is None and active.record.summary is not None
    assert gated.request("status", {"run_id": "w"})["rows"] == 10


def test_telemetry_publishes_decimated_rows_then_the_end(daemon: InProcessDaemon) -> None:
    daemon.request("start_run", {"run_id": "tm", "activations": acts(41)})
    daemon.wait_done("tm")
    messages = daemon.telemetry
    assert [m["tick"] for m in messages] == [*range(0, 41, 3), 40]  # decimation 3, then the last
    assert [m["seq"] for m in messages] == list(range(1, len(messages) + 1))
    assert [m["run_seq"] for m in messages] == list(range(len(messages)))
    assert {m["state"] for m in messages[:-1]} == {"running"} and messages[-1]["state"] == "complete"
    assert all(m["run_id"] == "tm" and m["n_ticks"] == 41 for m in messages)


def test_shutdown_mid_run_aborts_and_keeps_the_rows(tmp_path: Path) -> None:
    d = InProcessDaemon(tmp_path, gated=True)
    d.request("start_run", {"run_id": "t1", "activations": acts(780)})
    d.clock.allow(40)
    d.wait_rows("t1", 40)
    d.close()
    assert str(d.runs.outputs) == "off"
    restarted = InProcessDaemon(tmp_path, replace(d.config))
    try:
        state = restarted.request("status", {"run_id": "t1"})
        assert state["state"] == "aborted" and "shutting down" in state["summary"]["message"]
        columns, _ = fetch_all(restarted, "t1", 1000)
        np.testing.assert_array_equal(columns["tick"], np.arange(state["rows"]))
        assert state["rows"] == 40  # tick 40 was waiting for its permit when the stop came
    finally:
        restarted.close()
