"""Closed-loop runs end to end: `g2p track`, `g2p air single` and `g2p treadmill` with
`--feedback` against the simulated daemon (a real process, CURVE on), each session then
replayed bit-exact by `g2p replay` and shown by `g2p show`; a changed record is a
divergence naming it."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from host_learner.local_daemon import LocalDaemon
from host_learner.session import Session
from tests.daemon_proc import connection_args, g2p_argv, start_sim

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

SMALL = ["--babble-s", "30", "--quiet", "--json"]


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalDaemon]:
    daemon = start_sim(tmp_path_factory.mktemp("feedback-sim"))
    yield daemon
    daemon.stop()


def g2p(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(g2p_argv(*args), capture_output=True, text=True, timeout=300)


def ok(*args: str) -> str:
    out = g2p(*args)
    assert out.returncode == 0, out.stderr
    return out.stdout


def closed_loop_runs(root: Path) -> list[tuple[dict, dict[str, np.ndarray]]]:
    """(air_run event, log) of every run the session sent as a feedback run."""
    session = Session.open(root)
    runs = [e for e in session.events() if e["kind"] == "air_run" and "feedback" in e["options"]]
    return [(e, session.load_run(e["run_id"])[0]) for e in runs]


def test_track_with_feedback_records_replays_and_shows(sim: LocalDaemon, tmp_path: Path) -> None:
    root = tmp_path / "track-fb"
    ok("track", *connection_args(sim), "--session", str(root), "--repeats", "1", "--seed", "11",
       "--feedback", "pid", "--delay-ms", "50", *SMALL)
    config = json.loads((root / "session.json").read_text())["config"]
    assert config["feedback"] == {"pid": [4.0, 5.0, 0.05], "delay_ms": 50.0}
    runs = closed_loop_runs(root)
    assert len(runs) == 2  # both shipped trajectories, once each; the babble is open loop
    for event, log in runs:
        record = event["options"]["feedback"]
        assert (record["p"], record["i"], record["d"], record["delay_ticks"]) == (4.0, 5.0, 0.05, 4)
        assert len(record["sha256"]) == 64
        assert np.isnan(log["fb_hip_deg"][:4]).all()
        np.testing.assert_array_equal(log["fb_knee_deg"][4:], log["knee_deg"][:-4])
        assert np.isfinite(log["des_hip_deg"]).all()
    assert "every decision of 3 runs matches the recording" in ok("replay", str(root))
    assert "feedback.delay_ms 50, feedback.pid [4 5 0.05]" in ok("show", str(root))
    # the record of a run changed: the replay names the run and the field
    events = (root / "events.jsonl").read_text()
    digest = runs[0][0]["options"]["feedback"]["sha256"]
    (root / "events.jsonl").write_text(events.replace(digest, "0" * 64))
    out = g2p("replay", str(root))
    assert out.returncode != 0 and "options differs" in out.stderr, out.stderr


def test_task_a_with_feedback_refines_on_the_closed_loop_logs(sim: LocalDaemon,
                                                              tmp_path: Path) -> None:
    root = tmp_path / "single-fb"
    summary = json.loads(ok("air", "single", *connection_args(sim), "--session", str(root),
                            "--attempts", "2", "--cycles", "3", "--seed", "12",
                            "--feedback", "pid:2,1,0.01", *SMALL))
    assert len(summary["replicate_results"][0]["mse_deg2"]) == 2
    runs = closed_loop_runs(root)
    assert [e["run_id"] for e, _ in runs] == [f"{root.name}-r00-a1", f"{root.name}-r00-a2"]
    _, first = runs[0]
    requested = np.stack([first[f"req_m{m}"] for m in range(3)], 1)
    cycle = len(requested) // 3
    # open loop, the three cycles' commands would be one cycle's repeated; the controller's
    # corrections differ from cycle to cycle
    assert np.abs(requested[cycle:2 * cycle] - requested[2 * cycle:]).max() > 1e-3
    # refinement 1 trained on the attempt's logged (commanded) activations: a map the
    # replay trains again from the logs and finds equal, weight for weight
    assert "every decision of 3 runs matches the recording" in ok("replay", str(root))


def test_treadmill_with_feedback_replays(sim: LocalDaemon, tmp_path: Path) -> None:
    root = tmp_path / "tread-fb"
    ok("treadmill", *connection_args(sim), "--session", str(root), "--babble-s", "30", "--seed",
       "13", "--threshold", "-1000", "--exploit", "1", "--feedback", "pid",
       "--delay-ms", "100", "--quiet")
    session = Session.open(root)
    attempts = [e for e in session.events() if e["kind"] == "attempt"]
    assert attempts
    log, _ = session.load_run(attempts[0]["run_id"])
    assert np.isnan(log["fb_hip_deg"][:8]).all() and not np.isnan(log["fb_hip_deg"][8:]).any()
    out = ok("replay", str(root))
    assert "matches" in out and "differs" not in out

