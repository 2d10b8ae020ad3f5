"""`g2p view` in a real headless browser: a recorded session opens and scrubs, and during a
simulated feedback run (the daemon a real process with CURVE, on the real clock) data
arrives with its desired angles, the plots move, and each sample's latency is measured.

Latency, on one machine's clocks: the page notes `Date.now()` (the wall clock, ms) at the
end of the frame that drew each sample. Publication to screen: against the telemetry's `ts`,
the daemon's `time.time()` when it published the sample. Sensor to screen: against the
time the row's tick started, the run's first deadline (`t0_monotonic_ns` of the daemon's
run_end log line, CLOCK_MONOTONIC, which the loop's clock reads) plus the row's `t_s`,
moved onto the wall clock by this process's `time.time() - time.monotonic()`.
`G2P_VIEW_SHOT=PATH` keeps a screenshot of the live run.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from pi_controller.config import DaemonConfig
from tests.daemon_proc import KeySet, connection_args, g2p_argv, running_daemon
from tests.feedback_option import RATE_HZ, feedback_option, open_loop
from tests.view_browser import browser_page, missing, url_line

FIXTURE = Path(__file__).parent / "fixtures" / "sessions-v1" / "treadmill"
RUN_S = 4.0

pytestmark = pytest.mark.skipif(missing() is not None, reason=str(missing()))


@pytest.fixture
def view_of_fixture() -> Iterator[str]:
    """`g2p view` of the recorded treadmill fixture, as a process; its URL."""
    with subprocess.Popen(g2p_argv("view", str(FIXTURE)), stdout=subprocess.PIPE, text=True) as proc:
        try:
            yield url_line(proc)
        finally:
            proc.terminate()


def canvas(page: object, name: str) -> str:
    """The picture on canvas `name`, as a data URL (equal pictures, equal text)."""
    return str(page.evaluate(f"document.getElementById('{name}').toDataURL()"))  # type: ignore[attr-defined]


def test_a_recorded_session_opens_and_scrubs(view_of_fixture: str) -> None:
    with browser_page() as page:
        page.goto(view_of_fixture)
        page.wait_for_function("document.getElementById('where').textContent.startsWith('tick 1/')")
        assert page.inner_text("#session-name").startswith("session treadmill")
        assert "best 2.9 mm over 2 attempts" in page.inner_text("#reward")
        assert page.locator("#attempts tbody tr").count() == 2
        assert page.input_value("#run") == "treadmill-a001"
        legs = [canvas(page, "leg")]
        for tick in (60, 159):
            page.fill("#scrub", str(tick))
            page.dispatch_event("#scrub", "input")
            page.wait_for_function(f"document.getElementById('where').textContent"
                                   f".startsWith('tick {tick + 1}/160')")
            legs.append(canvas(page, "leg"))
        assert len(set(legs)) == 3  # the leg moves as the cursor does
        page.select_option("#run", "treadmill-a002")
        page.wait_for_function("document.getElementById('status').textContent"
                               ".endsWith('treadmill-a002')")
        page.click("#attempts tbody tr >> nth=0")  # a row of the table picks its run
        page.wait_for_function("document.getElementById('status').textContent"
                               ".endsWith('treadmill-a001')")
        assert page.errors == []


@pytest.mark.slow
def test_a_live_run_arrives_and_moves_the_plots(tmp_path: Path, keys: KeySet) -> None:
    n = int(RUN_S * RATE_HZ)
    with running_daemon(tmp_path, keys, rig="sim", clock="real") as daemon, \
            subprocess.Popen(g2p_argv("view", *connection_args(daemon)), stdout=subprocess.PIPE,
                             text=True) as view, browser_page() as page:
        try:
            page.goto(url_line(view))
            page.wait_for_function("document.getElementById('status').textContent"
                                   ".startsWith('live')")
            time.sleep(1.0)  # the view's subscription reaches the daemon's PUB socket
            client = daemon.client()
            client.request("start_run", {"run_id": "view-live", "activations": open_loop(n),
                                         "options": {"feedback": feedback_option(n)}})
            page.wait_for_function("window.g2pView.stats.drawn > 10", timeout=10_000)
            before = canvas(page, "angles")
            time.sleep(1.0)
            assert canvas(page, "angles") != before  # the plot moves
            page.wait_for_function("document.getElementById('status').textContent"
                                   ".includes('complete')", timeout=30_000)
            if os.environ.get("G2P_VIEW_SHOT"):
                page.screenshot(path=os.environ["G2P_VIEW_SHOT"])
            stats = page.evaluate("window.g2pView.stats")
            t0_s = next(e["t0_monotonic_ns"] for e in daemon.log_events()
                        if e.get("event") == "run_end" and e.get("run_id") == "view-live") / 1e9
        finally:
            view.terminate()
    assert page.errors == []
    every = DaemonConfig().telemetry_decimation
    published = len(range(0, n, every)) + 1  # every 3rd tick (the default), then the last
    assert stats["received"] >= 0.9 * published
    assert stats["desired"] == stats["drawn"]  # a feedback run: each sample's desired angles
    latency = np.asarray(stats["latencies_ms"])
    drawn_at = np.asarray(stats["drawn_at_ms"])
    wall_minus_monotonic_s = time.time() - time.monotonic()
    sensed_ms = (t0_s + np.asarray(stats["t_s"]) + wall_minus_monotonic_s) * 1e3
    sensor_to_screen = drawn_at - sensed_ms
    rate_hz = (len(drawn_at) - 1) / ((drawn_at[-1] - drawn_at[0]) / 1e3)
    print(json.dumps({"received": stats["received"], "drawn": stats["drawn"],
                      "missed": stats["missed"], "frames": stats["frames"],
                      "latency_median_ms": float(np.median(latency)),
                      "latency_p95_ms": float(np.percentile(latency, 95)),
                      "latency_max_ms": float(latency.max()),
                      "sensor_median_ms": float(np.median(sensor_to_screen)),
                      "sensor_p95_ms": float(np.percentile(sensor_to_screen, 95)),
                      "sensor_max_ms": float(sensor_to_screen.max()), "update_rate_hz": rate_hz}))
    assert 0 < float(np.median(latency)) <= float(np.median(sensor_to_screen)) <= 100.0
    assert rate_hz >= 15.0  # 78 Hz / 3 = 26 Hz published; bursts and a loaded machine aside
