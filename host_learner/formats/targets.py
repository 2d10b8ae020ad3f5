"""What `g2p export` reads: a session, one run log of a session (or any run-log CSV), a map."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.errors import DataError
from host_learner.logfile import read_log_csv
from host_learner.session import SESSION_NAME, Session
from protocol.columns import BASE_COLUMN_NAMES

MAP_SUFFIX = ".pt"


@dataclass(frozen=True)
class RunLog:
    """One run's log: per-column arrays named as in `protocol.columns`, and its summary."""

    run_id: str
    columns: dict[str, np.ndarray]
    summary: dict[str, Any] | None  #: the daemon's run summary; None for a bare CSV

    @property
    def n_rows(self) -> int:
        """Rows (ticks) in the log."""
        return len(self.columns["tick"])


def target_kind(path: Path) -> str:
    """"session", "run" or "map"; a DataError naming the path for anything else."""
    if path.is_dir() and (path / SESSION_NAME).is_file():
        return "session"
    if path.is_file() and path.suffix.lower() == ".csv":
        return "run"
    if path.is_file() and path.suffix.lower() == MAP_SUFFIX:
        return "map"
    if not path.exists():
        raise DataError(f"{path} does not exist (give a session folder, a run log .csv or a map .pt)")
    raise DataError(f"{path} is neither a session (a folder with {SESSION_NAME}), a run log (.csv) "
                    "nor a map (.pt)")


def session_run_logs(path: Path) -> list[Path]:
    """The run-log files of every stored run of the session at `path`, in run_id order
    (read each with `run_log`)."""
    session = Session.open(path)
    logs = sorted(session.runs_dir / f"{p.stem}.csv" for p in session.runs_dir.glob("*.json"))
    if not logs:
        raise DataError(f"{path}: the session has no stored run yet")
    return logs


def run_log(path: Path) -> RunLog:
    """One run log: through its session when it is `<session>/runs/<run_id>.csv` (so a
    truncated copy is refused), else as a bare CSV of our columns."""
    session_dir = path.parent.parent
    if path.parent.name == "runs" and (session_dir / SESSION_NAME).is_file():
        columns, summary = Session.open(session_dir).load_run(path.stem)
        return RunLog(path.stem, columns, summary)
    columns = read_log_csv(path)
    missing = [name for name in BASE_COLUMN_NAMES if name not in columns]
    if missing:
        raise DataError(f"{path}: line 1: missing column(s) {', '.join(missing)} "
                        f"(a run log has at least the {len(BASE_COLUMN_NAMES)} columns of "
                        "docs/protocol.md §5)")
    return RunLog(path.stem, columns, None)
