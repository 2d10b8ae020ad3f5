"""The run journal: every run on disk while it runs, so nothing is lost (docs/journal.md).

Layout under the journal directory, one folder per run_id:

    runs/<run_id>/meta.json         written and fsynced before the first tick
    runs/<run_id>/activations.npy   the requested N×3 float64 sequence
    runs/<run_id>/rows.bin          ROW_DTYPE records appended while the run runs
    runs/<run_id>/summary.json      written (tmp + fsync + rename) when the run ends
    runs/<run_id>/fetched           created once a client has fetched the whole log
    staging/<run_id>/               a run folder being built, renamed into runs/ when whole

Every folder in runs/ is a run, whatever its name: staging lives beside runs/, so no
run_id can collide with it. A run folder without summary.json after a restart is a
crash mid-run: recovery truncates rows.bin to whole records and writes a summary with
state "incomplete".

When the disk refuses a write (removed or read-only directory, full disk, I/O error),
the run is faulted (`JournalError`), its record stays in memory (`RunRecord.memory`)
and `check_writable` refuses new runs until a probe write succeeds; then the records
kept in memory are written out.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from pi_controller.loop import DONE
from protocol.columns import ENERGY, ROW_DTYPE, as_current_rows
from protocol.files import fsync_dir, write_atomic

log = logging.getLogger("g2p.journal")

#: 2: four feedback columns at the end of each record (docs/journal.md); a format-1 run
#: (its meta's `row_dtype` without them) reads back with those columns NaN.
FORMAT_VERSION = 2
FLUSH_INTERVAL_S = 0.5


def stored_dtype(meta: dict[str, Any]) -> np.dtype:
    """The record layout a run was written with: its meta's `row_dtype`."""
    return np.dtype([(str(name), str(dtype)) for name, dtype in meta["row_dtype"]])


def _write_json_atomic(path: Path, obj: dict[str, Any]) -> None:
    write_atomic(path, json.dumps(obj, indent=1, sort_keys=True))


class JournalError(OSError):
    """The journal cannot be written; the message names the path and the cause."""


@dataclass
class MemoryCopy:
    """A run the disk refused: what is needed to write its folder once the disk takes it."""

    requested: np.ndarray  #: N×3 activations as sent
    rows: np.ndarray  #: the logged rows (ROW_DTYPE)


@dataclass
class RunRecord:
    """What the daemon knows of one journaled run."""

    run_id: str
    meta: dict[str, Any]
    n_rows: int = 0  #: rows of a finished run (the summary's count); 0 while it runs
    summary: dict[str, Any] | None = None
    fetched: bool = False
    memory: MemoryCopy | None = None  #: set while this run is held in memory only

    @property
    def state(self) -> str:
        return "running" if self.summary is None else str(self.summary["state"])

    @property
    def activations_sha256(self) -> str:
        return str(self.meta["activations_sha256"])


