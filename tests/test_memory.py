"""protocol.memory: with malloc keeping freed memory, encoding and decoding big messages
one after another no longer page-faults through fresh memory (counted, not timed)."""

from __future__ import annotations

import ctypes
import resource

import numpy as np
import pytest

from protocol import codec
from protocol.memory import keep_freed_memory


def minor_faults_per_message(message: dict[str, np.ndarray], n: int = 20) -> float:
    for _ in range(3):
        codec.decode(codec.encode(message))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(n):
        codec.decode(codec.encode(message))
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / n


@pytest.mark.skipif(not hasattr(ctypes.CDLL(None), "mallopt"), reason="no glibc mallopt")
def test_big_messages_reuse_freed_memory() -> None:
    assert keep_freed_memory() == ["applied malloc mmap threshold 16777216 bytes",
                                   "applied malloc top pad 16777216 bytes"]
    babble_log = {"log": np.random.default_rng(0).random((23_400, 10))}  # 1.9 MB
    # a fresh 1.9 MB block costs ~460 faults (4 KiB pages), two per message: none now
    assert minor_faults_per_message(babble_log) < 20


def test_the_settings_are_refused_by_name_where_malloc_refuses(monkeypatch: pytest.MonkeyPatch) -> None:
    class Refusing:
        argtypes: object = None
        restype: object = None

        def __call__(self, param: int, value: int) -> int:
            return 0

    class Libc:
        mallopt = Refusing()

    monkeypatch.setattr(ctypes, "CDLL", lambda name: Libc())
    assert keep_freed_memory(1 << 20) == ["refused malloc mmap threshold 1048576 bytes",
                                          "refused malloc top pad 1048576 bytes"]


def test_without_mallopt_nothing_changes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ctypes, "CDLL", lambda name: object())
    assert keep_freed_memory() == ["malloc settings: no mallopt in this C library, left as they are"]
