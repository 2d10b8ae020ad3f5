"""The air experiments resume and reuse a babble: a Task A killed mid-way and resumed ends
with exactly the numbers of an uninterrupted run, and `--babble-session` starts every
replicate from another session's babble and map 0. Real `g2p` processes against simulated
daemons started as real processes with CURVE on."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from host_learner.session import Session
from tests.daemon_proc import connection_args, g2p_argv, start_sim

pytestmark = pytest.mark.slow

TASK_A = ["air", "single", "--replicates", "5", "--attempts", "2", "--cycles", "2",
          "--babble-s", "8", "--seed", "7"]


def summary_of(args: list[str]) -> dict:
    out = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def numbers(summary: dict) -> list[dict]:
    """What a replicate decided and measured (no times)."""
    return [{k: v for k, v in r.items() if k != "run_s"} for r in summary["replicate_results"]]


def air_runs(session: Path) -> int:
    path = session / "events.jsonl"
    if not path.is_file():
        return 0
    return sum('"kind": "air_run"' in line for line in path.read_text().splitlines())


def test_a_killed_task_a_resumed_gives_the_numbers_of_an_uninterrupted_run(tmp_path: Path) -> None:
    # two names: a session follows from its seed (the simulated rig's noise streams too), so
    # the two must agree to the last bit, a run interrupted and sent again as -r1 included
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    with start_sim(tmp_path / "sim-a") as daemon:
        expected = summary_of(g2p_argv(*TASK_A, *connection_args(daemon), "--session", str(whole),
                                  "--quiet", "--json"))
    with start_sim(tmp_path / "sim-b") as daemon:
        proc = subprocess.Popen(g2p_argv(*TASK_A, *connection_args(daemon), "--session", str(broken),
                                         "--quiet"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        while air_runs(broken) < 5 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)  # mid-way through replicate 2
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        hint = err.strip().splitlines()[-1]
        assert "continue with: g2p air single --pi" in hint and hint.endswith("--resume")
        done = air_runs(broken)
        assert 5 <= done < 5 * 3  # interrupted: not every run of the 5 replicates is there
        # the resume command as printed, plus --json: the recorded settings are used
        resume = hint.split("continue with: ", 1)[1].split()[1:]
        resumed = summary_of(g2p_argv(*resume, "--json", "--quiet"))
    assert numbers(resumed) == numbers(expected)
    assert resumed["median_mse_deg2_per_attempt"] == expected["median_mse_deg2_per_attempt"]
    events = Session.open(broken).events()
    runs = [e for e in events if e["kind"] == "air_run"]
    assert [e["step"] for e in runs] == list(range(1, 16))  # each run recorded once, in order
    maps = sorted(p.name for p in (broken / "maps").iterdir())
    assert len(maps) == 15 and maps == sorted(p.name for p in (whole / "maps").iterdir())
    import torch

    from host_learner.inverse_map import InverseMap

    for name in maps:  # the resumed session's maps are the uninterrupted ones, bit for bit
        mine, theirs = InverseMap.load(broken / "maps" / name), InverseMap.load(whole / "maps" / name)
        assert torch.equal(mine.w1, theirs.w1) and torch.equal(mine.w2, theirs.w2), name


def test_a_babble_session_is_reused_by_every_replicate_and_survives_a_resume(tmp_path: Path) -> None:
    old = tmp_path / "babble"
    with start_sim(tmp_path / "sim") as daemon:
        out = subprocess.run(g2p_argv("babble", *connection_args(daemon), "--session", str(old),
                                      "--babble-s", "8", "--seed", "3", "--quiet"),
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        session = tmp_path / "reuse"
        args = [*TASK_A, *connection_args(daemon), "--session", str(session), "--babble-session", str(old),
                "--quiet", "--json"]
        summary = summary_of(g2p_argv(*args))
        # every replicate starts from the same babble-only map: the same first fit
        assert len({r["epochs"][0] for r in summary["replicate_results"]}) == 1
        runs = [e for e in Session.open(session).events() if e["kind"] == "air_run"]
        assert len(runs) == 5 * 2 and not any(e["run_id"].endswith("-babble") for e in runs)
        babble = [e for e in Session.open(session).events() if e["kind"] == "babble_run"]
        assert babble[0]["imported_from"] == str(old)
        # resumed when already finished: every run and number is recomputed and matches
        again = summary_of(g2p_argv(*TASK_A[:2], *connection_args(daemon), "--session", str(session),
                               "--resume", "--quiet", "--json"))
    assert numbers(again) == numbers(summary)
    assert len([e for e in Session.open(session).events() if e["kind"] == "air_run"]) == 10


def test_resume_and_babble_session_mistakes_are_one_line_and_create_nothing(tmp_path: Path) -> None:
    with start_sim(tmp_path / "sim") as daemon:
        cases = [
            ([*TASK_A[:2], "--resume"], "--resume: name the session to continue with --session DIR"),
            ([*TASK_A[:2], "--session", str(tmp_path / "none"), "--resume"], "does not exist"),
            ([*TASK_A[:2], "--session", str(tmp_path / "x"), "--babble-session", str(tmp_path / "no")],
             "does not exist"),
        ]
        for extra, message in cases:
            out = subprocess.run(g2p_argv(*extra, *connection_args(daemon)), capture_output=True, text=True,
                                 timeout=120)
            assert out.returncode == 1, out.stderr
            lines = out.stderr.strip().splitlines()
            assert len(lines) == 1 and message in lines[0], out.stderr
        assert not (tmp_path / "x").exists() and not (tmp_path / "none").exists()
        # a session of another kind is not resumed by this command
        other = tmp_path / "cov"
        out = subprocess.run(g2p_argv("air", "coverage", *connection_args(daemon), "--session", str(other),
                                 "--babble-s", "4", "--cycles", "2", "--seed", "3", "--quiet"),
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        out = subprocess.run(g2p_argv(*TASK_A[:2], *connection_args(daemon), "--session", str(other),
                                      "--resume"),
                             capture_output=True, text=True, timeout=120)
    assert out.returncode == 1
    assert "is a coverage session, not air-single" in out.stderr


def test_an_air_session_replays_shows_reports_and_lists_like_a_treadmill_one(tmp_path: Path) -> None:
    session = tmp_path / "task"
    with start_sim(tmp_path / "sim") as daemon:
        summary = summary_of(g2p_argv("air", "single", "--replicates", "1", "--attempts", "2", "--cycles",
                                 "2", "--babble-s", "8", "--seed", "9", *connection_args(daemon),
                                 "--session", str(session), "--quiet", "--json"))

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(g2p_argv(*args), capture_output=True, text=True, timeout=300)

    out = run("replay", str(session))  # every map trained again and compared, every step
    assert out.returncode == 0, out.stderr
    assert "every decision of 3 runs matches the recording" in out.stdout
    out = run("show", str(session))
    assert out.returncode == 0, out.stderr
    assert "air-single, seed 9, finished, 3 runs recorded" in out.stdout
    assert "median m.s.e. per attempt" in out.stdout
    mse = summary["median_mse_deg2_per_attempt"]  # one replicate: its own numbers
    step_line = next(line for line in out.stdout.splitlines() if line.startswith("replicate 0: "))
    assert f"mse_deg2 [{mse[0]:.4g} {mse[1]:.4g}]" in step_line and "index 0" in step_line
    out = run("lag-scan", str(session), "--max-lag", "1", "--json")
    assert out.returncode == 0, out.stderr
    scan = json.loads(out.stdout)
    assert scan["attempts"] == 2 and [f["lag_ticks"] for f in scan["fits"]] == [0, 1]
    out = run("sessions", str(tmp_path), "--json")
    rows = {Path(r["path"]).name: r for r in json.loads(out.stdout)}
    assert rows["task"]["kind"] == "air-single" and rows["task"]["state"] == "finished"
    assert rows["task"]["headline"] == f"median m.s.e. {mse[0]:.1f} → {mse[-1]:.1f} deg²"
    out = run("report", str(session), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["kind"] == "air-single" and not doc["partial"]
    assert "median m.s.e. per attempt" in (session / "report.html").read_text()
    # a recorded number changed by a little: the replay names the step and the field
    lines = (session / "events.jsonl").read_text().splitlines(keepends=True)
    for i, line in enumerate(lines):
        event = json.loads(line)
        if event["kind"] == "air_step":
            event["mse_deg2"][1] += 1e-9
            lines[i] = json.dumps(event) + "\n"
    (session / "events.jsonl").write_text("".join(lines))
    out = run("replay", str(session))
    assert out.returncode == 1
    assert "replicate 0: mse_deg2 differs" in out.stderr and len(out.stderr.strip().splitlines()) == 1
