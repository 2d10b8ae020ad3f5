"""The run journal: every run on disk while it runs, so nothing is lost (docs/journal.md).

Layout under the journal directory, one folder per run_id:

    runs/<run_id>/meta.json         written and fsynced before the first tick
    runs/<run_id>/activations.npy   the requested N×3 float64 sequence
    runs/<run_id>/rows.bin          ROW_DTYPE records appended while the run runs
    runs/<run_id>/summary.json      written (tmp + fsync + rename) when the run ends
    runs/<run_id>/fetched           created once a client has fetched the whole log

A run folder without summary.json after a restart is a crash mid-run: recovery
truncates rows.bin to whole records and writes a summary with state "incomplete".
"""

from __future__ import annotations

import json
import logging
import os
import queue
import shutil
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pi_controller.loop import DONE
from protocol.columns import ENERGY, ROW_DTYPE
from protocol.files import fsync_dir, write_atomic

log = logging.getLogger("g2p.journal")

FORMAT_VERSION = 1
FLUSH_INTERVAL_S = 0.5


def _write_json_atomic(path: Path, obj: dict[str, Any]) -> None:
    write_atomic(path, json.dumps(obj, indent=1, sort_keys=True))


@dataclass
class RunRecord:
    """What the daemon knows of one journaled run."""

    run_id: str
    meta: dict[str, Any]
    rows: int = 0
    summary: dict[str, Any] | None = None
    fetched: bool = False

    @property
    def state(self) -> str:
        return "running" if self.summary is None else str(self.summary["state"])

    @property
    def activations_sha256(self) -> str:
        return str(self.meta["activations_sha256"])


def summarise(rows: np.ndarray, result_state: str, extra: dict[str, Any]) -> dict[str, Any]:
    """The run summary: reward (mm, backward positive), mean power (W), energy (J) and extra."""
    n = len(rows)
    energy = [float(rows[e].sum()) for e in ENERGY] if n else [0.0, 0.0, 0.0]
    duration = float(rows["t_end_s"][-1]) if n else 0.0
    return {
        "state": result_state,
        "rows": n,
        "reward_mm": float(rows["treadmill_mm"][-1]) if n else 0.0,
        "energy_j": float(sum(energy)),
        "energy_per_motor_j": energy,
        "mean_power_w": float(sum(energy) / duration) if duration > 0 else 0.0,
        "duration_s": duration,
        **extra,
    }


