"""Benchmark: the wire protocol.

(a) The codec on a babble-sized log (23,400 ticks × 10 float64 columns): decode, and
    encode + decode inside an envelope, each against a plain memory copy of the same
    bytes (`numpy.copyto` into a preallocated array) timed in the same run. Floor: at
    most 3× that copy. Beside them, plain msgpack of the same data as nested lists (what
    msgpack-numpy-free code would otherwise send).
(b) Round-trip latency of a small request (`status`) over tcp loopback to the real
    daemon subprocess (fake rig, virtual clock), with CURVE and with plain TCP.

Run directly (`python -m bench.bench_protocol`) or through the project's bench runner,
which calls `run()`.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from bench.common import row, time_calls
from host_learner.local_daemon import KeySet, LocalDaemon
from protocol import codec
from protocol.messages import Envelope, decode_envelope

ROWS, COLS = 23_400, 10  # a 5-minute babble at 78 Hz, ten columns
CODEC_REPEATS = 60
LIST_REPEATS = 30
WARMUP_REQUESTS = 30
REQUESTS = 300
#: Floor of the codec (decode as views, copy once otherwise): at most this × a memcpy.
MAX_OVER_MEMCPY = 3.0
REPO = Path(__file__).resolve().parents[1]


def bench_codec() -> list[dict[str, Any]]:
    data = np.random.default_rng(0).random((ROWS, COLS))
    target = np.empty_like(data)
    env = Envelope("fetch_reply", {"run_id": "bench", "log": data})
    message = env.encode()
    array_alone = codec.encode(data)
    as_lists = data.tolist()

    def memcpy() -> None:
        np.copyto(target, data)

    def decode() -> None:
        assert codec.decode(array_alone).shape == (ROWS, COLS)

    def with_codec() -> None:
        out = decode_envelope(env.encode())
        assert out.body["log"].shape == (ROWS, COLS)

    def with_lists() -> None:  # array in, array out: tolist, pack, unpack, np.array
        out = np.array(msgpack.unpackb(msgpack.packb({"log": data.tolist()}))["log"])
        assert out.shape == (ROWS, COLS)

    def msgpack_only() -> None:  # the pack + unpack part of with_lists alone
        out = msgpack.unpackb(msgpack.packb({"log": as_lists}))
        assert len(out["log"]) == ROWS

    for fn in (memcpy, decode, with_codec, with_lists):
        fn()
    copy_times = time_calls(memcpy, CODEC_REPEATS)
    decode_times = time_calls(decode, CODEC_REPEATS)
    codec_times = time_calls(with_codec, CODEC_REPEATS)
    list_times = time_calls(with_lists, LIST_REPEATS)
    pack_only = statistics.median(time_calls(msgpack_only, LIST_REPEATS))
    copy_s = statistics.median(copy_times)

    def over_copy(times: list[float]) -> float:
        return round(statistics.median(times) / copy_s, 2)

    floor = f"≤ {MAX_OVER_MEMCPY:g}× a memcpy of the {data.nbytes}-byte payload, same run"
    return [
        row("protocol", "memcpy_23400x10_f8", copy_times, bytes=data.nbytes),
        row("protocol", "codec_decode_23400x10_f8", decode_times, bytes=len(array_alone),
            over_memcpy=over_copy(decode_times),
            floor_met=over_copy(decode_times) <= MAX_OVER_MEMCPY, floor=f"decode {floor}"),
        row("protocol", "codec_array_23400x10_f8", codec_times, bytes=len(message),
            lists_over_codec=round(statistics.median(list_times) / statistics.median(codec_times), 1),
            over_memcpy=over_copy(codec_times),
            floor_met=over_copy(codec_times) <= MAX_OVER_MEMCPY,
            floor=f"encode + decode in an envelope {floor}"),
        row("protocol", "msgpack_nested_lists_23400x10", list_times,
             bytes=len(msgpack.packb({"log": as_lists})), msgpack_only_median_s=pack_only),
    ]


def _latencies(daemon: LocalDaemon) -> list[float]:
    client = daemon.client(timeout_s=10)
    for _ in range(WARMUP_REQUESTS):
        client.request("status")
    return time_calls(lambda: client.request("status"), REQUESTS)


def bench_roundtrip() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="bench-protocol-") as name:
        tmp = Path(name)
        keys = KeySet.create(tmp / "keys")
        with LocalDaemon.start(tmp / "curve", keys, rig="fake") as daemon:
            curve = _latencies(daemon)
        with LocalDaemon.start(tmp / "plain", None, rig="fake") as daemon:
            plain = _latencies(daemon)
    ratio = statistics.median(curve) / statistics.median(plain)
    return [
        row("protocol", "roundtrip_status_curve", curve, p99_s=float(np.percentile(curve, 99)),
            curve_over_plain=round(ratio, 2)),
        row("protocol", "roundtrip_status_plain", plain, p99_s=float(np.percentile(plain, 99))),
    ]


def run() -> list[dict[str, Any]]:
    """Six table rows: memcpy, the codec and nested lists, then CURVE vs plain round trips."""
    return bench_codec() + bench_roundtrip()


if __name__ == "__main__":
    for line in run():
        print(line)
