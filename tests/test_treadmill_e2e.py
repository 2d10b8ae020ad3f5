"""G2P end to end against the simulated daemon subprocess: a short session, kill and resume,
and the bad inputs of sessions and connections."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.map_config import DEFAULT_LAG_TICKS
from host_learner.session import Session

pytestmark = pytest.mark.slow

BABBLE_SHORT = ["--babble-s", "30", "--seed", "5", "--quiet"]
SHORT = [*BABBLE_SHORT, "--threshold", "-1000", "--exploit", "3"]


def g2p(*args: str) -> list[str]:
    return [sys.executable, "-m", "host_learner.cli", *args]


def rig_args(daemon: LocalDaemon) -> list[str]:
    return ["--pi", daemon.endpoint, "--keys", str(daemon.keys.host_dir),
            "--pi-key", str(daemon.keys.daemon_public)]


@pytest.fixture
def sim(tmp_path: Path) -> Iterator[LocalDaemon]:
    daemon = LocalDaemon.start(tmp_path / "d1", KeySet.create(tmp_path / "k1"), rig="sim")
    yield daemon
    daemon.stop()


def attempts(session_dir: Path) -> list[dict]:
    return [e for e in Session.open(session_dir).events() if e["kind"] == "attempt"]


def final_map_prediction(session_dir: Path) -> np.ndarray:
    session = Session.open(session_dir)
    last = attempts(session_dir)[-1]["map_version"]
    probe = np.random.default_rng(0).normal(size=(50, 6)) * [20, 100, 1000, 20, 100, 1000]
    return session.load_map(last).predict(probe)


def test_short_session_end_to_end(sim: LocalDaemon, tmp_path: Path) -> None:
    session_dir = tmp_path / "sess-e2e"
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(session_dir), *SHORT),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert f"session: {session_dir}" in out.stdout
    events = Session.open(session_dir).events()
    kinds = [e["kind"] for e in events]
    assert kinds[:2] == ["babble_run", "babble_map"] and kinds[-1] == "finished"
    done = attempts(session_dir)
    assert [a["attempt"] for a in done] == [1, 2, 3, 4]
    assert [a["phase"] for a in done] == ["explore", "exploit", "exploit", "exploit"]
    assert done[1]["sigma"] == pytest.approx(max(0.03, (600 - done[0]["best_reward_mm"]) / 9000))
    assert all(a["map_version"] == a["attempt"] and a["refine_epochs"] >= 1 for a in done)
    for a in done:  # every run stored losslessly and its reward is the daemon's
        log = json.loads((session_dir / "runs" / f"{a['run_id']}.json").read_text())
        assert log["rows"] == 20 * 80 and log["summary"]["belt_travel_mm"] == a["reward_mm"]
    babble = json.loads((session_dir / "runs" / "sess-e2e-babble.json").read_text())
    assert babble["rows"] == 30 * 78
    meta = json.loads((session_dir / "session.json").read_text())
    assert meta["seed"] == 5 and meta["hello"]["rig"] == "sim"
    assert meta["config"]["lag_ticks"] == DEFAULT_LAG_TICKS
    assert "torch" in meta["software"] and "numpy" in meta["software"]
    scan = subprocess.run(g2p("lag-scan", str(session_dir), "--max-lag", "4", "--json"),
                          capture_output=True, text=True, timeout=120)
    assert scan.returncode == 0, scan.stderr
    lags = json.loads(scan.stdout)
    assert [fit["lag_ticks"] for fit in lags["fits"]] == [0, 1, 2, 3, 4]
    assert lags["attempts"] == 4 and lags["session_lag_ticks"] == DEFAULT_LAG_TICKS
    # the simulated rig: an activation shows one tick later, its tension lags another ≈ 1.2;
    # four attempts after a 30 s babble do not separate 1 from 2 (R² 0.87 and 0.85 with the
    # 4-sample smoothing), whole sessions do (docs/results.md)
    assert lags["best_lag_ticks"] in (1, 2, 3), [(f["lag_ticks"], round(f["r2"], 4)) for f in lags["fits"]]


def _wait_for(predicate, timeout_s: float = 120.0, poll_s: float = 0.005) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(poll_s)


def test_killed_host_resumes_to_the_same_final_state(tmp_path: Path) -> None:
    reference_daemon = LocalDaemon.start(tmp_path / "ref", KeySet.create(tmp_path / "kr"), rig="sim")
    try:
        ref_dir = tmp_path / "sess-kill"  # same name → same run_ids → same per-run noise
        ref_dir_real = tmp_path / "reference" / "sess-kill"
        ref_dir_real.parent.mkdir()
        subprocess.run(g2p("treadmill", *rig_args(reference_daemon), "--session",
                           str(ref_dir_real), *SHORT), check=True, timeout=300,
                       capture_output=True)
    finally:
        reference_daemon.stop()

    daemon = LocalDaemon.start(tmp_path / "live", KeySet.create(tmp_path / "kl"), rig="sim")
    try:
        args = g2p("treadmill", *rig_args(daemon), "--session", str(ref_dir), *SHORT)
        client = daemon.client()
        run2 = "sess-kill-a002"

        # 1. SIGKILL while attempt 2 runs on the daemon.
        host = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _wait_for(lambda: client.request("status").body["current_run"] == run2)
        host.send_signal(signal.SIGKILL)
        host.wait()
        assert [a["attempt"] for a in attempts(ref_dir)] == [1]

        # 2. Resume; SIGKILL between attempts, right after attempt 3 is logged.
        host = subprocess.Popen([*args, "--resume"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        _wait_for(lambda: len(attempts(ref_dir)) >= 3)
        host.send_signal(signal.SIGKILL)
        host.wait()

        # 3. Resume to the end.
        subprocess.run([*args, "--resume"], check=True, timeout=300, capture_output=True)
        runs = [r["run_id"] for r in client.request("list_runs").body["runs"]]
    finally:
        daemon.stop()

    done, ref = attempts(ref_dir), attempts(ref_dir_real)
    assert [a["attempt"] for a in done] == [1, 2, 3, 4]  # none repeated, none lost
    replays = ["sess-kill-replay-best-map", "sess-kill-replay-final-map"]  # after the search
    assert sorted(runs) == sorted(["sess-kill-babble"] + [a["run_id"] for a in done] + replays)
    for mine, theirs in zip(done, ref, strict=True):
        assert mine["run_id"] == theirs["run_id"]
        assert mine["features"] == theirs["features"]
        assert mine["reward_mm"] == theirs["reward_mm"]
        assert mine["val_mse"] == theirs["val_mse"]
    np.testing.assert_array_equal(final_map_prediction(ref_dir), final_map_prediction(ref_dir_real))


def test_a_babble_session_is_reused_with_its_pairing(sim: LocalDaemon, tmp_path: Path) -> None:
    source = tmp_path / "bab"
    out = subprocess.run(g2p("babble", *rig_args(sim), "--session", str(source), *BABBLE_SHORT,
                             "--lag-ticks", "1", "--json"),
                         check=True, timeout=120, capture_output=True, text=True)
    babbled = json.loads(out.stdout)  # --json: one object on stdout and nothing else
    assert babbled["session"] == str(source.resolve()) and babbled["report"] is None
    assert babbled["summary"]["attempts"] == 0 and babbled["summary"]["phase"] == "babble"
    refused = tmp_path / "other-lag"
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(refused),
                             "--babble-session", str(source), "--lag-ticks", "2", *SHORT),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "lag of 1 ticks" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not refused.exists()
    reuse = tmp_path / "reuse"
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(reuse),
                             "--babble-session", str(source), *SHORT, "--json"),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    done = json.loads(out.stdout)
    assert done["state"] == "finished" and done["summary"]["attempts"] == 4
    assert Path(done["report"]).is_file() and done["session"] == str(reuse.resolve())
    assert json.loads((reuse / "session.json").read_text())["config"]["lag_ticks"] == 1
    events = Session.open(reuse).events()
    assert [e["kind"] for e in events[:2]] == ["babble_run", "babble_map"]
    assert events[0]["imported_from"] == str(source) and events[0]["run_id"] == "bab-babble"
    assert (reuse / "maps" / "map-0000.pt").read_bytes() == (source / "maps" / "map-0000.pt").read_bytes()
    assert len(attempts(reuse)) == 4
    replay = subprocess.run(g2p("replay", str(reuse), "--json"), capture_output=True, text=True,
                            timeout=300)  # the imported babble recomputed from the source's seed
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert json.loads(replay.stdout)["attempts_matched"] == 4
    before = (reuse / "events.jsonl").read_bytes()
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(reuse), "--resume",
                             "--lag-ticks", "2", *SHORT), capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "keeps its own" in out.stderr
    assert (reuse / "events.jsonl").read_bytes() == before
    for bad, message, status in ((["--max-lag", "-1"], "argument --max-lag", 2),
                                 ([], "no movements through a map yet", 1)):
        scan = subprocess.run(g2p("lag-scan", str(source), *bad), capture_output=True, text=True,
                              timeout=60)
        assert scan.returncode == status and message in scan.stderr
        assert len(scan.stderr.strip().splitlines()) == 1


def test_existing_session_is_refused_without_resume(sim: LocalDaemon, tmp_path: Path) -> None:
    session_dir = tmp_path / "exists"
    session_dir.mkdir()
    (session_dir / "precious.txt").write_text("keep me")
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(session_dir), *SHORT),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert "already exists" in out.stderr and "--resume" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert (session_dir / "precious.txt").read_text() == "keep me"


@pytest.mark.parametrize("damage", ["session_json", "events_truncated", "run_log"])
def test_corrupt_session_names_the_file_and_changes_nothing(
        sim: LocalDaemon, tmp_path: Path, damage: str) -> None:
    session_dir = tmp_path / f"dmg-{damage.replace('_', '-')}"
    subprocess.run(g2p("babble", *rig_args(sim), "--session", str(session_dir), *BABBLE_SHORT),
                   check=True, timeout=120, capture_output=True)
    if damage == "session_json":
        target = session_dir / "session.json"
        target.write_text(target.read_text()[:40])
    elif damage == "events_truncated":
        target = session_dir / "events.jsonl"
        target.write_text(target.read_text()[:-20])
    else:
        target = session_dir / "runs" / f"{session_dir.name}-babble.csv"
        lines = target.read_text().splitlines(keepends=True)
        target.write_text("".join(lines[: len(lines) // 2]))
    before = {p: p.read_bytes() for p in session_dir.rglob("*") if p.is_file()}
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(session_dir),
                             "--resume", *SHORT), capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert str(target) in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    after = {p: p.read_bytes() for p in session_dir.rglob("*") if p.is_file()}
    assert after == before


def test_resume_against_another_rig_config_is_refused_without_allow_changed(
        sim: LocalDaemon, tmp_path: Path) -> None:
    session_dir = tmp_path / "moved"
    subprocess.run(g2p("babble", *rig_args(sim), "--session", str(session_dir), *BABBLE_SHORT),
                   check=True, timeout=120, capture_output=True)
    config = tmp_path / "other.toml"
    config.write_text("[rig]\nbelt_friction_n = 1.5\n")
    other = LocalDaemon.start(tmp_path / "d2", KeySet.create(tmp_path / "k2"), rig="sim",
                              config=config)
    try:
        out = subprocess.run(g2p("babble", *rig_args(other), "--session", str(session_dir),
                                 "--resume", *BABBLE_SHORT), capture_output=True, text=True, timeout=60)
        assert out.returncode == 1 and "config" in out.stderr and "--allow-changed" in out.stderr
        forced = subprocess.run(g2p("babble", *rig_args(other), "--session", str(session_dir),
                                    "--resume", "--allow-changed", *BABBLE_SHORT),
                                capture_output=True, text=True, timeout=120)
        assert forced.returncode == 0, forced.stderr
    finally:
        other.stop()


def test_unreachable_daemon_fails_within_seconds(tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "k")
    endpoint = "tcp://127.0.0.1:9"  # discard port: nothing listens
    t0 = time.monotonic()
    out = subprocess.run(g2p("status", "--pi", endpoint, "--keys", str(keys.host_dir),
                             "--pi-key", str(keys.daemon_public), "--timeout", "2"),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert endpoint in out.stderr and "cannot reach" in out.stderr
    assert time.monotonic() - t0 < 20


def test_refusing_daemon_fails_within_seconds(sim: LocalDaemon, tmp_path: Path) -> None:
    stranger = KeySet.create(tmp_path / "stranger")  # a host the daemon has never allowed
    t0 = time.monotonic()
    out = subprocess.run(g2p("status", "--pi", sim.endpoint, "--keys", str(stranger.host_dir),
                             "--pi-key", str(sim.keys.daemon_public)),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert sim.endpoint in out.stderr and "refused this host's key" in out.stderr
    assert time.monotonic() - t0 < 10


def _children(pid: int) -> list[int]:
    """Pids whose parent is `pid` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_demo_stops_its_daemon_when_interrupted(tmp_path: Path, sig: int) -> None:
    demo = subprocess.Popen(g2p("demo", "--session", str(tmp_path / "demo-int"), "--babble-s", "300",
                                "--quiet"), cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    daemons: list[int] = []

    def command_line(pid: int) -> bytes:
        try:
            return Path(f"/proc/{pid}/cmdline").read_bytes()
        except FileNotFoundError:  # a short-lived child (git, asked for the code's commit)
            return b""

    def daemon_started() -> bool:
        daemons[:] = [p for p in _children(demo.pid) if b"pi_controller.cli" in command_line(p)]
        return bool(daemons) and (tmp_path / "demo-int" / "session.json").exists()

    _wait_for(daemon_started, timeout_s=60, poll_s=0.05)
    demo.send_signal(sig)
    _, err = demo.communicate(timeout=60)
    assert demo.returncode != 0
    assert not Path(f"/proc/{daemons[0]}").exists() or \
        Path(f"/proc/{daemons[0]}/stat").read_text().split()[2] == "Z"


def test_overlong_session_name_is_refused_before_anything_is_made(
        sim: LocalDaemon, tmp_path: Path) -> None:
    session_dir = tmp_path / ("s" * 81)
    out = subprocess.run(g2p("babble", *rig_args(sim), "--session", str(session_dir), *BABBLE_SHORT),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "--session" in out.stderr and "{1,80}" in out.stderr
    assert not session_dir.exists()


def test_a_session_recorded_before_the_cycle_settings_resumes_with_its_old_cycle(
        sim: LocalDaemon, tmp_path: Path) -> None:
    from host_learner.trajectory import JointRange, attempt_activations
    from host_learner.treadmill_config import LEGACY_CYCLE

    session_dir = tmp_path / "old-cycle"
    subprocess.run(g2p("babble", *rig_args(sim), "--session", str(session_dir), *BABBLE_SHORT),
                   check=True, timeout=120, capture_output=True)
    meta_path = session_dir / "session.json"
    meta = json.loads(meta_path.read_text())
    del meta["config"]["cycle"]  # as session.json was written before the cycle settings,
    del meta["config"]["kind"]  # and before a babble-only session was a kind of its own
    meta["config"]["search"]["max_explore"] = 50
    meta_path.write_text(json.dumps(meta))
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(session_dir), "--resume",
                             *SHORT), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    session = Session.open(session_dir)
    first = attempts(session_dir)[0]
    joint_range = JointRange.from_dict(next(e for e in session.events()
                                            if e["kind"] == "babble_map")["joint_range"])
    expected = attempt_activations(np.asarray(first["features"]), session.load_map(0), joint_range,
                                   78.0, 20, LEGACY_CYCLE)
    log, _ = session.load_run(first["run_id"])
    np.testing.assert_allclose(np.stack([log[f"req_m{i}"] for i in range(3)], 1), expected, atol=1e-12)
    assert {e["label"] for e in session.events() if e["kind"] == "replay"} == {"best_map", "final_map"}


def test_the_ablations_run_are_recorded_and_shown(sim: LocalDaemon, tmp_path: Path) -> None:
    session_dir = tmp_path / "ablated"
    out = subprocess.run(g2p("treadmill", *rig_args(sim), "--session", str(session_dir),
                             "--babble-s", "6", "--seed", "5", "--quiet", "--threshold", "-1000",
                             "--max-explore", "3", "--no-refine", "--no-exploitation",
                             "--sigma-scale", "2"), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    done = attempts(session_dir)
    assert len(done) == 3  # every attempt crosses -1000 mm, yet exploration goes on to its end
    assert all(a["phase"] == "explore" and a["sigma"] is None for a in done)
    assert [(a["controller_map_version"], a["map_version"], a["refine_epochs"]) for a in done] == \
        [(0, 0, 0)] * 3  # map 0 throughout
    assert done[-1]["search"]["phase"] == "done" and done[-1]["search"]["crossed_at"] == 1
    assert sorted(p.name for p in (session_dir / "maps").iterdir()) == ["map-0000.pt"]
    config = json.loads((session_dir / "session.json").read_text())["config"]
    assert config["refine"] is False and config["search"]["exploit"] is False
    shown = subprocess.run(g2p("show", str(session_dir)), capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0, shown.stderr
    assert "refine False" in shown.stdout and "search.exploit False" in shown.stdout
    assert "search.sigma_scale 2" in shown.stdout and "recorded by commit " in shown.stdout
    replayed = subprocess.run(g2p("replay", str(session_dir)), capture_output=True, text=True,
                              timeout=300)
    assert replayed.returncode == 0 and "every decision of 3 attempts matches" in replayed.stdout
