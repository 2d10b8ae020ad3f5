"""The run journal on disk: crash recovery, retention, staging."""

from __future__ import annotations

import json
import os
import queue
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from pi_controller import journal as journal_module
from pi_controller.journal import (
    Journal,
    JournalError,
    MemoryCopy,
    RowWriter,
    RunRecord,
    summarise,
)
from pi_controller.loop import DONE
from protocol.columns import BASE_COLUMN_NAMES, FEEDBACK_COLUMNS, ROW_DTYPE, empty_rows
from tests.fs import remount, tmpfs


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
    assert record is not None and record.state == "incomplete" and record.n_rows == 20
    assert (tmp_path / "runs" / "crashed" / "rows.bin").stat().st_size == 20 * ROW_DTYPE.itemsize
    summary = json.loads((tmp_path / "runs" / "crashed" / "summary.json").read_text())
    assert summary["fault"]["code"] == "daemon_crash" and summary["n_ticks"] == 20
    np.testing.assert_array_equal(reopened.read_rows("crashed", 5, 9)["tick"], [5, 6, 7, 8])


def test_a_format_1_run_reads_back_with_nan_feedback_columns(tmp_path: Path) -> None:
    """A journal written before feedback runs (23-column records, journal format 1)."""
    old = np.dtype([(name, ROW_DTYPE[name]) for name in BASE_COLUMN_NAMES])
    folder = tmp_path / "runs" / "old"
    folder.mkdir(parents=True)
    rows = np.zeros(6, dtype=old)
    rows["tick"] = np.arange(6)
    rows["hip_deg"] = 1.5
    (folder / "rows.bin").write_bytes(rows.tobytes()[: -old.itemsize // 2])  # cut mid-record
    np.save(folder / "activations.npy", np.full((6, 3), 0.5))
    (folder / "meta.json").write_text(json.dumps({
        "run_id": "old", "created": 1.0, "activations_sha256": "x", "n_ticks": 6,
        "format_version": 1, "row_dtype": [[n, old[n].str] for n in BASE_COLUMN_NAMES]}))
    record = Journal(tmp_path).get("old")
    assert record is not None and record.state == "incomplete" and record.n_rows == 5
    back = Journal(tmp_path).read_rows("old", 0, 5)
    assert back.dtype == ROW_DTYPE
    np.testing.assert_array_equal(back["tick"], np.arange(5))
    assert (back["hip_deg"] == 1.5).all()
    for name in FEEDBACK_COLUMNS:
        assert np.isnan(back[name]).all()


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
    staging = tmp_path / "staging" / "half"
    staging.mkdir()
    (staging / "activations.npy").write_bytes(b"partial")
    reopened = Journal(tmp_path)
    assert reopened.get("half") is None and not staging.exists()
    make_run(reopened, "half", 5)  # the run_id is still usable
    assert reopened.get("half") is not None


def test_run_ids_that_look_like_staging_names_are_ordinary_runs(tmp_path: Path) -> None:
    journal = Journal(tmp_path)
    make_run(journal, ".hidden", 5)
    make_run(journal, ".x.new", 5)
    make_run(journal, "x", 5)  # once deleted the run named .x.new: its staging name
    reopened = Journal(tmp_path)
    assert sorted(reopened.records) == [".hidden", ".x.new", "x"]
    assert all(reopened.get(r).state == "complete" for r in reopened.records)  # type: ignore[union-attr]


def test_a_refused_summary_is_kept_in_memory_and_written_out_later(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "fs", 1024) as root:
        journal = Journal(root)
        make_run(journal, "r", 10, finish=False)
        record = journal.get("r")
        assert record is not None
        record.n_rows = 10
        remount(root, "ro")
        journal.finish(record, summarise(journal.read_rows("r", 0, 10), "complete", {}))
        assert journal.held_in_memory == ["r"] and record.state == "complete"
        np.testing.assert_array_equal(journal.read_rows("r", 2, 4)["tick"], [2, 3])
        with pytest.raises(JournalError, match="Read-only"):
            journal.check_writable()
        assert journal.held_in_memory == ["r"]
        remount(root, "rw")
        journal.check_writable()
        assert journal.held_in_memory == []
        assert json.loads((root / "runs" / "r" / "summary.json").read_text())["rows"] == 10
        reopened = Journal(root).get("r")
        assert reopened is not None and reopened.n_rows == 10 and reopened.state == "complete"


def test_a_removed_journal_is_reported_and_never_recreated(tmp_path: Path) -> None:
    root = tmp_path / "journal"
    journal = Journal(root)
    shutil.rmtree(root)
    with pytest.raises(JournalError, match="cannot"):
        journal.create("r", {"run_id": "r", "created": 0.0, "activations_sha256": "x", "n_ticks": 1},
                       np.zeros((1, 3)))
    journal.records["held"] = RunRecord("held", {"n_ticks": 0}, summary={"rows": 0, "state": "faulted"},
                                        memory=MemoryCopy(np.zeros((0, 3)), empty_rows(0)))
    with pytest.raises(JournalError, match="disappeared|cannot be written"):
        journal.check_writable()
    assert not root.exists()


def test_the_row_writer_appends_every_report_and_fsyncs_at_its_own_pace(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    journal = Journal(tmp_path)
    n = 400
    meta = {"run_id": "paced", "created": time.time(), "activations_sha256": "x", "n_ticks": n}
    record = journal.create("paced", meta, np.full((n, 3), 0.5))
    rows = empty_rows(n)
    rows["tick"] = np.arange(n)
    synced_sizes: list[int] = []
    real_fsync = os.fsync

    def counting_fsync(fd: int) -> None:
        real_fsync(fd)
        synced_sizes.append(os.fstat(fd).st_size)

    monkeypatch.setattr(journal_module.os, "fsync", counting_fsync)
    row_queue: queue.SimpleQueue[int] = queue.SimpleQueue()
    writer = RowWriter(journal, record, rows, row_queue, on_error=pytest.fail)
    writer.start()
    in_file = []
    for k in range(n):  # a report per row, 2 ms apart: 0.8 s of reports
        row_queue.put(k)
        time.sleep(0.002)
        if k == n // 2:
            in_file.append(writer.written)
    row_queue.put(DONE)
    writer.join(5)
    assert not writer.is_alive() and writer.error is None
    assert writer.written == n
    # Appended as reported: half-way through, the file was no more than a few reports behind.
    assert in_file[0] >= n // 2 - 20
    path = tmp_path / "runs" / "paced" / "rows.bin"
    np.testing.assert_array_equal(np.fromfile(path, dtype=ROW_DTYPE)["tick"], np.arange(n))
    # fsynced at least every 0.5 s and after the last row, not once per report.
    assert 1 <= len(synced_sizes) <= 4, synced_sizes
    assert synced_sizes[-1] == n * ROW_DTYPE.itemsize
