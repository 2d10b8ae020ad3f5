"""`g2p train-map` through its main: reports, JSON, and one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from host_learner.inverse_map import InverseMap, MapConfig
from host_learner.logfile import write_log_csv
from protocol.columns import empty_rows, rows_to_columns
from tests.cli_runs import run_cli

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 78.0


def g2p(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """`g2p ARGS` through its main in this process (tests/cli_runs.py), from the repository."""
    return run_cli("g2p", args, REPO)


def babble_like(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    kin = rng.uniform(-1, 1, (n, 6)) * np.array([30.0, 200.0, 3000.0, 40.0, 250.0, 4000.0])
    act = 0.5 + 0.3 * np.tanh(kin[:, [0, 3, 1]] / np.array([30.0, 40.0, 200.0])) + rng.normal(0, 0.02, (n, 3))
    return kin, act


def save_npz(path: Path, **arrays: np.ndarray) -> Path:
    np.savez(path, **arrays)
    return path


def save_log(path: Path, n: int, *, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    rows = empty_rows(n)
    t = np.arange(n) / RATE_HZ + rng.uniform(-0.002, 0.002, n)
    rows["tick"] = np.arange(n)
    rows["t_start_s"] = t
    rows["t_end_s"] = t + 0.001
    rows["hip_deg"] = -20 + 25 * np.sin(2 * np.pi * 0.7 * t) + rng.normal(0, 0.05, n)
    rows["knee_deg"] = 10 + 30 * np.sin(2 * np.pi * 1.1 * t + 1) + rng.normal(0, 0.05, n)
    for i in range(3):
        rows[f"act_m{i}"] = rng.uniform(0.15, 1.0, n)
    write_log_csv(path, rows_to_columns(rows))
    return path


def test_json_report_has_the_fields_and_seed_fixes_the_result(tmp_path: Path) -> None:
    kin, act = babble_like(300)
    data = save_npz(tmp_path / "babble.npz", kinematics=kin, activations=act)
    out = tmp_path / "map.pt"
    result = g2p(
        "train-map", data, "--json", "--seed", "3", "--hidden", "5", "--max-epochs", "15", "--out", out
    )
    assert result.returncode == 0, result.stderr
    [line] = result.stdout.splitlines()
    report = json.loads(line)
    assert {"train_mse", "val_mse", "test_mse", "epochs", "stop_reason", "wall_s"} <= set(report)
    assert report["n_samples"] == 300 and 1 <= report["epochs"] <= 15
    assert report["stop_reason"] in {"validation", "max_epochs", "mu_max", "min_grad"}
    _, record = InverseMap.fit(kin, act, config=MapConfig(hidden=5, max_epochs=15), seed=3)
    assert (report["test_mse"], report["epochs"]) == (record.test_mse, record.epochs)
    saved = InverseMap.load(out)
    assert saved.shape.hidden == 5 and saved.joint_range is not None
    assert saved.history[0].test_mse == report["test_mse"]
    assert report["lag_ticks"] is None  # an .npz comes paired


def test_a_lag_for_an_npz_or_a_negative_lag_is_one_clear_line(tmp_path: Path) -> None:
    kin, act = babble_like(300)
    data = save_npz(tmp_path / "babble.npz", kinematics=kin, activations=act)
    assert_one_line_error(g2p("train-map", data, "--lag-ticks", "2"), "an .npz comes paired")
    log = save_log(tmp_path / "run.csv", 100)
    negative = g2p("train-map", log, "--lag-ticks", "-1")  # refused by the parser: exit 2
    assert negative.returncode == 2 and "argument --lag-ticks: -1 is too small" in negative.stderr
    assert len(negative.stderr.splitlines()) == 1


def test_text_report_from_a_csv_run_log(tmp_path: Path) -> None:
    log = save_log(tmp_path / "run.csv", 400)
    result = g2p("train-map", log, "--rate", "39", "--max-epochs", "5", "--max-fail", "2")
    assert result.returncode == 0, result.stderr
    assert "test MSE" in result.stdout and "epochs" in result.stdout and "wall time" in result.stdout
    # 400 ticks at 78 Hz resampled to 39 Hz: 200 samples, less the default 2-sample lag
    assert re.search(r": 198 samples \(", result.stdout)
    unlagged = g2p("train-map", log, "--rate", "39", "--max-epochs", "5", "--lag-ticks", "0", "--json")
    assert unlagged.returncode == 0, unlagged.stderr
    report = json.loads(unlagged.stdout)
    assert report["n_samples"] == 200 and report["lag_ticks"] == 0


def bad_npz(tmp_path: Path, case: str) -> Path:
    kin, act = babble_like(300)
    if case == "nan":
        kin[3, 1] = np.nan
    elif case == "lengths":
        act = act[:-1]
    elif case == "few":
        kin, act = kin[:7], act[:7]
    elif case == "constant":
        kin[:, 4] = 1.5
    elif case == "width":
        kin = kin[:, :5]
    arrays = {"kinematics": kin} if case == "missing" else {"kinematics": kin, "activations": act}
    return save_npz(tmp_path / f"{case}.npz", **arrays)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("nan", r"kinematics column 1 \(q̇1\) has nan at row 3"),
        ("lengths", "different lengths: 300 vs 299"),
        ("few", "need at least 17 samples to split 70/15/15, got 7"),
        ("constant", r"kinematics column 4 \(q̇2\) is constant"),
        ("missing", "has no array 'activations'"),
        ("width", "kinematics must have 6 columns"),
    ],
)
def test_bad_npz_input_is_one_clear_line_and_exit_1(tmp_path: Path, case: str, message: str) -> None:
    result = g2p("train-map", bad_npz(tmp_path, case))
    assert_one_line_error(result, message)


def test_non_monotonic_log_timestamps_are_one_clear_line(tmp_path: Path) -> None:
    log = save_log(tmp_path / "run.csv", 100)
    lines = log.read_text().splitlines()
    lines[11], lines[12] = lines[12], lines[11]  # swap two ticks: file lines 12 and 13
    log.write_text("\n".join(lines) + "\n")
    assert_one_line_error(g2p("train-map", log),
                          r"run.csv: line 13: t_start_s 0\.1\d+ does not follow 0\.1\d+ \(time must increase")


def test_missing_input_is_one_clear_line(tmp_path: Path) -> None:
    assert_one_line_error(g2p("train-map", tmp_path / "nope.npz"), "nope.npz: no such file")


def assert_one_line_error(result: subprocess.CompletedProcess[str], message: str) -> None:
    assert result.returncode == 1
    assert result.stdout == ""
    [line] = result.stderr.splitlines()
    assert line.startswith("g2p: error: ")
    assert re.search(message, line), line
