"""Run logs for training: our CSV or the original rig's layout, checked row by row."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host_learner.errors import DataError
from host_learner.formats.paper import from_paper, is_paper
from host_learner.logfile import read_log_csv

HEADER_LINES = 1  #: a CSV's first data row is on line 2


def read_training_csv(path: Path) -> tuple[dict[str, np.ndarray], list[str], str]:
    """(columns named as in `protocol.columns`, warnings, layout "g2p" or "paper").

    Raises DataError naming the line: a row that does not parse (`read_log_csv`), a
    missing column of the original layout, a time that does not increase.
    """
    columns = read_log_csv(path)
    layout = "paper" if is_paper(list(columns)) else "g2p"
    warnings: list[str] = []
    if layout == "paper":
        columns, warnings = from_paper(path, columns)
    check_increasing(path, columns, "t_start_s", "Start_Time" if layout == "paper" else "t_start_s")
    return columns, warnings, layout


def check_increasing(path: Path, columns: dict[str, np.ndarray], name: str, label: str) -> None:
    """DataError with the line number of the first time in column `name` that does not
    increase (`label` is the column's name in the file)."""
    if name not in columns:
        return  # the reader of the columns names what is missing
    t = np.asarray(columns[name], dtype=np.float64)
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        row = int(bad[0]) + 1
        line = row + HEADER_LINES + 1
        raise DataError(f"{path}: line {line}: {label} {float(t[row])!r} does not follow "
                        f"{float(t[row - 1])!r} (time must increase from row to row)")