class Journal:
    """Index and storage of every run under `root`."""

    def __init__(self, root: Path, *, retention_days: float | None = None,
                 retention_mb: float | None = None) -> None:
        self.root = root
        self.runs_dir = root / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self.retention_days = retention_days
        self.retention_mb = retention_mb
        self.records: dict[str, RunRecord] = {}
        self.retired_path = root / "retired.txt"
        self._retired = set(self.retired_path.read_text().split()) if self.retired_path.exists() else set()
        self._load()

    # -- start-up -----------------------------------------------------------------------

    def _load(self) -> None:
        for folder in sorted(self.runs_dir.iterdir()):
            if folder.name.startswith("."):  # a staging folder of an interrupted create
                shutil.rmtree(folder, ignore_errors=True)
                continue
            meta_path = folder / "meta.json"
            if not meta_path.is_file():
                log.warning("journal: %s has no meta.json; ignored", folder)
                continue
            meta = json.loads(meta_path.read_text())
            record = RunRecord(folder.name, meta, fetched=(folder / "fetched").exists())
            summary_path = folder / "summary.json"
            if summary_path.is_file():
                record.summary = json.loads(summary_path.read_text())
                record.rows = int(record.summary["rows"])
            else:
                record.summary = self._recover(folder)
                record.rows = int(record.summary["rows"])
                log.warning("journal: run %s was interrupted; %d rows kept, marked incomplete",
                            folder.name, record.rows)
            self.records[record.run_id] = record

    def _recover(self, folder: Path) -> dict[str, Any]:
        rows_path = folder / "rows.bin"
        size = rows_path.stat().st_size if rows_path.exists() else 0
        whole = size - size % ROW_DTYPE.itemsize
        if rows_path.exists() and whole != size:
            with open(rows_path, "r+b") as fh:
                fh.truncate(whole)
        rows = self._read_rows(folder)
        meta = json.loads((folder / "meta.json").read_text())
        summary = summarise(rows, "incomplete", {
            "fault": {"code": "daemon_crash", "message": "the daemon stopped during the run"},
            "message": "the daemon stopped during the run; rows up to the last flush are kept",
            "n_ticks": meta["n_ticks"],
            "clamped_ticks": None,
            "settle_ticks": None,
            "timing": {},
            "ended_at": None,
            "recovered_at": time.time(),
        })
        _write_json_atomic(folder / "summary.json", summary)
        return summary

    # -- access ---------------------------------------------------------------------------

    def get(self, run_id: str) -> RunRecord | None:
        return self.records.get(run_id)

    def __iter__(self) -> Iterator[RunRecord]:
        return iter(sorted(self.records.values(), key=lambda r: r.meta["created"]))

    def _read_rows(self, folder: Path) -> np.ndarray:
        path = folder / "rows.bin"
        if not path.exists():
            return np.zeros(0, dtype=ROW_DTYPE)
        return np.fromfile(path, dtype=ROW_DTYPE)

    def read_rows(self, run_id: str, start: int, stop: int) -> np.ndarray:
        """Rows [start, stop) of a stored run, read from disk."""
        path = self.runs_dir / run_id / "rows.bin"
        count = max(0, stop - start)
        if count == 0 or not path.exists():
            return np.zeros(0, dtype=ROW_DTYPE)
        return np.fromfile(path, dtype=ROW_DTYPE, count=count, offset=start * ROW_DTYPE.itemsize)

    def is_retired(self, run_id: str) -> bool:
        """True if retention removed a run of this id (a re-send must not run it again)."""
        return run_id in self._retired

    def mark_fetched(self, run_id: str) -> None:
        record = self.records[run_id]
        if not record.fetched:
            (self.runs_dir / run_id / "fetched").touch()
            record.fetched = True

    # -- writing --------------------------------------------------------------------------

    def create(self, run_id: str, meta: dict[str, Any], requested: np.ndarray) -> RunRecord:
        # Build the folder under a temporary name and rename it into place, so a failure
        # here never leaves a half-made run that would poison its run_id.
        folder = self.runs_dir / run_id
        staging = self.runs_dir / f".{run_id}.new"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        np.save(staging / "activations.npy", requested, allow_pickle=False)
        meta = {**meta, "format_version": FORMAT_VERSION, "row_dtype": ROW_DTYPE.descr}
        _write_json_atomic(staging / "meta.json", meta)
        (staging / "rows.bin").touch()
        os.replace(staging, folder)
        fsync_dir(self.runs_dir)
        record = RunRecord(run_id, meta)
        self.records[run_id] = record
        return record

    def finish(self, record: RunRecord, summary: dict[str, Any]) -> None:
        _write_json_atomic(self.runs_dir / record.run_id / "summary.json", summary)
        record.summary = summary
        record.rows = int(summary["rows"])

    def apply_retention(self, now: float | None = None) -> list[str]:
        """Delete old finished runs past the age/size limits; never an unfetched run."""
        now = time.time() if now is None else now
        deletable = [r for r in self if r.fetched and r.summary is not None]
        removed: list[str] = []
        if self.retention_days is not None:
            cutoff = now - self.retention_days * 86400
            for r in deletable:
                if r.meta["created"] < cutoff:
                    removed.append(r.run_id)
        if self.retention_mb is not None:
            sizes = {r.run_id: _folder_bytes(self.runs_dir / r.run_id) for r in self}
            total = sum(sizes.values())
            for r in deletable:  # oldest first
                if total <= self.retention_mb * 1e6:
                    break
                if r.run_id not in removed:
                    removed.append(r.run_id)
                    total -= sizes[r.run_id]
        if removed:
            with open(self.retired_path, "a") as fh:
                fh.write("".join(f"{run_id}\n" for run_id in removed))
                fh.flush()
                os.fsync(fh.fileno())
            self._retired.update(removed)
        for run_id in removed:
            shutil.rmtree(self.runs_dir / run_id)
            del self.records[run_id]
            log.info("journal: retention removed run %s", run_id)
        return removed


def _folder_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.iterdir() if f.is_file())


class RowWriter(threading.Thread):
    """Drains the loop's row queue and appends the finished rows to rows.bin.

    Flushes at least every FLUSH_INTERVAL_S; fsyncs at the end. `written` is the
    number of rows on disk.
    """

    def __init__(self, journal: Journal, record: RunRecord, rows: np.ndarray,
                 row_queue: queue.SimpleQueue[int]) -> None:
        super().__init__(name=f"journal-{record.run_id}", daemon=True)
        self.path = journal.runs_dir / record.run_id / "rows.bin"
        self.rows = rows
        self.queue = row_queue
        self.record = record
        self.written = 0
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            with open(self.path, "ab") as fh:
                finished = False
                while not finished:
                    ready = self.written
                    try:
                        item = self.queue.get(timeout=FLUSH_INTERVAL_S)
                        while True:
                            if item == DONE:
                                finished = True
                            else:
                                ready = max(ready, item + 1)
                            item = self.queue.get_nowait()
                    except queue.Empty:
                        pass
                    if ready > self.written:
                        fh.write(self.rows[self.written:ready].tobytes())
                        fh.flush()
                        self.written = ready
                        self.record.rows = ready
                os.fsync(fh.fileno())
        except BaseException as exc:  # reported by the daemon in the run summary
            self.error = exc
            log.exception("journal writer for %s failed", self.record.run_id)
