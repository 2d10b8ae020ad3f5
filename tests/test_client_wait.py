"""RigClient.wait's polling: every poll_s, and sooner once the rows' progress says the run
ends before then (a scripted daemon and clock: no sockets, no real time)."""

from __future__ import annotations

from typing import Any

import pytest

from host_learner import client as client_module
from host_learner.client import MIN_POLL_S, RigClient


class Script:
    """A run of 1,000 rows that logs 10 rows per ms of the fake clock."""

    def __init__(self) -> None:
        self.now = 0.0
        self.pauses: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.pauses.append(s)
        self.now += s

    def status(self, run_id: str) -> dict[str, Any]:
        rows = min(1000, int(self.now * 10_000))
        return {"state": "running" if rows < 1000 else "complete", "rows": rows, "n_ticks": 1000}


def test_wait_polls_sooner_as_the_end_nears(monkeypatch: pytest.MonkeyPatch) -> None:
    script = Script()
    monkeypatch.setattr(client_module.time, "monotonic", script.monotonic)
    monkeypatch.setattr(client_module.time, "sleep", script.sleep)
    rig = RigClient("tcp://127.0.0.1:9", None)
    try:
        monkeypatch.setattr(rig, "status", script.status)
        script.now = 0.01  # 100 rows done at the first poll
        state = rig.wait("r", poll_s=0.05)
    finally:
        rig.close()
    assert state["state"] == "complete"
    # first poll: no rate known yet, a whole poll_s; then the run is over (0.06 s: 600
    # rows done, rate 10 rows/ms): 40 ms left, polled at 40 ms, not 50
    assert script.pauses[0] == 0.05
    assert script.pauses[1] == pytest.approx(0.04)
    assert all(MIN_POLL_S <= p <= 0.05 for p in script.pauses)
    assert script.now <= 0.1 + 1e-9  # the end seen at once, not a poll_s late
