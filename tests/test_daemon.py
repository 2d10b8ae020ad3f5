"""The daemon as a real subprocess with the fake rig over CURVE."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from protocol.columns import COLUMN_NAMES, FLAG_FAULT, FLAG_KNEE_INVALID
from protocol.errors import RemoteError
from protocol.telemetry import TelemetrySubscriber
from protocol.transport import Client
from tests.daemon_proc import DaemonProcess, KeySet, start_daemon

pytestmark = pytest.mark.slow


def acts(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 3))


def wait_done(client: Client, run_id: str, timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        body = client.request("status", {"run_id": run_id}).body
        if body["state"] != "running":
            return body
        time.sleep(0.02)
    raise AssertionError(f"run {run_id} did not finish")


def wait_rows(client: Client, run_id: str, rows: int) -> None:
    deadline = time.monotonic() + 30
    while client.request("status", {"run_id": run_id}).body["rows"] < rows:
        assert time.monotonic() < deadline
        time.sleep(0.02)


def fetch_all(client: Client, run_id: str, chunk: int = 1000) -> tuple[dict, dict]:
    offset, parts, last = 0, [], {}
    while True:
        last = client.request("fetch", {"run_id": run_id, "offset": offset, "max_rows": chunk}).body
        parts.append(last["columns"])
        offset += last["rows"]
        if last["done"] or last["rows"] == 0:
            break
    columns = {name: np.concatenate([p[name] for p in parts]) for name in COLUMN_NAMES}
    return columns, last


def test_run_poll_fetch(daemon: DaemonProcess) -> None:
    client = daemon.client()
    hello = client.request("hello").body
    assert hello["rig"] == "fake" and hello["rate_hz"] == 78.0 and hello["max_ticks"] == 46800
    seq = acts(2500)
    state = client.request("start_run", {"run_id": "s1-run1", "activations": seq}).body
    assert state["state"] == "running" and state["n_ticks"] == 2500
    final = wait_done(client, "s1-run1")
    assert final["state"] == "complete" and final["rows"] == 2500
    columns, last = fetch_all(client, "s1-run1")
    assert last["done"] and last["summary"]["state"] == "complete"
    np.testing.assert_array_equal(columns["tick"], np.arange(2500))
    np.testing.assert_array_equal(np.stack([columns[f"req_m{m}"] for m in range(3)], 1), seq)
    applied = np.stack([columns[f"act_m{m}"] for m in range(3)], 1)
    np.testing.assert_array_equal(applied, np.clip(seq, 0.15, 1.0))
    assert last["summary"]["clamped_ticks"] == int(np.any(seq < 0.15, axis=1).sum())
    assert last["summary"]["belt_travel_mm"] == pytest.approx(columns["treadmill_mm"][-1])
    runs = client.request("list_runs").body["runs"]
    assert [(r["run_id"], r["state"], r["fetched"]) for r in runs] == [("s1-run1", "complete", True)]


def test_idempotent_resend_conflict_and_busy(tmp_path: Path, keys: KeySet) -> None:
    with_real_clock = start_daemon(tmp_path, keys, clock="real")
    try:
        client = with_real_clock.client()
        long_seq = acts(78 * 3)
        client.request("start_run", {"run_id": "a", "activations": long_seq})
        again = client.request("start_run", {"run_id": "a", "activations": long_seq}).body
        assert again["run_id"] == "a" and again["state"] == "running"
        with pytest.raises(RemoteError) as conflict:
            client.request("start_run", {"run_id": "a", "activations": acts(10)})
        assert conflict.value.code == "run_id_conflict"
        with pytest.raises(RemoteError) as busy:
            client.request("start_run", {"run_id": "b", "activations": acts(10)})
        assert busy.value.code == "busy"
        done = wait_done(client, "a")
        assert done["state"] == "complete"
        resent = client.request("start_run", {"run_id": "a", "activations": long_seq}).body
        assert resent["state"] == "complete" and resent["summary"] == done["summary"]
        assert [r["run_id"] for r in client.request("list_runs").body["runs"]] == ["a"]
    finally:
        with_real_clock.stop()


def test_abort_names_its_run(tmp_path: Path, keys: KeySet) -> None:
    proc = start_daemon(tmp_path, keys, clock="real")
    try:
        client = proc.client()
        client.request("start_run", {"run_id": "old", "activations": acts(5)})
        wait_done(client, "old")
        client.request("start_run", {"run_id": "new", "activations": acts(78 * 10)})
        with pytest.raises(RemoteError) as stale:
            client.request("abort", {"run_id": "old"})
        assert stale.value.code == "not_running"
        with pytest.raises(RemoteError) as unknown:
            client.request("abort", {"run_id": "never"})
        assert unknown.value.code == "unknown_run"
        assert client.request("status", {"run_id": "new"}).body["state"] == "running"
        wait_rows(client, "new", 20)
        client.request("abort", {"run_id": "new"})
        final = wait_done(client, "new")
        assert final["state"] == "aborted"
        assert 20 <= final["rows"] < 78 * 10
        columns, _ = fetch_all(client, "new")
        assert len(columns["tick"]) == final["rows"]
    finally:
        proc.stop()


def test_estop_latches_until_cleared(tmp_path: Path, keys: KeySet) -> None:
    proc = start_daemon(tmp_path, keys, clock="real")
    try:
        client = proc.client()
        client.request("start_run", {"run_id": "e1", "activations": acts(78 * 10)})
        wait_rows(client, "e1", 10)
        reply = client.request("estop", {"reason": "test"}).body
        assert reply == {"estopped": True, "reason": "test", "aborted_run": "e1"}
        assert wait_done(client, "e1")["state"] == "aborted"
        status = client.request("status").body
        assert status["state"] == "estopped" and status["outputs"] == "off"
        with pytest.raises(RemoteError) as refused:
            client.request("start_run", {"run_id": "e2", "activations": acts(5)})
        assert refused.value.code == "estopped"
        client.request("clear_estop")
        client.request("start_run", {"run_id": "e2", "activations": acts(5)})
        assert wait_done(client, "e2")["state"] == "complete"
    finally:
        proc.stop()


def test_faulted_run_is_recorded(daemon: DaemonProcess) -> None:
    client = daemon.client()
    fault = {"kind": "encoder_timeout", "device": "knee", "from_tick": 30}
    client.request("start_run", {"run_id": "f1", "activations": acts(200), "options": {"fault": fault}})
    final = wait_done(client, "f1")
    assert final["state"] == "faulted"
    assert final["summary"]["fault"]["code"] == "encoder_failure"
    assert final["rows"] == 35  # 30 good ticks, 4 bad reads, and the 5th, which ended the run
    columns, _ = fetch_all(client, "f1")
    flags = columns["flags"]
    assert flags[34] & FLAG_FAULT and flags[34] & FLAG_KNEE_INVALID  # the faulting tick, flagged
    assert not np.any(flags[:34] & FLAG_FAULT)
    client.request("start_run", {"run_id": "f2", "activations": acts(20)})
    assert wait_done(client, "f2")["state"] == "complete"


def test_joint_soft_limit_faults(tmp_path: Path, keys: KeySet) -> None:
    config = tmp_path / "narrow.toml"
    config.write_text("[safety]\nhip_deg = [-5.0, 5.0]\n")
    proc = start_daemon(tmp_path, keys, config=config)
    try:
        client = proc.client()
        client.request("start_run", {"run_id": "j1", "activations": np.tile([0.15, 1.0, 0.15], (200, 1))})
        final = wait_done(client, "j1")
        assert final["state"] == "faulted" and final["summary"]["fault"]["code"] == "joint_limit"
        columns, _ = fetch_all(client, "j1")
        assert columns["flags"][-1] & FLAG_FAULT and abs(columns["hip_deg"][-1]) > 5.0
    finally:
        proc.stop()


def test_sigterm_mid_run_idles_and_keeps_the_journal(tmp_path: Path, keys: KeySet) -> None:
    proc = start_daemon(tmp_path, keys, clock="real")
    client = proc.client()
    client.request("start_run", {"run_id": "t1", "activations": acts(78 * 20)})
    wait_rows(client, "t1", 40)
    client.close()
    proc.signal(signal.SIGTERM)
    assert proc.proc.wait(20) == 0
    events = proc.log_events()
    end = next(e for e in events if e.get("event") == "run_end")
    assert end["state"] == "aborted" and end["outputs"] == "idle"
    assert events[-1]["event"] == "stopped"
    restarted = start_daemon(tmp_path, keys, journal=proc.journal)
    try:
        client = restarted.client()
        state = client.request("status", {"run_id": "t1"}).body
        assert state["state"] == "aborted"
        assert "shutting down" in state["summary"]["message"]
        columns, last = fetch_all(client, "t1")
        assert len(columns["tick"]) == state["rows"] >= 40
        np.testing.assert_array_equal(columns["tick"], np.arange(state["rows"]))
    finally:
        restarted.stop()


def test_sigkill_mid_run_leaves_an_incomplete_fetchable_run(tmp_path: Path, keys: KeySet) -> None:
    proc = start_daemon(tmp_path, keys, clock="real")
    client = proc.client()
    client.request("start_run", {"run_id": "done1", "activations": acts(10)})
    wait_done(client, "done1")
    earlier, _ = fetch_all(client, "done1")
    client.request("start_run", {"run_id": "k1", "activations": acts(78 * 30)})
    wait_rows(client, "k1", 150)  # rows flushed to disk at least every 0.5 s
    time.sleep(0.7)
    client.close()
    proc.signal(signal.SIGKILL)
    proc.proc.wait(10)
    restarted = start_daemon(tmp_path, keys, journal=proc.journal)
    try:
        client = restarted.client()
        runs = {r["run_id"]: r for r in client.request("list_runs").body["runs"]}
        assert runs["k1"]["state"] == "incomplete"
        assert runs["k1"]["rows"] >= 150
        columns, last = fetch_all(client, "k1")
        assert last["summary"]["fault"]["code"] == "daemon_crash"
        np.testing.assert_array_equal(columns["tick"], np.arange(runs["k1"]["rows"]))
        again, _ = fetch_all(client, "done1")
        for name in COLUMN_NAMES:
            np.testing.assert_array_equal(again[name], earlier[name])
    finally:
        restarted.stop()


def test_telemetry_streams_during_a_run(tmp_path: Path, keys: KeySet) -> None:
    proc = start_daemon(tmp_path, keys, clock="real")
    try:
        client = proc.client()
        endpoint = client.request("hello").body["telemetry_endpoint"]
        sub = TelemetrySubscriber(endpoint, keys.client_keys())
        time.sleep(0.3)  # a late subscriber misses messages: PUB/SUB is best effort
        client.request("start_run", {"run_id": "tm", "activations": acts(78 * 2)})
        messages = [m.body for m in sub.stream(timeout_s=1.5)]
        sub.close()
        assert len(messages) > 10
        assert all(m["run_id"] == "tm" for m in messages)
        seqs = [m["seq"] for m in messages]
        assert seqs == sorted(seqs)
        assert messages[-1]["state"] == "complete"
        assert {"hip_deg", "knee_deg", "treadmill_mm", "power_w", "lateness_ms"} <= set(messages[0])
    finally:
        proc.stop()


BAD_INPUTS = [
    ("nan", {"activations": np.full((10, 3), np.nan)}, "bad_activations"),
    ("inf", {"activations": np.full((10, 3), np.inf)}, "bad_activations"),
    ("n_by_2", {"activations": np.full((10, 2), 0.5)}, "bad_activations"),
    ("n_by_4", {"activations": np.full((10, 4), 0.5)}, "bad_activations"),
    ("one_d", {"activations": np.full(30, 0.5)}, "bad_activations"),
    ("empty", {"activations": np.zeros((0, 3))}, "bad_activations"),
    ("bool_dtype", {"activations": np.ones((10, 3), dtype=bool)}, "bad_activations"),
    ("not_an_array", {"activations": [[0.5, 0.5, 0.5]]}, "bad_message"),
    ("above_one", {"activations": np.full((10, 3), 1.5)}, "bad_activations"),
    ("negative", {"activations": np.full((10, 3), -0.1)}, "bad_activations"),
    ("too_long", {"activations": np.full((46801, 3), 0.5)}, "too_long"),
    ("rate_low", {"activations": np.full((10, 3), 0.5), "rate_hz": 1.0}, "bad_rate"),
    ("rate_high", {"activations": np.full((10, 3), 0.5), "rate_hz": 5000.0}, "bad_rate"),
    ("feature", {"activations": np.full((10, 3), 0.5), "options": {"scene": "air"}},
     "unsupported_feature"),
    ("feature_kind", {"activations": np.full((10, 3), 0.5), "options": {"fault": 3}}, "bad_option"),
    ("feature_value", {"activations": np.full((10, 3), 0.5), "options": {"fault": {"kind": "x"}}},
     "bad_option"),
    ("run_id_slash", {"activations": np.full((10, 3), 0.5), "run_id": "a/b"}, "bad_run_id"),
]


def test_bad_inputs_never_move_the_motors(daemon: DaemonProcess) -> None:
    client = daemon.client()
    for name, body, code in BAD_INPUTS:
        with pytest.raises(RemoteError) as info:
            client.request("start_run", {"run_id": f"bad-{name}", **body})
        assert info.value.code == code, name
        assert info.value.message, name
        status = client.request("status").body
        assert status["outputs"] == "off" and status["state"] == "idle", name
        assert client.request("list_runs").body["runs"] == [], name
    with pytest.raises(RemoteError) as unknown:
        client.request("fetch", {"run_id": "nobody"})
    assert unknown.value.code == "unknown_run"
    client.request("start_run", {"run_id": "good", "activations": acts(20)})
    assert wait_done(client, "good")["state"] == "complete"


def test_more_bad_requests_and_conflicts(daemon: DaemonProcess) -> None:
    client = daemon.client()
    seq = acts(20)
    client.request("start_run", {"run_id": "c1", "activations": seq})
    wait_done(client, "c1")
    for body in ({"offset": -1}, {"max_rows": 0}, {"max_rows": 50_001}):
        with pytest.raises(RemoteError) as info:
            client.request("fetch", {"run_id": "c1", **body})
        assert info.value.code == "bad_message", body
    with pytest.raises(RemoteError) as nan_rate:
        client.request("start_run", {"run_id": "c2", "activations": seq, "rate_hz": float("nan")})
    assert nan_rate.value.code == "bad_rate"
    for body, field in (({"rate_hz": 100.0}, "rate_hz"),
                        ({"options": {"fault": {"kind": "stuck", "device": "hip"}}}, "options")):
        with pytest.raises(RemoteError) as conflict:
            client.request("start_run", {"run_id": "c1", "activations": seq, **body})
        assert conflict.value.code == "run_id_conflict" and field in conflict.value.message
    same = client.request("start_run", {"run_id": "c1", "activations": seq, "rate_hz": 78.0}).body
    assert same["state"] == "complete"
    reply = client.request("estop", {"reason": ""}).body
    assert reply["estopped"] is True and reply["reason"] == "e-stop command"
    client.request("clear_estop")
