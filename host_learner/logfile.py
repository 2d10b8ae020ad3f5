"""Run logs as CSV: a header line of column names, then one row per tick.

Column names and dtypes are those of `protocol.columns`; columns the protocol does not
know are read as float64. Numbers are written with `repr`, the shortest text that reads
back to the same float64, so a write/read round trip is lossless (NaN and ±inf included).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from host_learner.errors import DataError
from protocol.columns import ROW_DTYPE

_NUMERIC_KINDS = "uif"


def write_log_csv(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write per-column arrays (all 1-D, numeric, the same length) as a CSV run log.

    Columns are written in the dict's order (`protocol.columns.rows_to_columns` gives the
    protocol's order).
    """
    Path(path).write_text(log_csv_text(columns), encoding="ascii")


def log_csv_text(columns: dict[str, np.ndarray]) -> str:
    """The text `write_log_csv` writes (for a caller that writes it atomically)."""
    names = list(columns)
    arrays = [np.asarray(columns[name]) for name in names]
    for name, array in zip(names, arrays, strict=True):
        if not name or any(c in name for c in ', \t\r\n"'):
            raise DataError(f"column name {name!r} cannot be written to a CSV header")
        if array.ndim != 1 or array.dtype.kind not in _NUMERIC_KINDS:
            raise DataError(f"column {name} must be a 1-D numeric array, got {array.dtype} {array.shape}")
    lengths = sorted({len(array) for array in arrays})
    if len(lengths) > 1:
        raise DataError(f"log columns have different lengths: {lengths}")
    out = io.StringIO()
    out.write(",".join(names) + "\n")
    for row in zip(*(array.tolist() for array in arrays), strict=True):
        out.write(",".join(map(repr, row)) + "\n")
    return out.getvalue()


def read_log_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a CSV run log into per-column arrays, in the file's column order.

    Raises:
        DataError: unreadable file, empty or duplicated header, or a row that does not
            parse (wrong number of fields, not a number).
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    if not lines or not lines[0].strip():
        raise DataError(f"{path} is empty: expected a header line of column names")
    names = [name.strip() for name in lines[0].split(",")]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates or "" in names:
        raise DataError(f"{path}: header has empty or duplicated column names: {duplicates}")
    dtype = np.dtype([(name, _column_dtype(name)) for name in names])
    numbered = [(n, line) for n, line in enumerate(lines[1:], start=2) if line.strip()]
    for n, line in numbered:
        fields = line.count(",") + 1
        if fields != len(names):
            cut = " (truncated?)" if n == len(lines) and fields < len(names) else ""
            raise DataError(f"{path}: line {n} has {fields} fields, the header {len(names)}{cut}")
    if not numbered:
        table = np.empty(0, dtype=dtype)
    else:
        try:
            table = np.loadtxt([line for _, line in numbered], delimiter=",", dtype=dtype, ndmin=1)
        except ValueError as exc:
            raise DataError(f"{path}: {_bad_value(numbered, names, dtype)} ({exc})") from exc
    return {name: np.ascontiguousarray(table[name]) for name in names}


def _bad_value(numbered: list[tuple[int, str]], names: list[str], dtype: np.dtype) -> str:
    """Where the first value that does not parse is: 'line N, column NAME: TEXT'."""
    for n, line in numbered:
        for name, text in zip(names, line.split(","), strict=True):
            try:
                np.array(text.strip()).astype(dtype[name])
            except ValueError:
                return f"line {n}, column {name}: {text.strip()!r} is not a number"
    return "a value does not parse"


def _column_dtype(name: str) -> np.dtype:
    """The protocol's dtype of a known column, float64 otherwise."""
    if ROW_DTYPE.names is not None and name in ROW_DTYPE.names:
        return ROW_DTYPE[name]
    return np.dtype(np.float64)
