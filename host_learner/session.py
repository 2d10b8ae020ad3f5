"""A session directory: everything a G2P experiment decided and measured (docs/sessions.md).

    <session>/session.json        config, seed, software versions, the daemon's hello
    <session>/events.jsonl        append-only decisions, one JSON object per line, fsynced
    <session>/runs/<run_id>.csv   each run's log, full float precision (host_learner.logfile)
    <session>/runs/<run_id>.json  its summary, row count and log format version
    <session>/maps/map-NNNN.pt    each inverse-map version (0 = babble-only)

Nothing recorded is ever rewritten: events are appended, runs and maps are written once
under new names (`protocol.files.write_atomic`: a temporary file, fsynced, renamed into
place). The files derived from them (attempts.csv, summary.json, the report) are rewritten
whenever they are made.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from host_learner.errors import LearnerError
from host_learner.logfile import log_csv_text, read_log_csv
from host_learner.session_format import SESSION_FORMAT, FormatError, check_event, check_meta, upgrade
from protocol.files import write_atomic
from protocol.versions import code_commit, machine, software_versions

if TYPE_CHECKING:  # torch is imported only when a map is loaded
    from host_learner.inverse_map import InverseMap, TrainingRecord

LOG_FORMAT = 1
SESSION_NAME = "session.json"  #: the file that makes a folder a session


class SessionError(LearnerError):
    """A session directory is missing, exists already, or is corrupt; names the file."""


def read_json(path: Path, missing: str = "") -> Any:
    """The JSON document in `path`. A missing file ("<path> does not exist", then `missing`),
    a folder, or one that is not JSON is a SessionError naming it."""
    if path.is_dir():
        raise SessionError(f"{path} is a folder, not a file")
    if not path.is_file():
        raise SessionError(f"{path} does not exist{missing}")
    try:
        return json.loads(path.read_bytes().decode())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SessionError(f"{path} is corrupt: {exc}") from None


def write_run(folder: Path, run_id: str, columns: dict[str, np.ndarray],
              summary: dict[str, Any]) -> Path:
    """A run as a session keeps it: `RUN_ID.csv` (the log, docs/sessions.md) and
    `RUN_ID.json` (its row count and the daemon's summary), each written atomically, the
    log first (a summary names a whole log). Returns the log's path."""
    csv_path = folder / f"{run_id}.csv"
    write_atomic(csv_path, log_csv_text(columns))
    info = {"format": "g2p-run-log", "format_version": LOG_FORMAT, "run_id": run_id,
            "rows": len(next(iter(columns.values()))), "summary": summary}
    write_atomic(folder / f"{run_id}.json", json.dumps(info, indent=1, sort_keys=True))
    return csv_path


class Session:
    """Open with `create` (a new directory) or `open` (an existing one, for resume)."""

    def __init__(self, root: Path, meta: dict[str, Any], written_format: int = SESSION_FORMAT) -> None:
        self.root = root
        self.meta = meta  #: session.json as the current format reads it (`session_format.upgrade`)
        self.written_format = written_format  #: the format version the session was written in
        self.runs_dir = root / "runs"
        self.maps_dir = root / "maps"
        self.events_path = root / "events.jsonl"

    @property
    def name(self) -> str:
        return str(self.meta["name"])

    @property
    def seed(self) -> int:
        return int(self.meta["seed"])

    @property
    def kind(self) -> str:
        """The experiment the session holds: its config's `kind` (air experiments, a
        babble-only session), else "treadmill" (which recorded none)."""
        kind = self.meta["config"].get("kind", "treadmill")
        return kind if isinstance(kind, str) else "treadmill"

    @property
    def provenance(self) -> dict[str, Any]:
        """What recorded the session: `code` (commit, dirty), `machine`, `software` (package
        versions); a part a session recorded before it existed is None."""
        recorded = self.meta.get("provenance") or {}
        return {"code": recorded.get("code"), "machine": recorded.get("machine"),
                "software": self.meta.get("software")}

    @classmethod
    def create(cls, root: Path, *, config: dict[str, Any], seed: int,
               hello: dict[str, Any]) -> Session:
        """A new session; refuses an existing directory (resume it instead)."""
        if root.exists():
            raise SessionError(f"session {root} already exists (use --resume to continue it)")
        root.mkdir(parents=True)
        meta = {
            "format_version": SESSION_FORMAT,
            "name": root.name,
            "created": time.time(),
            "seed": seed,
            "config": config,
            "software": software_versions(("g2p-rig", "numpy", "torch", "pyzmq", "msgpack", "scipy",
                                           "mujoco")),
            "provenance": {"code": code_commit(), "machine": machine()},
            "hello": hello,
        }
        (root / "runs").mkdir()
        (root / "maps").mkdir()
        write_atomic(root / SESSION_NAME, json.dumps(meta, indent=1, sort_keys=True))
        (root / "events.jsonl").touch()
        return cls(root, meta)

    @classmethod
    def open(cls, root: Path) -> Session:
        """An existing session, checked for corruption (nothing is modified)."""
        path = root / SESSION_NAME
        meta = read_json(path, missing=f": {root} is not a session")
        written = meta.get("format_version") if isinstance(meta, dict) else None
        if written is not None and not (isinstance(written, int) and not isinstance(written, bool)
                                        and 1 <= written <= SESSION_FORMAT):
            check_format(path, "session", written, SESSION_FORMAT)  # every earlier one upgrades
        try:
            check_meta(meta, path)
        except FormatError as exc:
            raise SessionError(str(exc)) from None
        for folder in ("runs", "maps"):  # absent is empty (git keeps no empty folder)
            if (root / folder).exists() and not (root / folder).is_dir():
                raise SessionError(f"{root / folder} is not a folder: {root} is damaged")
        written = int(meta["format_version"])
        upgrade(written, meta, [])
        meta["format_version"] = SESSION_FORMAT
        session = cls(root, meta, written)
        session.check_files(session.events())  # a damaged session fails before anything runs
        return session

    def check_files(self, events: list[dict[str, Any]]) -> None:
        """Every run and map the events name is there and whole: a run's summary reads and
        its log has the rows it says (lines counted, not parsed), a map file is a whole zip
        archive. A damaged file is a SessionError naming it."""
        import zipfile

        for step, run_id in recorded_runs(events):
            try:
                self._check_run_files(run_id)
            except SessionError as exc:
                raise SessionError(f"{step} (run {run_id}): {exc}") from None
        for path in sorted(self.maps_dir.glob("map-*.pt")) if self.maps_dir.is_dir() else []:
            if path.is_dir():
                raise SessionError(f"{path} is a folder, not a file")
            if not zipfile.is_zipfile(path):
                raise SessionError(f"{path} is corrupt: not a whole map file (truncated?)")
        for version in recorded_map_versions(events):
            if not self.map_path(version).exists():
                raise SessionError(f"{self.map_path(version)} does not exist")

    @classmethod
    def open_recorded(cls, root: Path) -> Session:
        """`open`, for a command that reads what was recorded (show, report, replay): a
        session whose event log is empty has recorded nothing, which is said, not shown or
        "matched". (A resume takes such a session: it starts from the beginning.)"""
        session = cls.open(root)
        if session.events_path.stat().st_size == 0:
            raise SessionError(f"{session.events_path} is empty: the session has recorded nothing "
                               "(resume it to start it, or remove the folder)")
        return session

    # -- events ------------------------------------------------------------------------

    def append_event(self, kind: str, **fields: Any) -> dict[str, Any]:
        """Append one decision and fsync it before the caller makes the next one."""
        event = {"kind": kind, "ts": time.time(), **fields}
        line = json.dumps(event, sort_keys=True, default=_json_default) + "\n"
        fd = os.open(self.events_path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, line.encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        return event

    def events(self) -> list[dict[str, Any]]:
        """Every event, checked against its record and brought to the current format; a
        line that is not one (undecodable bytes, not JSON, a field of the wrong type, a
        truncated last line) is a SessionError naming the file and line."""
        path = self.events_path
        if path.is_dir():
            raise SessionError(f"{path} is a folder, not a file")
        if not path.is_file():
            raise SessionError(f"{path} does not exist")
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            last = data.count(b"\n") + 1
            raise SessionError(f"{path}: line {last}, the last, is truncated")
        events = []
        for number, raw in enumerate(data.splitlines(), 1):
            try:
                event = json.loads(raw.decode())
            except UnicodeDecodeError as exc:
                raise SessionError(f"{path}: line {number} is not UTF-8 text: {exc.reason}") from None
            except json.JSONDecodeError as exc:
                raise SessionError(f"{path}: line {number} is corrupt: {exc}") from None
            if not isinstance(event, dict) or not isinstance(event.get("kind"), str):
                raise SessionError(f"{path}: line {number} is not an event (no kind)")
            events.append(event)
        upgrade(self.written_format, self.meta, events)  # in place: line numbers stay
        for number, event in enumerate(events, 1):
            try:
                check_event(event, f"{path}: line {number}")
            except FormatError as exc:
                raise SessionError(str(exc)) from None
        return events

    # -- runs --------------------------------------------------------------------------

    def store_run(self, run_id: str, columns: dict[str, np.ndarray], summary: dict[str, Any]) -> Path:
        """Write a run's log and summary once (a run already stored is kept as it is)."""
        if (self.runs_dir / f"{run_id}.json").exists():
            return self.runs_dir / f"{run_id}.csv"
        return write_run(self.runs_dir, run_id, columns, summary)

    def load_run(self, run_id: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """A stored run's columns and summary; a missing or truncated log is a SessionError."""
        json_path = self.runs_dir / f"{run_id}.json"
        csv_path = self.runs_dir / f"{run_id}.csv"
        info = read_json(json_path)
        if not isinstance(info, dict) or "rows" not in info:
            raise SessionError(f"{json_path}: not a run summary (no row count)")
        check_format(json_path, "run log", info.get("format_version"), LOG_FORMAT)
        if not csv_path.is_file():
            raise SessionError(f"{csv_path} does not exist")
        try:
            columns = read_log_csv(csv_path)
        except LearnerError as exc:
            raise SessionError(f"{csv_path} is corrupt: {exc}") from None
        rows = len(next(iter(columns.values()))) if columns else 0
        if rows != info["rows"]:
            raise SessionError(f"{csv_path} is truncated: {rows} rows, expected {info['rows']}")
        return columns, dict(info["summary"])

    def _check_run_files(self, run_id: str) -> None:
        json_path, csv_path = self.runs_dir / f"{run_id}.json", self.runs_dir / f"{run_id}.csv"
        info = read_json(json_path)
        rows = info.get("rows") if isinstance(info, dict) else None
        if not isinstance(rows, int):
            raise SessionError(f"{json_path}: not a run summary (no row count)")
        if csv_path.is_dir():
            raise SessionError(f"{csv_path} is a folder, not a file")
        if not csv_path.is_file():
            raise SessionError(f"{csv_path} does not exist")
        data = csv_path.read_bytes()
        lines = data.count(b"\n") + (0 if data.endswith(b"\n") or not data else 1)
        if lines != rows + 1:
            raise SessionError(f"{csv_path} is truncated: {max(lines - 1, 0)} rows, expected {rows}")

    # -- maps --------------------------------------------------------------------------

    def map_path(self, version: int) -> Path:
        return self.maps_dir / f"map-{version:04d}.pt"

    def save_map(self, inverse_map: InverseMap, version: int) -> Path:
        path = self.map_path(version)
        tmp = path.with_name(path.name + ".saving")
        inverse_map.save(tmp)
        write_atomic(path, tmp.read_bytes())  # fsynced before the rename
        tmp.unlink()
        return path

    def saved_map(self, version: int) -> tuple[InverseMap, TrainingRecord] | None:
        """Map `version` as saved, with the record of its last training, to use instead of
        training it again (a resume); None when the session has not saved it."""
        if not self.map_path(version).is_file():
            return None
        inverse_map = self.load_map(version)
        if not inverse_map.history:
            raise SessionError(f"{self.map_path(version)} has no training record")
        return inverse_map, inverse_map.history[-1]

    def load_map(self, version: int) -> InverseMap:
        from host_learner.inverse_map import InverseMap

        path = self.map_path(version)
        if not path.is_file():
            raise SessionError(f"{path} does not exist")
        try:
            return InverseMap.load(path)
        except LearnerError:
            raise
        except Exception as exc:
            raise SessionError(f"{path} is corrupt: {exc}") from None


def recorded_runs(events: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """(step, run_id) of every completed run the events name: the babble, each attempt, each
    replay of the best that completed, each air run."""
    runs = []
    for e in events:
        kind = e["kind"]
        if kind == "babble_run":
            runs.append(("babble", str(e["run_id"])))
        elif kind == "attempt":
            runs.append((f"attempt {e['attempt']}", str(e["run_id"])))
        elif kind == "replay" and e.get("state") == "complete":
            runs.append((f"replay {e['label']}", str(e["run_id"])))
        elif kind == "air_run":
            runs.append((f"run {e['step']}", str(e["run_id"])))
    return runs


def recorded_map_versions(events: list[dict[str, Any]]) -> list[int]:
    """The map versions the treadmill's events say were saved (map 0, each attempt's)."""
    return [int(e["map_version"]) for e in events if e["kind"] in ("babble_map", "attempt")]


def check_format(path: Path, what: str, found: Any, supported: int) -> None:
    """Refuse a file of another format version, naming both versions and what can be done:
    no earlier version exists to upgrade from, and a later one was written by a newer g2p."""
    if found == supported:
        return
    if isinstance(found, int) and not isinstance(found, bool) and found > supported:
        hint = "it was written by a newer g2p; upgrade g2p-rig to read it (no downgrade path)"
    else:
        hint = f"no upgrade path exists to format {supported}"
    raise SessionError(f"{path}: {what} format version {found!r}, this g2p reads version "
                       f"{supported}: {hint}")


def _json_default(obj: object) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store {type(obj).__name__} in an event")
