"""A session directory: everything a G2P experiment decided and measured (docs/sessions.md).

    <session>/session.json        config, seed, software versions, the daemon's hello
    <session>/events.jsonl        append-only decisions, one JSON object per line, fsynced
    <session>/runs/<run_id>.csv   each run's log, full float precision (host_learner.logfile)
    <session>/runs/<run_id>.json  its summary, row count and log format version
    <session>/maps/map-NNNN.pt    each inverse-map version (0 = babble-only)

Nothing in a session is ever rewritten: events are appended, runs and maps are
written once under new names (a temporary file renamed into place).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from host_learner.errors import LearnerError
from host_learner.logfile import read_log_csv, write_log_csv
from protocol.files import write_atomic
from protocol.versions import software_versions

if TYPE_CHECKING:  # torch is imported only when a map is loaded
    from host_learner.inverse_map import InverseMap

SESSION_FORMAT = 1
LOG_FORMAT = 1


class SessionError(LearnerError):
    """A session directory is missing, exists already, or is corrupt; names the file."""


def read_json(path: Path, missing: str = "") -> Any:
    """The JSON document in `path`. A missing file ("<path> does not exist", then `missing`)
    or one that is not JSON is a SessionError naming it."""
    if not path.is_file():
        raise SessionError(f"{path} does not exist{missing}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SessionError(f"{path} is corrupt: {exc}") from None


class Session:
    """Open with `create` (a new directory) or `open` (an existing one, for resume)."""

    def __init__(self, root: Path, meta: dict[str, Any]) -> None:
        self.root = root
        self.meta = meta
        self.runs_dir = root / "runs"
        self.maps_dir = root / "maps"
        self.events_path = root / "events.jsonl"

    @property
    def name(self) -> str:
        return str(self.meta["name"])

    @property
    def seed(self) -> int:
        return int(self.meta["seed"])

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
            "hello": hello,
        }
        (root / "runs").mkdir()
        (root / "maps").mkdir()
        write_atomic(root / "session.json", json.dumps(meta, indent=1, sort_keys=True))
        (root / "events.jsonl").touch()
        return cls(root, meta)

    @classmethod
    def open(cls, root: Path) -> Session:
        """An existing session, checked for corruption (nothing is modified)."""
        path = root / "session.json"
        meta = read_json(path, missing=f": {root} is not a session")
        if not isinstance(meta, dict) or meta.get("format_version") != SESSION_FORMAT:
            raise SessionError(f"{path}: not a session file of format {SESSION_FORMAT}")
        for key in ("name", "seed", "config", "hello"):
            if key not in meta:
                raise SessionError(f"{path} is missing {key!r}")
        session = cls(root, meta)
        session.events()  # parse every event now: a corrupt log fails before anything runs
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
        if not self.events_path.is_file():
            raise SessionError(f"{self.events_path} does not exist")
        events = []
        text = self.events_path.read_text()
        if text and not text.endswith("\n"):
            raise SessionError(f"{self.events_path}: the last line is truncated")
        for number, line in enumerate(text.splitlines(), 1):
            try:
                event = json.loads(line)
            except json.JSONDecodeError as exc:
                raise SessionError(f"{self.events_path}: line {number} is corrupt: {exc}") from None
            if not isinstance(event, dict) or "kind" not in event:
                raise SessionError(f"{self.events_path}: line {number} is not an event")
            events.append(event)
        return events

    # -- runs --------------------------------------------------------------------------

    def store_run(self, run_id: str, columns: dict[str, np.ndarray], summary: dict[str, Any]) -> Path:
        """Write a run's log and summary once (a run already stored is kept as it is)."""
        csv_path = self.runs_dir / f"{run_id}.csv"
        json_path = self.runs_dir / f"{run_id}.json"
        if json_path.exists():
            return csv_path
        tmp = csv_path.with_name(csv_path.name + ".tmp")
        write_log_csv(tmp, columns)
        os.replace(tmp, csv_path)
        info = {"format": "g2p-run-log", "format_version": LOG_FORMAT, "run_id": run_id,
                "rows": len(next(iter(columns.values()))), "summary": summary}
        write_atomic(json_path, json.dumps(info, indent=1, sort_keys=True))
        return csv_path

    def load_run(self, run_id: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """A stored run's columns and summary; a missing or truncated log is a SessionError."""
        json_path = self.runs_dir / f"{run_id}.json"
        csv_path = self.runs_dir / f"{run_id}.csv"
        info = read_json(json_path)
        if info.get("format_version") != LOG_FORMAT:
            raise SessionError(f"{json_path}: unknown log format {info.get('format_version')}")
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

    # -- maps --------------------------------------------------------------------------

    def map_path(self, version: int) -> Path:
        return self.maps_dir / f"map-{version:04d}.pt"

    def save_map(self, inverse_map: InverseMap, version: int) -> Path:
        path = self.map_path(version)
        tmp = path.with_name(path.name + ".tmp")
        inverse_map.save(tmp)
        os.replace(tmp, path)
        return path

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


def _json_default(obj: object) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store {type(obj).__name__} in an event")
