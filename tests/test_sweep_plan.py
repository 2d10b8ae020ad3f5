"""Sweep folders: the plan, refusing other settings by name, and bad command lines (no daemon)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from host_learner.commands.sweep import rig_overrides
from host_learner.errors import LearnerError
from host_learner.settings import differing_keys, flatten
from host_learner.sweep import (
    THREAD_VARIABLES,
    RunSpec,
    SweepError,
    SweepPlan,
    create_sweep,
    open_sweep,
    run_local,
    thread_budget,
)
from host_learner.treadmill_config import TreadmillConfig


def plan(**search: float) -> SweepPlan:
    config = TreadmillConfig()
    settings = config.to_dict()
    settings["search"].update(search)
    return SweepPlan("treadmill", 11, 3, settings, {"belt_friction_n": 0.55})


def test_flatten_and_differing_keys() -> None:
    assert flatten({"a": 1, "b": {"c": 2, "d": {"e": 3}}, "f": {}}) == {"a": 1, "b.c": 2, "b.d.e": 3, "f": {}}
    assert differing_keys({"a": 1, "b": {"c": 2}}, {"a": 1, "b": {"c": 3}, "g": 0}) == ["b.c", "g"]


def test_runs_get_consecutive_seeds_and_their_own_folders(tmp_path: Path) -> None:
    specs = plan().specs(tmp_path)
    assert [s.seed for s in specs] == [11, 12, 13]
    assert [Path(s.session_dir).name for s in specs] == ["seed-0011", "seed-0012", "seed-0013"]
    assert all(Path(s.session_dir).parent == (tmp_path / "runs").resolve() for s in specs)


def test_a_sweep_folder_refuses_other_settings_naming_the_keys(tmp_path: Path) -> None:
    root = tmp_path / "sw"
    assert open_sweep(root, plan()) is False and not root.exists()  # checking creates nothing
    create_sweep(root, plan())
    assert open_sweep(root, plan()) is True
    with pytest.raises(SweepError, match=r"settings\.search\.threshold_mm differ"):
        open_sweep(root, plan(threshold_mm=50.0))
    other = SweepPlan("treadmill", 12, 4, plan().settings, {})
    with pytest.raises(SweepError, match=r"rig\.belt_friction_n, runs, seed differ"):
        open_sweep(root, other)


def test_a_sweep_begun_at_another_commit_resumes_only_with_allow_changed(tmp_path: Path) -> None:
    root = tmp_path / "sw"
    then = replace(plan(), code={"commit": "a" * 40, "dirty": False})
    create_sweep(root, then)
    assert open_sweep(root, then) is True
    now = replace(plan(), code={"commit": "b" * 40, "dirty": False})
    with pytest.raises(SweepError, match=r"begun at commit aaaaaaaaaaaa and this is bbbbbbbbbbbb"):
        open_sweep(root, now)
    assert open_sweep(root, now, allow_changed=True) is True
    assert open_sweep(root, replace(plan(), code={"commit": None, "dirty": None})) is True  # unknown


def test_a_sweep_recorded_before_a_setting_existed_resumes(tmp_path: Path) -> None:
    root = tmp_path / "sw"
    create_sweep(root, plan())
    recorded = json.loads((root / "sweep.json").read_text())
    del recorded["settings"]["search"]["sigma_scale"], recorded["code"]  # as older sweeps wrote it
    (root / "sweep.json").write_text(json.dumps(recorded))
    assert open_sweep(root, plan()) is True


def test_a_folder_that_is_not_a_sweep_is_refused(tmp_path: Path) -> None:
    (tmp_path / "data.txt").write_text("mine")
    with pytest.raises(SweepError, match="is not a sweep folder"):
        open_sweep(tmp_path, plan())


def test_rig_overrides_are_checked_by_the_daemon_with_their_types() -> None:
    # the texts travel unparsed; the daemon's `g2p-pi check` reads each key's type
    assert rig_overrides([("belt_friction_n", "0.45"), ("solver_iterations", "100"),
                          ("integrator", "RK4")]) == {
        "belt_friction_n": "0.45", "solver_iterations": "100", "integrator": "RK4"}
    with pytest.raises(LearnerError, match="rig.belt_stickiness: unknown key"):
        rig_overrides([("belt_stickiness", "1")])
    with pytest.raises(LearnerError, match="rig.belt_friction_n: must be a number, got str 'fast'"):
        rig_overrides([("belt_friction_n", "fast")])
    with pytest.raises(LearnerError, match="rig.solver_iterations: must be an integer, got float"):
        rig_overrides([("solver_iterations", "100.0")])


def g2p(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "host_learner.cli", *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize(("extra", "message"), [
    (["--sim-param", "belt_stickiness=1"], "belt_stickiness"),
    (["--runs", "0"], "argument --runs: 0 is too small: must be ≥ 1"),
    (["--workers", "0"], "argument --workers: 0 is too small: must be ≥ 1"),
    (["--seed", "-1"], "argument --seed: -1 is too small"),
    (["--seed", "4294967295"], "the last would pass the largest seed"),
    (["--range-fraction", "1.5", "1"], "argument --range-fraction: 1.5 is too large"),
    (["--smoothing-window", "0"], "argument --smoothing-window: 0 is too small"),
    (["--max-explore", "0"], "argument --max-explore: 0 is too small"),
    (["--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "2"], "cannot reach the Dask scheduler at"),
])
def test_bad_sweep_options_fail_in_one_line_and_create_nothing(
        tmp_path: Path, extra: list[str], message: str) -> None:
    out_dir = tmp_path / "sw"
    t0 = time.monotonic()
    args = ["sweep", "treadmill", "--runs", "2", "--seed", "1", "--out", str(out_dir), *extra]
    out = g2p(*args)
    assert out.returncode == (2 if message.startswith("argument ") else 1), out.stderr  # 2: the parser
    assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert not out_dir.exists()
    assert time.monotonic() - t0 < 30


def test_an_unknown_option_is_named_and_nothing_is_created(tmp_path: Path) -> None:
    out = g2p("sweep", "treadmill", "--runs", "2", "--seed", "1", "--out", str(tmp_path / "sw"),
              "--frobnicate")
    assert out.returncode == 2 and "--frobnicate" in out.stderr
    assert not (tmp_path / "sw").exists()


def thread_settings(spec: RunSpec) -> dict[str, object]:
    """A pool worker's view of its thread limits (a module-level function: spawn pickles it)."""
    import torch

    return {"env": {name: os.environ.get(name) for name in THREAD_VARIABLES},
            "torch": torch.get_num_threads()}


def test_two_pool_workers_on_two_cores_get_one_thread_each(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("os.cpu_count", lambda: 2)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    specs = [RunSpec(0, 1, "/nonexistent", {}, {})]
    [(_, seen, error)] = list(run_local(specs, thread_settings, 2))
    assert error is None
    assert seen == {"env": dict.fromkeys(THREAD_VARIABLES, "1"), "torch": 1}
    assert "OMP_NUM_THREADS" not in os.environ  # the parent's are put back


def test_thread_budget_is_at_least_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("os.cpu_count", lambda: 2)
    assert [thread_budget(w) for w in (1, 2, 3, 8)] == [2, 1, 1, 1]
