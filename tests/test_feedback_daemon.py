"""Feedback runs against the real daemon (a subprocess, fake rig, CURVE on): every bad option
is one error naming its field and starts nothing; a good run completes with its log
columns; re-sends, conflicts, busy, abort and the e-stop behave as for any run."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from protocol.errors import RemoteError
from protocol.transport import Client
from tests.daemon_proc import DaemonProcess, make_keys, running_daemon
from tests.feedback_option import desired_rows, feedback_option, open_loop
from tests.test_daemon import fetch_all, wait_done, wait_rows
from tests.test_feedback import BAD, bad_option

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonProcess]:
    root: Path = tmp_path_factory.mktemp("feedback-daemon")
    with running_daemon(root, make_keys(root), rig="fake", clock="virtual") as proc:
        yield proc


@pytest.fixture(scope="module")
def client(daemon: DaemonProcess) -> Client:
    return daemon.client()


def start(client: Client, run_id: str, n: int, **settings: object) -> dict:
    return client.request("start_run", {"run_id": run_id, "activations": open_loop(n),
                                        "options": {"feedback": feedback_option(n, **settings)}}).body


def test_hello_advertises_feedback(client: Client) -> None:
    spec = client.request("hello").body["features"]["feedback"]
    assert spec["kind"] == "map" and "P·e + I·∫e + D·ė" in spec["doc"]


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_option_is_one_error_and_starts_nothing(client: Client, case: str) -> None:
    option, field = bad_option(case)
    run_id = f"bad-{case}"
    with pytest.raises(RemoteError) as refused:
        client.request("start_run", {"run_id": run_id, "activations": np.full((20, 3), 0.5),
                                     "options": {"feedback": option}})
    assert refused.value.code == "bad_option"
    assert refused.value.details == {"option": "feedback", "field": field}
    assert refused.value.message.startswith(f"options.{field}") and "\n" not in refused.value.message
    with pytest.raises(RemoteError) as unknown:
        client.request("status", {"run_id": run_id})
    assert unknown.value.code == "unknown_run"
    assert client.request("status").body["outputs"] != "running"


def test_a_feedback_run_completes_and_logs_its_controller(client: Client) -> None:
    n = 500
    assert start(client, "fb-1", n, delay_ticks=3)["state"] == "running"
    assert wait_done(client, "fb-1")["state"] == "complete"
    columns, last = fetch_all(client, "fb-1")
    assert last["summary"]["rows"] == n
    np.testing.assert_array_equal(columns["des_hip_deg"], desired_rows(n)[:, 0])
    np.testing.assert_array_equal(columns["fb_knee_deg"][3:], columns["knee_deg"][:-3])
    req = np.stack([columns[f"req_m{m}"] for m in range(3)], 1)
    act = np.stack([columns[f"act_m{m}"] for m in range(3)], 1)
    np.testing.assert_array_equal(act, np.clip(req, 0.15, 1.0))
    # re-sent as it was: the stored run; with the default delay spelled out: the same run
    assert start(client, "fb-1", n, delay_ticks=3)["state"] == "complete"
    with pytest.raises(RemoteError) as conflict:
        start(client, "fb-1", n, delay_ticks=3, p=1.0)
    assert conflict.value.code == "run_id_conflict" and "options" in conflict.value.message


def test_busy_abort_and_estop_as_for_any_run(client: Client) -> None:
    n = 40_000
    start(client, "fb-long", n)
    with pytest.raises(RemoteError) as busy:
        client.request("start_run", {"run_id": "other", "activations": np.full((5, 3), 0.5)})
    assert busy.value.code == "busy" and busy.value.details == {"current_run": "fb-long"}
    wait_rows(client, "fb-long", 100)
    client.request("abort", {"run_id": "fb-long"})
    assert wait_done(client, "fb-long")["state"] == "aborted"
    start(client, "fb-estop", n)
    wait_rows(client, "fb-estop", 100)
    assert client.request("estop", {"reason": "feedback test"}).body["aborted_run"] == "fb-estop"
    final = wait_done(client, "fb-estop")
    assert final["state"] == "aborted" and final["summary"]["message"] == "e-stop: feedback test"
    assert client.request("status").body["outputs"] == "off"
    with pytest.raises(RemoteError) as latched:
        start(client, "fb-after", 10)
    assert latched.value.code == "estopped"
    client.request("clear_estop")
