"""Benchmark: the wire protocol.

(a) The codec on a babble-sized log (23,400 ticks × 10 float64 columns) inside an
    envelope, encode + decode, beside plain msgpack of the same data as nested lists
    (what msgpack-numpy-free code would otherwise send).
(b) Round-trip latency of a small request (`status`) over tcp loopback to the real
    daemon subprocess (fake rig, virtual clock), with CURVE and with plain TCP.

Run directly (`python -m bench.bench_protocol`) or through the project's bench runner,
which calls `run()`.
"""

from __future__ import annotations

import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from protocol.keys import DAEMON_KEY, HOST_KEY, allow_host, init_keys
from protocol.messages import Envelope, decode_envelope
from protocol.transport import Client, ClientKeys

ROWS, COLS = 23_400, 10  # a 5-minute babble at 78 Hz, ten columns
CODEC_REPEATS = 30
LIST_REPEATS = 30
WARMUP_REQUESTS = 30
REQUESTS = 300
REPO = Path(__file__).resolve().parents[1]


def _row(case: str, times: list[float], **extra: Any) -> dict[str, Any]:
    return {"bench": "protocol", "case": case, "median_s": statistics.median(times),
            "min_s": min(times), "max_s": max(times), "n": len(times), **extra}


def _time(fn: Callable[[], object], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def bench_codec() -> list[dict[str, Any]]:
    data = np.random.default_rng(0).random((ROWS, COLS))
    env = Envelope("fetch_reply", {"run_id": "bench", "log": data})
    as_lists = data.tolist()

    def with_codec() -> None:
        out = decode_envelope(env.encode())
        assert out.body["log"].shape == (ROWS, COLS)

    def with_lists() -> None:  # array in, array out: tolist, pack, unpack, np.array
        out = np.array(msgpack.unpackb(msgpack.packb({"log": data.tolist()}))["log"])
        assert out.shape == (ROWS, COLS)

    def msgpack_only() -> None:  # the pack + unpack part of with_lists alone
        out = msgpack.unpackb(msgpack.packb({"log": as_lists}))
        assert len(out["log"]) == ROWS

    with_codec()
    with_lists()
    codec_times = _time(with_codec, CODEC_REPEATS)
    list_times = _time(with_lists, LIST_REPEATS)
    pack_only = statistics.median(_time(msgpack_only, LIST_REPEATS))
    ratio = statistics.median(list_times) / statistics.median(codec_times)
    return [
        _row("codec_array_23400x10_f8", codec_times, bytes=len(env.encode()),
             lists_over_codec=round(ratio, 1)),
        _row("msgpack_nested_lists_23400x10", list_times,
             bytes=len(msgpack.packb({"log": as_lists})), msgpack_only_median_s=pack_only),
    ]


@contextmanager
def _daemon(tmp: Path, keys_dir: Path | None) -> Iterator[str]:
    """`g2p-pi serve` on a free loopback port (fake rig, virtual clock); yields its endpoint."""
    tag = "curve" if keys_dir else "plain"
    ready = tmp / f"ready-{tag}.json"
    cmd = [sys.executable, "-m", "pi_controller.cli", "serve", "--rig", "fake", "--clock", "virtual",
           "--bind", "tcp://127.0.0.1:0", "--telemetry-bind", "tcp://127.0.0.1:0",
           "--journal", str(tmp / f"journal-{tag}"), "--ready-file", str(ready)]
    if keys_dir is not None:
        cmd += ["--keys", str(keys_dir)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while not ready.exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the {tag} daemon did not start (exit {proc.poll()})")
            time.sleep(0.02)
        yield json.loads(ready.read_text())["endpoint"]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _latencies(endpoint: str, keys: ClientKeys | None) -> list[float]:
    with Client(endpoint, keys, timeout_s=10) as client:
        for _ in range(WARMUP_REQUESTS):
            client.request("status")
        return _time(lambda: client.request("status"), REQUESTS)


def bench_roundtrip() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="bench-protocol-") as name:
        tmp = Path(name)
        daemon_dir, host_dir = tmp / "daemon-keys", tmp / "host-keys"
        init_keys(daemon_dir, DAEMON_KEY)
        init_keys(host_dir, HOST_KEY)
        allow_host(daemon_dir, host_dir / f"{HOST_KEY}.key")
        keys = ClientKeys.load(host_dir, daemon_dir / f"{DAEMON_KEY}.key")
        with _daemon(tmp, daemon_dir) as endpoint:
            curve = _latencies(endpoint, keys)
        with _daemon(tmp, None) as endpoint:
            plain = _latencies(endpoint, None)
    ratio = statistics.median(curve) / statistics.median(plain)
    return [
        _row("roundtrip_status_curve", curve, p99_s=float(np.percentile(curve, 99)),
             curve_over_plain=round(ratio, 2)),
        _row("roundtrip_status_plain", plain, p99_s=float(np.percentile(plain, 99))),
    ]


def run() -> list[dict[str, Any]]:
    """Four table rows: codec vs nested lists, then CURVE vs plain round trips."""
    return bench_codec() + bench_roundtrip()


if __name__ == "__main__":
    for row in run():
        print(row)