def summarise(rows: np.ndarray, result_state: str, extra: dict[str, Any]) -> dict[str, Any]:
    """The run summary: belt travel (mm, backward positive), mean power (W), energy (J) and
    extra. `reward_mm` repeats the belt travel for version-1 clients (docs/protocol.md §6.3)."""
    n = len(rows)
    energy = [float(rows[e].sum()) for e in ENERGY] if n else [0.0, 0.0, 0.0]
    duration = float(rows["t_end_s"][-1]) if n else 0.0
    belt_travel_mm = float(rows["treadmill_mm"][-1]) if n else 0.0
    return {
        "state": result_state,
        "rows": n,
        "belt_travel_mm": belt_travel_mm,
        "reward_mm": belt_travel_mm,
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
        self.staging_dir = root / "staging"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.staging_dir, ignore_errors=True)  # folders of interrupted creates
        self.staging_dir.mkdir()
        self.retention_days = retention_days
        self.retention_mb = retention_mb
        self.records: dict[str, RunRecord] = {}
        self.retired_path = root / "retired.txt"
        self._retired = set(self.retired_path.read_text().split()) if self.retired_path.exists() else set()
        self._load()

    # -- start-up -----------------------------------------------------------------------

    def _load(self) -> None:
        for folder in sorted(self.runs_dir.iterdir()):
            meta_path = folder / "meta.json"
            if not meta_path.is_file():
                log.warning("journal: %s has no meta.json; ignored", folder)
                continue
            meta = json.loads(meta_path.read_text())
            record = RunRecord(folder.name, meta, fetched=(folder / "fetched").exists())
            summary_path = folder / "summary.json"
            if summary_path.is_file():
                record.summary = json.loads(summary_path.read_text())
                record.n_rows = int(record.summary["rows"])
            else:
                record.summary = self._recover(folder)
                record.n_rows = int(record.summary["rows"])
                log.warning("journal: run %s was interrupted; %d rows kept, marked incomplete",
                            folder.name, record.n_rows)
            self.records[record.run_id] = record

    def _recover(self, folder: Path) -> dict[str, Any]:
        rows_path = folder / "rows.bin"
        meta = json.loads((folder / "meta.json").read_text())
        size = rows_path.stat().st_size if rows_path.exists() else 0
        whole = size - size % stored_dtype(meta).itemsize
        if rows_path.exists() and whole != size:
            with open(rows_path, "r+b") as fh:
                fh.truncate(whole)
        rows = self._read_rows(folder, meta)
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

    def _read_rows(self, folder: Path, meta: dict[str, Any]) -> np.ndarray:
        path = folder / "rows.bin"
        if not path.exists():
            return np.zeros(0, dtype=ROW_DTYPE)
        return as_current_rows(np.fromfile(path, dtype=stored_dtype(meta)))

    def read_rows(self, run_id: str, start: int, stop: int) -> np.ndarray:
        """Rows [start, stop) of a stored run (from memory while the disk refuses it)."""
        record = self.records.get(run_id)
        if record is not None and record.memory is not None:
            return record.memory.rows[start:stop].copy()
        path = self.runs_dir / run_id / "rows.bin"
        count = max(0, stop - start)
        if count == 0 or not path.exists() or record is None:
            return np.zeros(0, dtype=ROW_DTYPE)
        dtype = stored_dtype(record.meta)
        return as_current_rows(np.fromfile(path, dtype=dtype, count=count,
                                           offset=start * dtype.itemsize))

    def is_retired(self, run_id: str) -> bool:
        """True if retention removed a run of this id (a re-send must not run it again)."""
        return run_id in self._retired

    def mark_fetched(self, run_id: str) -> None:
        """Note that a client has the whole log. Best effort on disk: a run not marked
        there is only kept longer by retention."""
        record = self.records[run_id]
        if not record.fetched:
            record.fetched = True
            if record.memory is None:
                try:
                    (self.runs_dir / run_id / "fetched").touch()
                except OSError as exc:
                    log.warning("journal: could not mark %s fetched: %s", run_id, exc)

    # -- writing --------------------------------------------------------------------------

    def create(self, run_id: str, meta: dict[str, Any], requested: np.ndarray) -> RunRecord:
        """Journal a new run before its first tick; JournalError if the disk refuses."""
        meta = {**meta, "format_version": FORMAT_VERSION, "row_dtype": ROW_DTYPE.descr}
        try:
            self._write_folder(run_id, meta, requested, np.zeros(0, dtype=ROW_DTYPE), None)
        except OSError as exc:
            raise JournalError(f"journal {self.root}: cannot create run {run_id}: {exc}") from exc
        record = RunRecord(run_id, meta)
        self.records[run_id] = record
        return record

    def _write_folder(self, run_id: str, meta: dict[str, Any], requested: np.ndarray,
                      rows: np.ndarray, summary: dict[str, Any] | None) -> None:
        # Built under staging/ and renamed into place, so a failure here never leaves a
        # half-made run that would poison its run_id.
        staging = self.staging_dir / run_id
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        np.save(staging / "activations.npy", requested, allow_pickle=False)
        _write_json_atomic(staging / "meta.json", meta)
        with open(staging / "rows.bin", "wb") as fh:
            fh.write(rows.tobytes())
            fh.flush()
            os.fsync(fh.fileno())
        if summary is not None:
            _write_json_atomic(staging / "summary.json", summary)
        os.replace(staging, self.runs_dir / run_id)
        fsync_dir(self.runs_dir)

    def finish(self, record: RunRecord, summary: dict[str, Any],
               memory: MemoryCopy | None = None) -> None:
        """Store the summary of an ended run. With `memory` (the run's rows could not all be
        written) or when the disk refuses the summary, the record is kept in memory and
        written out by `check_writable` once the disk takes it again."""
        record.summary = summary
        record.n_rows = int(summary["rows"])
        if memory is None:
            try:
                _write_json_atomic(self.runs_dir / record.run_id / "summary.json", summary)
                return
            except OSError as exc:
                log.error("journal: summary of %s kept in memory: %s", record.run_id, exc)
                memory = MemoryCopy(*self._read_back(record))
        record.memory = memory

    def _read_back(self, record: RunRecord) -> tuple[np.ndarray, np.ndarray]:
        """(requested, rows) of a run whose folder is still readable, else empty arrays."""
        folder = self.runs_dir / record.run_id
        try:
            requested = np.load(folder / "activations.npy", allow_pickle=False)
            rows = self._read_rows(folder, record.meta)[: record.n_rows]
        except (OSError, ValueError):
            requested, rows = np.zeros((0, 3)), np.zeros(0, dtype=ROW_DTYPE)
        return requested, rows

    @property
    def held_in_memory(self) -> list[str]:
        """run_ids whose record the disk has not taken yet."""
        return [r.run_id for r in self.records.values() if r.memory is not None]

    def check_writable(self) -> None:
        """Probe the disk (write, fsync, remove staging/.probe), then write out the runs held
        in memory. Raises JournalError naming the cause. A journal directory that has
        disappeared is never recreated: it may be an unmounted disk."""
        probe = self.staging_dir / ".probe"
        try:
            if not self.runs_dir.is_dir():
                raise FileNotFoundError(f"{self.runs_dir} has disappeared")
            with open(probe, "wb") as fh:
                fh.write(b"g2p journal probe\n")
                fh.flush()
                os.fsync(fh.fileno())
            probe.unlink()
        except OSError as exc:
            raise JournalError(f"journal {self.root} cannot be written: {exc}") from exc
        for record in [r for r in self.records.values() if r.memory is not None]:
            assert record.memory is not None and record.summary is not None
            if len(record.memory.rows) < record.n_rows:  # its folder could not be read back before
                record.memory = MemoryCopy(*self._read_back(record))
                if len(record.memory.rows) < record.n_rows:
                    raise JournalError(f"journal {self.root}: run {record.run_id}'s rows cannot be "
                                       "read back; its folder is left as it is")
            try:
                shutil.rmtree(self.runs_dir / record.run_id, ignore_errors=True)
                self._write_folder(record.run_id, record.meta, record.memory.requested,
                                   record.memory.rows, record.summary)
                if record.fetched:
                    (self.runs_dir / record.run_id / "fetched").touch()
            except OSError as exc:
                raise JournalError(f"journal {self.root}: cannot write out run "
                                   f"{record.run_id} held in memory: {exc}") from exc
            record.memory = None
            log.info("journal: run %s written out from memory", record.run_id)

    def apply_retention(self, now: float | None = None) -> list[str]:
        """Delete old finished runs past the age/size limits; never an unfetched run."""
        now = time.time() if now is None else now
        deletable = [r for r in self if r.fetched and r.summary is not None and r.memory is None]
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
    """Bytes of the files in a run folder; 0 for a folder that is gone (a run held in memory)."""
    if not folder.is_dir():
        return 0
    return sum(f.stat().st_size for f in folder.iterdir() if f.is_file())


