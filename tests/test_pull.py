"""`g2p pull`: runs copied from a real daemon's journal (fake rig, CURVE) into files a
session keeps, equal to the fetched logs; every refusal one line with nothing written."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from host_learner.local_daemon import KeySet, LocalDaemon
from host_learner.logfile import read_log_csv
from protocol.columns import COLUMN_NAMES
from tests.daemon_proc import connection_args, g2p_argv

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalDaemon]:
    root = tmp_path_factory.mktemp("pull")
    with LocalDaemon.start(root / "d", KeySet.create(root / "keys"), rig="fake", clock="real") as d:
        with d.client() as client:
            for run_id, n in (("s1-babble", 40), ("s1-a001", 20), ("other-a001", 10)):
                client.request("start_run", {"run_id": run_id, "activations": np.full((n, 3), 0.4)})
                while client.request("status", {"run_id": run_id}).body["state"] == "running":
                    pass
        yield d


def pull(daemon: LocalDaemon, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(g2p_argv("pull", *args, *connection_args(daemon)), cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_a_session_s_runs_arrive_as_its_files(daemon: LocalDaemon, tmp_path: Path) -> None:
    out = pull(daemon, tmp_path, "--session", "s1", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["runs"] == ["s1-babble", "s1-a001"] and report["out"] == "s1-runs"
    with daemon.client() as client:
        fetched = client.request("fetch", {"run_id": "s1-a001", "max_rows": 100}).body
    columns = read_log_csv(tmp_path / "s1-runs" / "s1-a001.csv")
    for name in COLUMN_NAMES:
        assert np.array_equal(columns[name], fetched["columns"][name], equal_nan=True), name
    info = json.loads((tmp_path / "s1-runs" / "s1-a001.json").read_text())
    assert info["rows"] == 20 and info["summary"]["state"] == "complete"
    assert sorted(p.name for p in (tmp_path / "s1-runs").iterdir()) == [
        "s1-a001.csv", "s1-a001.json", "s1-babble.csv", "s1-babble.json"]


def test_named_runs_and_the_refusals(daemon: LocalDaemon, tmp_path: Path) -> None:
    assert pull(daemon, tmp_path, "other-a001").returncode == 0
    assert (tmp_path / "other-a001.csv").is_file()
    for args, needle in [((), "name the runs to copy, or --session NAME"),
                         (("nope",), "run 'nope' is not in the daemon's journal"),
                         (("--session", "ghost"), "the journal holds no run named ghost-"),
                         (("other-a001",), "other-a001.csv exists (give --force to replace it)"),
                         (("s1-babble", "--out", "other-a001.csv"), "is not a folder")]:
        before = sorted(tmp_path.rglob("*"))
        out = pull(daemon, tmp_path, *args)
        assert out.returncode == 1, args
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], out.stderr
        assert sorted(tmp_path.rglob("*")) == before
    assert pull(daemon, tmp_path, "other-a001", "--force").returncode == 0


def test_a_run_still_running_is_refused(daemon: LocalDaemon, tmp_path: Path) -> None:
    with daemon.client() as client:
        client.request("start_run", {"run_id": "long-1", "activations": np.full((3000, 3), 0.3)})
        try:
            out = pull(daemon, tmp_path, "--session", "long")
        finally:
            client.request("abort", {"run_id": "long-1"})
    assert out.returncode == 1 and "run long-1 is still running" in out.stderr
    assert list(tmp_path.iterdir()) == []
