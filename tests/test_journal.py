"""The run journal on disk: crash recovery, retention, staging."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pi_controller.journal import Journal, summarise
from protocol.columns import ROW_DTYPE, empty_rows


def make_run(journal: Journal, run_id: str, rows: int, *, finish: bool = True,
             created: float | None = None) -> None:
    requested = np.full((rows, 3), 0.5)
    record = journal.create(run_id, {"run_id": run_id, "created": created or time.time(),
                                     "activations_sha256": "x", "n_ticks": rows}, requested)
    data = empty_rows(rows)
    data["tick"] = np.arange(rows)
    data["t_end_s"] = np.arange(1, rows + 1) / 78
    data["treadmill_mm"] = np.linspace(0, 10, rows)
    with open(journal.runs_dir / run_id / "rows.bin", "ab") as fh:
        fh.write(data.tobytes())
    if finish:
        journal.finish(record, summarise(data, "complete", {}))


def test_restart_recovers_a_crashed_run_and_truncates_a_partial_row(tmp_path: Path) -> None:
    journal = Journal(tmp_path)
    make_run(journal, "crashed", 20, finish=False)
    with open(tmp_path / "runs" / "crashed" / "rows.bin", "ab") as fh:
        fh.write(b"\x01" * 17)  # half a row, as a crash mid-write leaves it
    reopened = Journal(tmp_path)
    record = reopened.get("crashed")
    assert record is not None and record.state == "incomplete" and record.rows == 20
    assert (tmp_path / "runs" / "crashed" / "rows.bin").stat().st_size == 20 * ROW_DTYPE.itemsize
    summary = json.loads((tmp_path / "runs" / "crashed" / "summary.json").read_text())
    assert summary["fault"]["code"] == "daemon_crash" and summary["n_ticks"] == 20
    np.testing.assert_array_equal(reopened.read_rows("crashed", 5, 9)["tick"], [5, 6, 7, 8])


def test_retention_never_deletes_an_unfetched_run(tmp_path: Path) -> None:
    journal = Journal(tmp_path, retention_days=1.0)
    old = time.time() - 3 * 86400
    make_run(journal, "old-fetched", 10, created=old)
    make_run(journal, "old-unfetched", 10, created=old)
    make_run(journal, "new-fetched", 10)
    journal.mark_fetched("old-fetched")
    journal.mark_fetched("new-fetched")
    assert journal.apply_retention() == ["old-fetched"]
    assert sorted(journal.records) == ["new-fetched", "old-unfetched"]
    assert not (tmp_path / "runs" / "old-fetched").exists()
    reopened = Journal(tmp_path)
    assert reopened.is_retired("old-fetched") and not reopened.is_retired("new-fetched")


def test_size_retention_removes_oldest_fetched_first(tmp_path: Path) -> None:
    journal = Journal(tmp_path, retention_mb=0.0)
    for i in range(3):
        make_run(journal, f"r{i}", 100, created=1000.0 + i)
    journal.mark_fetched("r0")
    journal.mark_fetched("r2")
    assert journal.apply_retention() == ["r0", "r2"]
    assert list(journal.records) == ["r1"]


def test_an_interrupted_create_leaves_no_run(tmp_path: Path) -> None:
    Journal(tmp_path)
    staging = tmp_path / "runs" / ".half.new"
    staging.mkdir()
    (staging / "activations.npy").write_bytes(b"partial")
    reopened = Journal(tmp_path)
    assert reopened.get("half") is None and not staging.exists()
    make_run(reopened, "half", 5)  # the run_id is still usable
    assert reopened.get("half") is not None
