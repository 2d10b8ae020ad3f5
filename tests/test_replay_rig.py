"""The replay rig: the contract suite on a real recording, exact replays, refusals, and
the daemon serving a journal over CURVE."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from host_learner.client import RigClient, RunFailed
from host_learner.local_daemon import KeySet, LocalDaemon
from pi_controller.config import load_config
from pi_controller.errors import ConfigError, RigFault, RunRefused
from pi_controller.rig import Rig
from pi_controller.rigs import create_rig
from pi_controller.rigs.replay import LOOP_FLAGS, OWN_RUNS, replay_daemon_config
from protocol.columns import COLUMN_NAMES, DUTY, ENERGY, FLAG_FAULT, POWER, ROW_DTYPE
from protocol.errors import RemoteError
from tests.daemon_inproc import InProcessDaemon
from tests.rig_contract import RATE_HZ, RigContract, babble, feedback_run_body, run_ticks

#: The sequences the contract suite runs (run_id → activations), recorded once per module.
CONTRACT_RUNS = {
    "babble-40": babble(40),
    "babble-5": babble(5, seed=1),
    "low": np.full((60, 3), 0.15),
    "high": np.tile([0.15, 1.0, 0.15], (60, 1)),
    "babble-10": babble(10),
}
OVERCURRENT = {"fault": {"kind": "overcurrent", "device": "m1", "from_tick": 12}}


def record(tmp: Path, runs: dict[str, tuple[np.ndarray, dict]]) -> Path:
    """Run each sequence on a fake-rig daemon (virtual clock, CURVE) and return its journal."""
    keys = KeySet.create(tmp / "keys")
    with LocalDaemon.start(tmp / "rec", keys, rig="fake", extra=["--seed", "4"]) as daemon, \
            RigClient(daemon.endpoint, keys.client_keys(), timeout_s=30) as client:
        for run_id, (acts, options) in runs.items():
            client.run(run_id, acts, options=options)
        return daemon.journal


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = {name: (acts, {}) for name, acts in CONTRACT_RUNS.items()}
    runs["faulted"] = (babble(30, seed=5), OVERCURRENT)
    twin = babble(20, seed=6)  # the fake rig's noise is seeded by run_id: two recordings differ
    runs["twin-a"], runs["twin-b"] = (twin, {}), (twin, {})
    feedback = feedback_run_body()
    runs[feedback["run_id"]] = (feedback["activations"], feedback["options"])
    return record(tmp_path_factory.mktemp("recording"), runs)


@pytest.fixture
def rig(recording: Path) -> Iterator[Rig]:
    rig = create_rig("replay", {"journal": str(recording)})
    yield rig
    rig.close()


class TestReplayRigContract(RigContract):
    pass


def recorded_rows(journal: Path, run_id: str) -> np.ndarray:
    return np.fromfile(journal / "runs" / run_id / "rows.bin", dtype=ROW_DTYPE)


def test_a_replayed_run_reads_back_the_recorded_samples_and_duties(rig: Rig, recording: Path) -> None:
    rows = recorded_rows(recording, "babble-40")
    samples = run_ticks(rig, CONTRACT_RUNS["babble-40"])
    rig.begin_run("again", CONTRACT_RUNS["babble-40"], {}, RATE_HZ)
    duties = []
    for row in CONTRACT_RUNS["babble-40"]:
        rig.read()
        duties.append(rig.drive(row))
    for k, s in enumerate(samples):
        assert (s.hip_deg, s.knee_deg, s.treadmill_mm) == (
            rows["hip_deg"][k], rows["knee_deg"][k], rows["treadmill_mm"][k])
        assert s.power_w == tuple(rows[p][k] for p in POWER)
        assert s.energy_j == tuple(rows[e][k] for e in ENERGY)
        assert s.flags == int(rows["flags"][k]) & ~LOOP_FLAGS
    np.testing.assert_array_equal(np.array(duties), np.stack([rows[d] for d in DUTY], axis=1))


def test_a_recorded_fault_is_raised_at_its_tick(rig: Rig, recording: Path) -> None:
    rows = recorded_rows(recording, "faulted")
    assert rows["flags"][-1] & FLAG_FAULT and len(rows) == 13
    acts = babble(30, seed=5)
    # the options the recording used (the daemon puts its own `feedback` over the rig's)
    assert set(rig.capabilities().features) == {"fault", "feedback"}
    rig.begin_run("f", acts, OVERCURRENT, RATE_HZ)
    for k in range(len(rows) - 1):
        rig.read()
        rig.drive(acts[k])
    rig.read()
    with pytest.raises(RigFault) as info:
        rig.drive(acts[len(rows) - 1])
    assert info.value.code == "overcurrent"


def replay_hips(rig: Rig, acts: np.ndarray) -> list[float]:
    return [s.hip_deg for s in run_ticks(rig, acts, "again")]


def test_recordings_of_one_sequence_are_served_in_recorded_order(rig: Rig, recording: Path) -> None:
    a, b = (list(recorded_rows(recording, f"twin-{x}")["hip_deg"]) for x in "ab")
    assert a != b
    twin = babble(20, seed=6)
    assert [replay_hips(rig, twin) for _ in range(3)] == [a, b, a]


def test_a_recording_cut_short_is_served_last_and_ends_where_its_rows_end(
        recording: Path, tmp_path: Path) -> None:
    journal = copy_journal(recording, tmp_path / "crashed")
    crashed = journal / "runs" / "twin-a"  # as a daemon that died mid-run leaves it
    (crashed / "summary.json").unlink()
    rows = (crashed / "rows.bin").read_bytes()
    (crashed / "rows.bin").write_bytes(rows[: 4 * ROW_DTYPE.itemsize + 50])
    rig = create_rig("replay", {"journal": str(journal)})
    twin = babble(20, seed=6)
    b = list(recorded_rows(recording, "twin-b")["hip_deg"])
    assert replay_hips(rig, twin) == b
    rig.begin_run("cut", twin, {}, RATE_HZ)
    for k in range(4):
        rig.read()
        rig.drive(twin[k])
    with pytest.raises(RigFault, match="the recording of run twin-a ends at tick 4") as info:
        rig.read()
    assert info.value.code == "recording_ended"


def test_a_sequence_never_recorded_is_refused_naming_the_near_miss(rig: Rig) -> None:
    with pytest.raises(RunRefused, match="has no run of these 40 ticks") as info:
        rig.begin_run("new", babble(40, seed=99), {}, RATE_HZ)
    assert info.value.field == "activations"
    with pytest.raises(RunRefused, match="run babble-40 has these activations at 78.0 Hz"):
        rig.begin_run("slow", CONTRACT_RUNS["babble-40"], {}, 50.0)
    with pytest.raises(RunRefused, match="has no run"):
        rig.begin_run("opts", babble(30, seed=5), {"fault": {"kind": "stuck", "device": "hip"}}, RATE_HZ)


def copy_journal(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("staging"))
    return dst


def test_a_run_whose_hash_does_not_match_its_activations_is_refused_by_name(
        recording: Path, tmp_path: Path) -> None:
    journal = copy_journal(recording, tmp_path / "tampered")
    path = journal / "runs" / "low" / "activations.npy"
    acts = np.load(path)
    acts[3, 1] = 0.5
    np.save(path, acts)
    with pytest.raises(ConfigError, match=r"run 'low' .*does not hash to the activations_sha256"):
        create_rig("replay", {"journal": str(journal)})


@pytest.mark.parametrize(("key", "value"), [
    ("activation_band", 0.15), ("activation_band", [0.15]), ("rate_hz", "fast"), ("created", None),
])
def test_a_run_with_a_bad_meta_field_is_refused_naming_it(
        recording: Path, tmp_path: Path, key: str, value: object) -> None:
    journal = copy_journal(recording, tmp_path / "bad-meta")
    path = journal / "runs" / "low" / "meta.json"
    meta = json.loads(path.read_text())
    meta[key] = value
    path.write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match=rf"run 'low' .*meta.json lacks a valid '{key}'"):
        create_rig("replay", {"journal": str(journal)})


@pytest.mark.parametrize(("config", "message"), [
    ({}, "rig.journal: the replay rig needs the recorded journal"),
    ({"journal": "/nonexistent/j"}, "is not a journal"),
    ({"journal": "x", "speed": 2}, "rig.speed: unknown replay rig key"),
])
def test_bad_rig_config_is_one_line_naming_the_key(config: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        create_rig("replay", config)


def test_an_empty_journal_is_refused(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    with pytest.raises(ConfigError, match="holds no recorded run"):
        create_rig("replay", {"journal": str(tmp_path)})


def test_where_the_recording_and_the_daemons_own_runs_go(tmp_path: Path) -> None:
    only_journal = replay_daemon_config(load_config(None, {"rig": "replay", "journal": tmp_path}), None)
    assert only_journal.rig["journal"] == str(tmp_path)
    assert only_journal.journal == tmp_path / OWN_RUNS
    both = replay_daemon_config(load_config(None, {"rig": "replay", "journal": tmp_path / "own"}),
                                tmp_path / "rec")
    assert both.rig["journal"] == str(tmp_path / "rec") and both.journal == tmp_path / "own"
    with pytest.raises(ConfigError, match="--journal: .* is the recording"):
        replay_daemon_config(load_config(None, {"rig": "replay", "journal": tmp_path}), tmp_path)
    with pytest.raises(ConfigError, match="--replay-journal: only the replay rig"):
        replay_daemon_config(load_config(None, {"rig": "fake"}), tmp_path)


def test_the_daemon_core_answers_a_recorded_run_as_recorded_and_refuses_others(
        recording: Path, tmp_path: Path) -> None:
    daemon = InProcessDaemon(tmp_path, rig="replay", rig_config={"journal": str(recording)})
    try:
        daemon.request("start_run", {"run_id": "again", "activations": CONTRACT_RUNS["high"]})
        assert daemon.wait_done("again")["state"] == "complete"
        columns = daemon.request("fetch", {"run_id": "again", "offset": 0, "max_rows": 100})["columns"]
        rows = recorded_rows(recording, "high")
        for name in COLUMN_NAMES:
            np.testing.assert_array_equal(columns[name], rows[name], err_msg=name)
        with pytest.raises(RemoteError) as info:
            daemon.request("start_run", {"run_id": "new", "activations": babble(40, seed=99)})
        assert info.value.code == "bad_activations" and "a replay rig serves only recorded runs" \
            in info.value.message
    finally:
        daemon.close()


@pytest.mark.slow
def test_the_daemon_serves_a_recording_over_curve_exactly(recording: Path, tmp_path: Path) -> None:
    keys = KeySet.create(tmp_path / "keys")
    journal = copy_journal(recording, tmp_path / "recording")
    with LocalDaemon.start(tmp_path / "replay", keys, rig="replay", journal=journal) as daemon, \
            RigClient(daemon.endpoint, keys.client_keys(), timeout_s=30) as client:
        hello = client.hello()
        assert hello["rig"] == "replay" and set(hello["features"]) == {"fault", "feedback"}
        for run_id in ("babble-40", "high", "faulted"):
            meta = json.loads((journal / "runs" / run_id / "meta.json").read_text())
            acts = np.load(journal / "runs" / run_id / "activations.npy")
            result = client.run(f"replayed-{run_id}", acts, options=meta["options"])
            columns, summary = result.columns, result.summary
            rows = recorded_rows(journal, run_id)
            for name in COLUMN_NAMES:  # virtual clocks on both sides: every column, bit for bit
                np.testing.assert_array_equal(columns[name], rows[name], err_msg=f"{run_id}: {name}")
            recorded = json.loads((journal / "runs" / run_id / "summary.json").read_text())
            for key in ("state", "rows", "belt_travel_mm", "energy_j", "mean_power_w", "fault"):
                assert summary[key] == recorded[key], (run_id, key)
        with pytest.raises(RunFailed) as info:
            client.start_run("never", babble(40, seed=99))
        assert info.value.code == "bad_activations" and "has no run of these 40 ticks" in str(info.value)
    own = journal / OWN_RUNS / "runs"
    assert (own / "replayed-high").is_dir() and not (journal / "runs" / "replayed-high").exists()


@pytest.mark.slow
def test_the_daemon_refuses_to_start_on_a_tampered_recording(recording: Path, tmp_path: Path) -> None:
    journal = copy_journal(recording, tmp_path / "tampered")
    meta_path = journal / "runs" / "high" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["activations_sha256"] = "0" * 64
    meta_path.write_text(json.dumps(meta))
    out = subprocess.run([sys.executable, "-m", "pi_controller.cli", "serve", "--rig", "replay",
                          "--replay-journal", str(journal), "--journal", str(tmp_path / "own"),
                          "--bind", "tcp://127.0.0.1:0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1].startswith("g2p-pi: error: rig.journal: run 'high'")
    assert "Traceback" not in out.stderr