class RowWriter(threading.Thread):
    """Drains the loop's row queue and appends the finished rows to rows.bin.

    Writes and flushes the rows as their indices arrive, and after each flush checks what
    an open file hides: that rows.bin still has a name (its folder was not removed) and
    that its folder still takes writes (the summary goes there). It fsyncs at least every
    FLUSH_INTERVAL_S and once more after the last row, not at every flush: a flush puts
    the rows where a crash of the daemon cannot lose them, an fsync where a power cut
    cannot, and at one fsync per report (every 20 ms on the virtual clock, every tick
    at 78 Hz) the disk's latency and the kernel's time would be paid hundreds of times a
    run. On the first failure it records `error` and calls `on_error` at once, so the
    run stops within a tick. `written` is the number of rows in the file: written by
    this thread only, read by the main thread (an int that only grows; a stale read
    under-counts).
    """

    def __init__(self, journal: Journal, record: RunRecord, rows: np.ndarray,
                 row_queue: queue.SimpleQueue[int],
                 on_error: Callable[[BaseException], None]) -> None:
        super().__init__(name=f"journal-{record.run_id}", daemon=True)
        self.folder = journal.runs_dir / record.run_id
        self.path = self.folder / "rows.bin"
        self.rows = rows
        self.queue = row_queue
        self.record = record
        self.on_error = on_error
        self.written = 0
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            with open(self.path, "ab") as fh:
                finished = False
                synced, synced_at = self.written, time.monotonic()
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
                        self._check_still_there(fh)
                        self.written = ready
                    now = time.monotonic()
                    if self.written > synced and (finished or now - synced_at >= FLUSH_INTERVAL_S):
                        os.fsync(fh.fileno())
                        synced, synced_at = self.written, now
        except BaseException as exc:  # reported by the daemon in the run summary
            self.error = exc
            log.error("journal writer for %s failed: %s", self.record.run_id, exc)
            self.on_error(exc)

    def _check_still_there(self, fh: BinaryIO) -> None:
        if os.fstat(fh.fileno()).st_nlink == 0:
            raise JournalError(f"{self.path} was removed during the run")
        if not os.access(self.folder, os.W_OK):
            raise JournalError(f"{self.folder} no longer takes writes")
