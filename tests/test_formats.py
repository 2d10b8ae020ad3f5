"""Open formats: `g2p export` read back with the library a user would use (csv, scipy.io,
pyarrow, numpy), the original layout into `g2p train-map`, and every bad input."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host_learner.cli import main
from host_learner.commands.train_map import load_training_data
from host_learner.inverse_map import InverseMap, MapConfig
from host_learner.logfile import write_log_csv
from host_learner.session import Session
from protocol.columns import APPLIED, COLUMN_NAMES, FLAG_FAULT, POWER, ROW_DTYPE, empty_rows, rows_to_columns

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 78.0


def g2p(*args: str | Path, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    """`g2p ARGS` through its real entry point, in this process (the subprocess start and
    torch import of each call would make this module slow); exit status and output as a
    subprocess would give them."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


def synthetic_log(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A run log with every column filled, awkward floats included, and a faulted last row."""
    rng = np.random.default_rng(seed)
    rows = empty_rows(n)
    t = np.arange(n) / RATE_HZ + rng.uniform(0, 1e-4, n)
    rows["tick"] = np.arange(n)
    rows["t_start_s"], rows["t_end_s"] = t, t + 3e-4
    for name in COLUMN_NAMES[3:-1]:
        rows[name] = rng.uniform(0, 1, n) / 3.0
    for i, name in enumerate(APPLIED):
        rows[name] = 0.5 + 0.35 * np.sin(2 * np.pi * (0.4 + 0.3 * i) * t)
    rows["hip_deg"] = -20 + 25 * np.sin(2 * np.pi * 0.7 * t) + 0.2 * rows["act_m0"]
    rows["knee_deg"] = 10 + 30 * np.sin(2 * np.pi * 1.1 * t + 1) - 0.3 * rows["act_m2"]
    rows["flags"] = rng.integers(0, 64, n)
    rows["duty_m1"][-1] = np.nan
    rows["flags"][-1] |= FLAG_FAULT
    return rows_to_columns(rows)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("s") / "sess"
    s = Session.create(root, config={}, seed=1, hello={"rig": "fake"})
    for k, n in ((1, 400), (2, 250)):
        s.store_run(f"sess-run{k}", synthetic_log(n, seed=k), {"state": "complete", "rows": n})
    kin = np.random.default_rng(3).normal(size=(300, 6)) * [20, 100, 1000, 20, 100, 1000]
    act = 0.5 + 0.2 * np.tanh(kin[:, [0, 3, 1]] / [20.0, 20.0, 100.0])
    inverse_map, _ = InverseMap.fit(kin, act, config=MapConfig(max_epochs=5), seed=0)
    s.save_map(inverse_map, 0)
    return root


def export(*args: str | Path, cwd: Path) -> dict:
    out = g2p("export", *args, "--json", cwd=cwd)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV the way a user reads it: the csv module, numbers through float()."""
    with path.open(newline="") as fh:
        table = list(csv.DictReader(fh))
    return {name: np.array([float(row[name]) for row in table]) for name in table[0]}


def test_csv_export_of_a_session_is_lossless(session: Path, tmp_path: Path) -> None:
    report = export(session, "--format", "csv", cwd=tmp_path)
    assert report["kind"] == "session" and [f["rows"] for f in report["files"]] == [400, 250]
    path = Path(tmp_path, report["files"][0]["path"])
    assert path == tmp_path / "sess-csv" / "sess-run1.csv"
    back, original = read_csv(path), synthetic_log(400, seed=1)
    assert list(back) == list(COLUMN_NAMES)
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(back[name], original[name].astype(float), err_msg=name)


def test_paper_layout_holds_the_original_columns_and_scales(session: Path, tmp_path: Path) -> None:
    run = session / "runs" / "sess-run2.csv"
    report = export(run, "--format", "paper", cwd=tmp_path)
    assert report["kind"] == "run" and report["files"][0]["path"] == "sess-run2.paper.csv"
    path = tmp_path / "sess-run2.paper.csv"
    assert path.read_text().splitlines()[0] == "Order,Start_Time,End_Time,PWM1,PWM2,PWM3,HIP(deg),KNEE(deg)"
    back, original = read_csv(path), synthetic_log(250, seed=2)
    np.testing.assert_array_equal(back["Order"], np.arange(1, 251))
    for ours, theirs in (("t_start_s", "Start_Time"), ("t_end_s", "End_Time"),
                         ("hip_deg", "HIP(deg)"), ("knee_deg", "KNEE(deg)")):
        np.testing.assert_array_equal(back[theirs], original[ours])
    for i, act in enumerate(APPLIED):
        np.testing.assert_allclose(back[f"PWM{i + 1}"], 1000 * original[act], rtol=1e-15)
        assert back[f"PWM{i + 1}"].min() > 150 and back[f"PWM{i + 1}"].max() < 850


def test_mat_export_reads_back_in_scipy(session: Path, tmp_path: Path) -> None:
    import scipy.io

    export(session / "runs" / "sess-run1.csv", "--format", "mat", "--out", "r1.mat", cwd=tmp_path)
    mat = scipy.io.loadmat(tmp_path / "r1.mat", squeeze_me=False)
    original = synthetic_log(400, seed=1)
    np.testing.assert_array_equal(mat["kinematics"],
                                  np.radians(np.stack([original["hip_deg"], original["knee_deg"]], 1)))
    np.testing.assert_array_equal(mat["activations"], np.stack([original[a] for a in APPLIED], 1))
    np.testing.assert_array_equal(mat["power_w"], np.stack([original[p] for p in POWER], 1))
    np.testing.assert_array_equal(mat["t_s"][:, 0], original["t_start_s"])
    log = mat["log"][0, 0]
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(log[name][:, 0], original[name], err_msg=name)
    assert str(mat["run_id"][0]) == "sess-run1"
    assert json.loads(str(mat["summary_json"][0])) == {"state": "complete", "rows": 400}


def test_parquet_export_reads_back_in_pyarrow(session: Path, tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow (the parquet extra) is not installed")
    export(session, "--format", "parquet", "--out", "pq", cwd=tmp_path)
    table = pq.read_table(tmp_path / "pq" / "sess-run2.parquet")
    original = synthetic_log(250, seed=2)
    assert table.column_names == list(COLUMN_NAMES)
    for name in COLUMN_NAMES:
        column = table.column(name).to_numpy()
        assert column.dtype == ROW_DTYPE[name], name
        np.testing.assert_array_equal(column, original[name], err_msg=name)
    meta = table.schema.metadata
    assert meta[b"run_id"] == b"sess-run2" and json.loads(meta[b"summary_json"])["rows"] == 250


def test_a_map_as_npz_predicts_with_numpy_alone(session: Path, tmp_path: Path) -> None:
    report = export(session / "maps" / "map-0000.pt", "--format", "npz", cwd=tmp_path)
    assert report["kind"] == "map" and report["files"][0]["path"] == "map-0000.npz"
    with np.load(tmp_path / "map-0000.npz", allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    assert (str(arrays["format"]), int(arrays["version"])) == ("g2p-map-npz", 1)
    document = json.loads(str(arrays["config_json"]))
    assert document["format"] == "g2p-inverse-map" and document["config"]["hidden"] == 15
    assert arrays["w1"].shape == (15, 7) and arrays["w2"].shape == (3, 16)
    kin = np.random.default_rng(9).normal(size=(40, 6)) * [20, 100, 1000, 20, 100, 1000]
    # the formula of docs/formats.md, in numpy
    u = 2 * (kin - arrays["x_min"]) / (arrays["x_max"] - arrays["x_min"]) - 1
    h = np.tanh(np.hstack([u, np.ones((40, 1))]) @ arrays["w1"].T)
    v = np.hstack([h, np.ones((40, 1))]) @ arrays["w2"].T
    predicted = (v + 1) * (arrays["y_max"] - arrays["y_min"]) / 2 + arrays["y_min"]
    expected = Session.open(session).load_map(0).predict(kin)
    np.testing.assert_allclose(predicted, expected, rtol=1e-12, atol=1e-12)


def paper_file(tmp_path: Path, n: int = 600, **changes: float) -> Path:
    """An original-layout file of a synthetic run, with cell (row, column) changes as
    `COLUMN_row=value`."""
    ours = tmp_path / "ours.csv"
    write_log_csv(ours, synthetic_log(n))
    out = g2p("export", ours, "--format", "paper", "--out", tmp_path / "paper.csv", "--force")
    assert out.returncode == 0, out.stderr
    path = tmp_path / "paper.csv"
    if changes:
        lines = path.read_text().splitlines()
        header = lines[0].split(",")
        for key, value in changes.items():
            name, row = key.rsplit("_", 1)
            cells = lines[int(row) + 1].split(",")
            cells[header.index({"HIP": "HIP(deg)", "KNEE": "KNEE(deg)"}.get(name, name))] = str(value)
            lines[int(row) + 1] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
    return path


def test_the_original_layout_gives_the_same_training_data_as_ours(tmp_path: Path) -> None:
    paper = load_training_data(paper_file(tmp_path))
    ours = load_training_data(tmp_path / "ours.csv")
    assert (paper.layout, ours.layout, paper.warnings) == ("paper", "g2p", [])
    np.testing.assert_array_equal(paper.kinematics, ours.kinematics)
    np.testing.assert_allclose(paper.activations, ours.activations, rtol=1e-14)


def test_train_map_on_the_original_layout(tmp_path: Path) -> None:
    out = g2p("train-map", paper_file(tmp_path), "--max-epochs", "20", "--json", "--out", tmp_path / "m.pt")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["layout"] == "paper" and summary["warnings"] == []
    assert summary["n_samples"] == 598 and summary["test_mse"] < 0.01  # 600 rows, 2 ticks of lag
    assert InverseMap.load(tmp_path / "m.pt").predict(np.zeros((1, 6))).shape == (1, 3)


def test_implausible_angles_and_pwm_are_a_warning_with_counts(tmp_path: Path) -> None:
    path = paper_file(tmp_path, HIP_3=400.0, HIP_9=-250.0, PWM2_5=1500.0)
    out = g2p("train-map", path, "--max-epochs", "3", "--json")
    assert out.returncode == 0, out.stderr
    warnings = json.loads(out.stdout)["warnings"]
    assert len(warnings) == 2
    assert "2 of 600 HIP(deg) values are outside -180°..180°" in warnings[0]
    assert "1 of 600 PWM2 values are outside 0..1000" in warnings[1]
    assert [line.removeprefix("g2p: warning: ") for line in out.stderr.splitlines()] == warnings


@pytest.mark.parametrize(("edit", "message"), [
    ("drop KNEE(deg)", r"paper.csv: line 1: the original layout's column\(s\) KNEE\(deg\) are missing"),
    ("Start_Time_7=abc", r"paper.csv: line 9, column Start_Time: 'abc' is not a number"),
    ("Start_Time_7=0.01",
     r"paper.csv: line 9: Start_Time 0.01 does not follow 0.0769\d* \(time must increase"),
])
def test_bad_original_layout_files_are_one_line_with_the_line_number(
        tmp_path: Path, edit: str, message: str) -> None:
    if edit.startswith("drop "):
        path = paper_file(tmp_path)
        rows = list(csv.reader(path.read_text().splitlines()))
        keep = [i for i, name in enumerate(rows[0]) if name != edit[5:]]
        path.write_text("\n".join(",".join(r[i] for i in keep) for r in rows) + "\n")
    else:
        key, value = edit.split("=")
        path = paper_file(tmp_path)
        lines = path.read_text().splitlines()
        row = int(key.rsplit("_", 1)[1])
        cells = lines[row + 1].split(",")
        cells[1] = value
        lines[row + 1] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
    assert_one_line_error(g2p("train-map", path), message)


def test_our_csv_with_missing_columns_names_them(tmp_path: Path) -> None:
    columns = synthetic_log(50)
    del columns["act_m1"], columns["hip_deg"]
    write_log_csv(tmp_path / "run.csv", columns)
    assert_one_line_error(g2p("train-map", tmp_path / "run.csv"),
                          r"run.csv: run log is missing column\(s\): hip_deg, act_m1")
    assert_one_line_error(g2p("export", tmp_path / "run.csv", "--format", "mat", cwd=tmp_path),
                          r"run.csv: line 1: missing column\(s\) act_m1, hip_deg")
    assert_one_line_error(g2p("export", tmp_path / "run.csv", "--format", "csv", cwd=tmp_path),
                          r"--out: run.csv is the file being exported")


def test_export_bad_targets_and_formats(session: Path, tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "empty").mkdir()
    run = session / "runs" / "sess-run1.csv"
    cases = [
        (("export", tmp_path / "notes.txt", "--format", "csv"),
         "notes.txt is neither a session .* nor a map"),
        (("export", tmp_path / "empty", "--format", "csv"), "empty is neither a session"),
        (("export", tmp_path / "gone", "--format", "csv"), "gone does not exist"),
        (("export", run, "--format", "npz"), "--format npz writes a map .*; .* is a run: use one of csv"),
        (("export", session / "maps" / "map-0000.pt", "--format", "mat"),
         "a map exports only as --format npz"),
    ]
    for args, message in cases:
        assert_one_line_error(g2p(*args, cwd=tmp_path), message)
    unknown = g2p("export", run, "--format", "xlsx", cwd=tmp_path)
    assert unknown.returncode == 2 and "invalid choice: 'xlsx'" in unknown.stderr
    assert len(unknown.stderr.strip().splitlines()) == 1
    assert g2p("export", run, "--format", "csv", cwd=tmp_path).returncode == 0
    assert_one_line_error(g2p("export", run, "--format", "csv", cwd=tmp_path),
                          r"--out: sess-run1.csv exists \(give --force to replace it\)")
    assert g2p("export", run, "--format", "csv", "--force", cwd=tmp_path).returncode == 0


def test_parquet_without_pyarrow_says_how_to_install_the_extra(
        session: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow → ModuleNotFoundError
    out = g2p("export", session, "--format", "parquet", cwd=tmp_path)
    assert_one_line_error(out, r"--format parquet needs pyarrow, which is not installed: "
                               r"pip install 'g2p-rig\[parquet\]'")
    assert not list(tmp_path.iterdir())  # nothing written


def assert_one_line_error(result: subprocess.CompletedProcess[str], message: str) -> None:
    assert result.returncode == 1, result.stdout + result.stderr
    assert result.stdout == ""
    [line] = result.stderr.splitlines()
    assert line.startswith("g2p: error: ")
    assert re.search(message, line), line
