"""docs/protocol.md is the contract: every `example` block in it is sent, in order, to one
real daemon (fake rig, virtual clock, CURVE on), and each reply must be the one the
document states (section 14 explains the notation). The same examples also go through the
daemon's dispatch in this process (tests/daemon_inproc.py), the fast check of the contract."""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq

from protocol import codec
from protocol.messages import decode_envelope
from tests.daemon_inproc import InProcessDaemon
from tests.daemon_proc import DaemonProcess, KeySet, make_keys, running_daemon
from tests.test_transport import raw_dealer

#: Sends one encoded request and returns the reply's bytes.
Transport = Callable[[bytes], bytes]

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
BLOCK = re.compile(r"^```example\n(.*?)^```", re.S | re.M)


def examples() -> list[dict[str, Any]]:
    """Every example line of the document, in order."""
    found = []
    for block in BLOCK.findall(DOC.read_text()):
        found += [json.loads(line) for line in block.splitlines() if line.strip()]
    return found


def materialise(value: Any) -> Any:
    """The document's array notation as numpy arrays; everything else as written."""
    if isinstance(value, dict):
        if "$fill" in value:
            return np.full(tuple(value["$shape"]), float(value["$fill"]))
        if "$rows" in value:
            return np.asarray(value["$rows"], dtype=np.float64)
        return {k: materialise(v) for k, v in value.items()}
    if isinstance(value, list):
        return [materialise(v) for v in value]
    return value


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[DaemonProcess, KeySet]]:
    root = tmp_path_factory.mktemp("protocol-examples")
    keys = make_keys(root)
    with running_daemon(root, keys, rig="fake", clock="virtual") as proc:
        yield proc, keys


def exchange(send: Transport, example: dict[str, Any], n: int) -> tuple[str, dict[str, Any]]:
    envelope: dict[str, Any] = {"v": 1, "type": example["request"], "id": f"ex-{n}", "ts": 0.0,
                                "body": materialise(example.get("body", {}))}
    envelope.update(materialise(example.get("envelope", {})))
    reply = decode_envelope(send(codec.encode(envelope)))
    return reply.type, reply.body


def wait_finished(send: Transport, run_id: str) -> None:
    deadline = time.monotonic() + 30
    while True:
        _, body = exchange(send, {"request": "status", "body": {"run_id": run_id}}, 0)
        if body["state"] != "running":
            return
        assert time.monotonic() < deadline, f"{run_id} did not finish"
        time.sleep(0.02)


def test_the_document_has_examples_of_every_request() -> None:
    from protocol.messages import REQUESTS

    requested = {e["request"] for e in examples() if "request" in e}
    assert set(REQUESTS) <= requested, f"no example of {set(REQUESTS) - requested}"


def check_every_example(send: Transport) -> None:
    for n, example in enumerate(examples(), start=1):
        if "wait" in example:
            wait_finished(send, example["wait"])
            continue
        mtype, body = exchange(send, example, n)
        where = f"example {n} of docs/protocol.md: {json.dumps(example)[:160]}"
        if "error" in example:
            assert (mtype, body.get("code")) == ("error", example["error"]), f"{where} → {body}"
            for key, value in example.get("details", {}).items():
                assert body.get("details", {}).get(key) == value, f"{where} → {body}"
        else:
            assert mtype == example["reply"], f"{where} → {mtype} {body}"
            for key, value in example.get("fields", {}).items():
                assert body.get(key) == value, f"{where}: {key} is {body.get(key)!r}"


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_every_example_of_the_document_holds(daemon: tuple[DaemonProcess, KeySet]) -> None:
    proc, keys = daemon
    ctx = zmq.Context()
    dealer = raw_dealer(ctx, proc.endpoint, keys.client_keys())

    def send(data: bytes) -> bytes:
        dealer.send(data)
        return bytes(dealer.recv())

    try:
        check_every_example(send)
    finally:
        dealer.close(0)
        ctx.term()


def test_every_example_holds_in_process(tmp_path: Path) -> None:
    inproc = InProcessDaemon(tmp_path)

    def send(data: bytes) -> bytes:
        inproc.poll()  # what the serving loop does between messages
        return inproc.dispatcher.dispatch(data).encode()

    try:
        check_every_example(send)
    finally:
        inproc.close()
