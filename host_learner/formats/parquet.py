"""Parquet (pyarrow, the optional `parquet` extra): one run's full log, one column each.

Column names and types are those of `protocol.columns` (uint32 tick and flags, float64
the rest), so values are stored exactly; the file's schema metadata holds `run_id` and
`summary_json` (the daemon's run summary, `""` when unknown).
"""

from __future__ import annotations

import json
from pathlib import Path

from host_learner.errors import LearnerError
from host_learner.formats.targets import RunLog
from protocol.columns import ROW_DTYPE

INSTALL_HINT = "pip install 'g2p-rig[parquet]' (or pip install pyarrow)"


class ParquetUnavailable(LearnerError):
    """Parquet was asked for and pyarrow is not installed."""


def require_pyarrow() -> None:
    """Raise ParquetUnavailable, saying how to install the extra, if pyarrow is missing."""
    try:
        import pyarrow  # noqa: F401
    except ModuleNotFoundError:
        raise ParquetUnavailable(f"--format parquet needs pyarrow, which is not installed: "
                                 f"{INSTALL_HINT}") from None


def write_parquet(path: Path, run: RunLog) -> None:
    """Write `run` as one Parquet file."""
    require_pyarrow()
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = list(run.columns)
    arrays = [pa.array(run.columns[name].astype(_dtype(name), copy=False)) for name in names]
    summary = "" if run.summary is None else json.dumps(run.summary, sort_keys=True)
    table = pa.table(arrays, names=names, metadata={"run_id": run.run_id, "summary_json": summary})
    pq.write_table(table, path)


def _dtype(name: str) -> str:
    assert ROW_DTYPE.fields is not None
    return ROW_DTYPE.fields[name][0].str if name in ROW_DTYPE.fields else "<f8"
