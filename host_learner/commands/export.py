"""`g2p export TARGET --format FORMAT`: a session's or a run's logs, or a map, in an open format.

TARGET is a session folder (every stored run, one file each, into a folder), one run
log (`<session>/runs/<run_id>.csv`, or any CSV of our columns), or a map file (`.pt`).
Formats (docs/formats.md):

  csv      our 23 columns, lossless (the session's own run-log format)
  paper    the original rig's 8 columns: Order, Start_Time, End_Time, PWM1-3 (0-1000), HIP(deg), KNEE(deg)
  mat      MATLAB .mat: kinematics (N×2, rad), activations (N×3, 0..1), t_s, treadmill_mm, power_w, log
  parquet  our 23 columns in Parquet (needs the parquet extra: pip install 'g2p-rig[parquet]')
  npz      a map: weights, scalers and config, readable with numpy alone
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from host_learner.commands.out_path import refuse_existing
from host_learner.errors import DataError

#: format → file suffix
SUFFIXES = {"csv": ".csv", "paper": ".paper.csv", "mat": ".mat", "parquet": ".parquet", "npz": ".npz"}
RUN_FORMATS = ("csv", "paper", "mat", "parquet")


def register(subparsers: Any) -> None:
    """Add the `export` subcommand to an argparse subparsers object."""
    parser = subparsers.add_parser(
        "export", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("target", type=Path, help="a session folder, a run log (.csv) or a map (.pt)")
    parser.add_argument("--format", required=True, choices=tuple(SUFFIXES), help="the format to write")
    parser.add_argument("--out", type=Path,
                        help="the file (a run, a map) or folder (a session) to write "
                             "(default: ./RUN_ID.SUFFIX, ./MAP.npz or ./SESSION-FORMAT/)")
    parser.add_argument("--force", action="store_true", help="replace files that exist")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Export, then say what was written; returns the exit status."""
    from host_learner.formats.targets import run_log, session_run_logs, target_kind
    from host_learner.progress import Reporter

    kind = target_kind(args.target)
    fmt = args.format
    if (kind == "map") != (fmt == "npz"):
        raise DataError(f"{args.target}: a map exports only as --format npz" if kind == "map" else
                        f"--format npz writes a map (.pt); {args.target} is a {kind}: use one of "
                        f"{', '.join(RUN_FORMATS)}")
    if fmt == "parquet":
        from host_learner.formats.parquet import require_pyarrow

        require_pyarrow()  # before anything is read or written
    written: list[dict[str, Any]] = []
    if kind == "map":
        from host_learner.formats.map_npz import write_map_npz

        out = _free(args.out or Path(args.target.stem + SUFFIXES[fmt]), args.force, args.target)
        write_map_npz(out, args.target)
        written.append({"path": str(out), "run_id": None, "rows": None})
    else:
        sources = session_run_logs(args.target) if kind == "session" else [args.target]
        writer = _writer(fmt)
        if kind == "session":
            folder = args.out or Path(f"{args.target.resolve().name}-{fmt}")
            paths = [folder / (source.stem + SUFFIXES[fmt]) for source in sources]
        else:
            paths = [args.out or Path(args.target.stem + SUFFIXES[fmt])]
        paths = [_free(path, args.force, source) for path, source in zip(paths, sources, strict=True)]
        reporter = Reporter(quiet=args.json)
        for n, (path, source) in enumerate(zip(paths, sources, strict=True)):
            log = run_log(source)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer(path, log)
            written.append({"path": str(path), "run_id": log.run_id, "rows": log.n_rows})
            reporter.bar("export", n + 1, len(sources))
    report = {"target": str(args.target), "kind": kind, "format": fmt, "files": written}
    if args.json:
        print(json.dumps(report))
    else:
        for item in written:
            rows = "" if item["rows"] is None else f" ({item['rows']} rows)"
            print(f"wrote {item['path']}{rows}")
    return 0


def _writer(fmt: str) -> Callable[[Path, Any], None]:
    """The function that writes one run in `fmt`."""
    if fmt == "csv":
        from host_learner.logfile import write_log_csv

        return lambda path, log: write_log_csv(path, log.columns)
    if fmt == "paper":
        from host_learner.formats.paper import write_paper_csv

        return lambda path, log: write_paper_csv(path, log.columns)
    if fmt == "mat":
        from host_learner.formats.matlab import write_mat

        return write_mat
    from host_learner.formats.parquet import write_parquet

    return write_parquet


def _free(path: Path, force: bool, source: Path) -> Path:
    """`path`, unless it is `source`, a folder, or a file that is there while `force` is not
    given (a DataError naming it)."""
    if path.exists() and path.resolve() == source.resolve():
        raise DataError(f"--out: {path} is the file being exported; write elsewhere")
    refuse_existing(path, force)
    return path
