"""Clocks for the fixed-rate loop: the real monotonic clock and a virtual lockstep clock."""

from __future__ import annotations

import time
from typing import Protocol


class StopFlag(Protocol):
    """What ends a run between ticks: a `threading.Event`, or the loop process's command
    pipe (`pi_controller.loop_process`). `wait` returns True as soon as it is set."""

    def is_set(self) -> bool: ...

    def wait(self, timeout: float | None = None) -> bool: ...


class Clock(Protocol):
    """Nanosecond time source that can wait for an absolute deadline."""

    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int, stop: StopFlag | None = None) -> bool:
        """Wait for `deadline_ns`; return True (possibly early) once `stop` is set."""
        ...


class RealClock:
    """perf_counter_ns, sleeping until `spin_ns` before the deadline and then spinning.

    The spin absorbs the scheduler's wake-up latency: ~0.1 ms on an idle Linux box, up to
    ~1.3 ms on a kernel without preemption while other tasks make long system calls (the
    daemon's `spin_ms` setting). The coarse sleep is `stop.wait`, so a stop request ends
    the wait at once.
    """

    def __init__(self, spin_ns: int = 1_000_000) -> None:
        self.spin_ns = spin_ns

    def now_ns(self) -> int:
        return time.perf_counter_ns()

    def sleep_until(self, deadline_ns: int, stop: StopFlag | None = None) -> bool:
        coarse = (deadline_ns - self.spin_ns - time.perf_counter_ns()) / 1e9
        if coarse > 0:
            if stop is None:
                time.sleep(coarse)
            elif stop.wait(coarse):
                return True
        while time.perf_counter_ns() < deadline_ns:
            pass
        return stop is not None and stop.is_set()


class VirtualClock:
    """Lockstep time: waiting jumps straight to the deadline, so a run goes as fast as the
    CPU allows and its timestamps are exactly the tick grid (deterministic)."""

    def __init__(self, start_ns: int = 0) -> None:
        self._now = start_ns

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, deadline_ns: int, stop: StopFlag | None = None) -> bool:
        self._now = max(self._now, deadline_ns)
        return stop is not None and stop.is_set()

    def advance(self, ns: int) -> None:
        """Let virtual time pass (a test uses it to emulate slow work)."""
        self._now += ns
