"""`g2p train-map INPUT`: train an inverse map on a run log or an .npz and report its errors.

INPUT is a CSV run log, either ours (header of `protocol.columns` names, one row per
tick) or the original rig's 8-column layout (Order, Start_Time, End_Time, PWM1-3 on
0-1000, HIP(deg), KNEE(deg)), whose angles and applied activations are resampled to a
uniform grid and differentiated; or an .npz holding `kinematics` (N×6: q1, q̇1, q̈1, q2,
q̇2, q̈2) and `activations` (N×k, any units). Columns and units: docs/formats.md. MSEs
are reported in the activations' units (squared).
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from host_learner.commands.out_path import refuse_existing
from host_learner.errors import DataError
from host_learner.map_config import DEFAULT_LAG_TICKS, MapConfig

if TYPE_CHECKING:
    from host_learner.inverse_map import TrainingRecord
from host_learner.formats.reading import read_training_csv
from protocol.cli_args import non_negative_int, positive_float, positive_int, seed_int

NPZ_ARRAYS = ("kinematics", "activations")


@dataclass(frozen=True)
class TrainingInput:
    """What an input file gives the map: paired kinematics and activations, the file's
    layout ("g2p", "paper" or "npz") and warnings about implausible values."""

    kinematics: np.ndarray  #: N×6, deg, deg/s, deg/s²
    activations: np.ndarray  #: N×k
    layout: str
    warnings: list[str] = field(default_factory=list)


def register(subparsers: Any) -> None:
    """Add the `train-map` subcommand to an argparse subparsers object."""
    defaults = MapConfig()
    parser = subparsers.add_parser(
        "train-map",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("input", type=Path,
                        help="a CSV run log (ours or the original 8-column layout) or an .npz "
                             "(kinematics, activations)")
    parser.add_argument("--out", type=Path, help="save the trained map to this file")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the split and initial weights (default %(default)s)"
    )
    parser.add_argument(
        "--hidden", type=positive_int, default=defaults.hidden, help="hidden units (default %(default)s)"
    )
    parser.add_argument("--max-epochs", type=positive_int, default=defaults.max_epochs,
                        help="most training epochs (default %(default)s)")
    parser.add_argument(
        "--max-fail",
        type=positive_int,
        default=defaults.max_fail,
        help="stop after this many epochs without a better validation MSE (default %(default)s)",
    )
    parser.add_argument(
        "--rate-hz", "--rate", dest="rate",
        type=positive_float,
        metavar="HZ",
        help="resampling rate of a CSV log (default: from its median tick interval; the rig runs at 78 Hz)",
    )
    parser.add_argument(
        "--lowpass-hz", "--lowpass", dest="lowpass", type=positive_float, metavar="HZ",
        help="zero-phase low-pass of a CSV log's angles"
    )
    parser.add_argument(
        "--lag-ticks",
        type=non_negative_int,
        metavar="N",
        help="pair a CSV log's activations with the kinematics N samples later, samples of the "
        f"--rate grid (default {DEFAULT_LAG_TICKS}; an .npz is used as paired)",
    )
    parser.add_argument(
        "--curvature-samples",
        type=non_negative_int,
        default=defaults.curvature_samples,
        help="samples the Gauss–Newton matrix is built from per epoch; 0 for all of them, i.e. exact LM "
        "(default %(default)s)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Train, optionally save, print the report; returns the exit status."""
    refuse_existing(args.out, args.force)
    lag = _lag_ticks(args)
    data = load_training_data(args.input, rate_hz=args.rate, lowpass_hz=args.lowpass,
                              lag_ticks=DEFAULT_LAG_TICKS if lag is None else lag)
    for warning in data.warnings:
        print(f"g2p: warning: {warning}", file=sys.stderr)
    kin, act = data.kinematics, data.activations
    from host_learner.inverse_map import InverseMap  # imports torch

    config = MapConfig(hidden=args.hidden, max_epochs=args.max_epochs, max_fail=args.max_fail,
                       curvature_samples=args.curvature_samples or None)
    inverse_map, record = InverseMap.fit(kin, act, config=config, seed=args.seed)
    from host_learner.trajectory import JointRange  # scipy: imported when a map is trained

    inverse_map.joint_range = JointRange.from_angles(kin[:, 0], kin[:, 3])
    if args.out is not None:
        inverse_map.save(args.out)
    summary = {**_summary(record, args, lag), "layout": data.layout, "warnings": data.warnings}
    print(json.dumps(summary) if args.json else _text(summary))
    return 0


def load_training_data(
    path: Path, *, rate_hz: float | None = None, lowpass_hz: float | None = None,
    lag_ticks: int = DEFAULT_LAG_TICKS,
) -> TrainingInput:
    """Kinematics and activations from a CSV run log, ours or the original layout (paired
    with `lag_ticks`, see `kinematics_and_activations_from_log`), or an .npz (used as paired)."""
    if path.is_dir():
        raise DataError(f"{path} is a directory: give a .csv run log or an .npz file")
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return TrainingInput(*_load_npz(path), layout="npz")
    if suffix == ".csv":
        from host_learner.dataset import kinematics_and_activations_from_log  # scipy

        columns, warnings, layout = read_training_csv(path)
        try:
            kin, act = kinematics_and_activations_from_log(columns, rate_hz, lowpass_hz=lowpass_hz,
                                                           lag_ticks=lag_ticks)
        except DataError as exc:
            found = ", ".join(columns) or "none"
            raise DataError(f"{path}: {exc} (columns found: {found})") from None
        return TrainingInput(kin, act, layout, warnings)
    raise DataError(f"{path}: expected a .csv run log or an .npz, not {suffix or 'no suffix'}")


def _load_npz(path: Path) -> tuple[np.ndarray, np.ndarray]:
    if not zipfile.is_zipfile(path):  # np.load would guess another format and say "pickled"
        raise DataError(f"{path} is not an .npz (not a zip archive, or a truncated one): write it "
                        "with numpy.savez(path, kinematics=..., activations=...)")
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise DataError(f"{path}: not a readable .npz ({exc})") from exc
    with archive:
        missing = [name for name in NPZ_ARRAYS if name not in archive.files]
        if missing:
            found = ", ".join(archive.files) or "none"
            raise DataError(f"{path} has no array {missing[0]!r} (arrays found: {found})")
        try:
            return archive["kinematics"], archive["activations"]
        except ValueError as exc:  # e.g. an object array, which would need pickle
            raise DataError(f"{path}: cannot read its arrays ({exc})") from exc
        except (OSError, zipfile.BadZipFile, EOFError) as exc:  # a member cut short
            raise DataError(f"{path}: an array is truncated or corrupt ({exc})") from exc


def _lag_ticks(args: argparse.Namespace) -> int | None:
    """The pairing lag of a CSV input (None for an .npz, which comes paired)."""
    if args.input.suffix.lower() == ".csv":
        return DEFAULT_LAG_TICKS if args.lag_ticks is None else int(args.lag_ticks)
    if args.lag_ticks is not None:
        raise DataError(f"{args.input}: --lag-ticks applies to a CSV run log; an .npz comes paired")
    return None


def _summary(record: TrainingRecord, args: argparse.Namespace, lag_ticks: int | None) -> dict[str, Any]:
    return {
        "input": str(args.input),
        "n_samples": record.n_samples,
        "n_train": record.n_train,
        "n_val": record.n_val,
        "n_test": record.n_test,
        "train_mse": record.train_mse,
        "val_mse": record.val_mse,
        "test_mse": record.test_mse,
        "epochs": record.epochs,
        "best_epoch": record.best_epoch,
        "stop_reason": record.stop_reason,
        "wall_s": record.wall_s,
        "seed": record.seed,
        "lag_ticks": lag_ticks,
        "out": None if args.out is None else str(args.out),
    }


def _text(summary: dict[str, Any]) -> str:
    lines = [
        f"{summary['input']}: {summary['n_samples']} samples "
        f"({summary['n_train']} train / {summary['n_val']} validation / {summary['n_test']} test), "
        f"seed {summary['seed']}",
        f"  train MSE       {summary['train_mse']:.6g}",
        f"  validation MSE  {summary['val_mse']:.6g}",
        f"  test MSE        {summary['test_mse']:.6g}   (activations' units, squared)",
        f"  epochs          {summary['epochs']} (kept epoch {summary['best_epoch']}), "
        f"stopped: {summary['stop_reason']}",
        f"  wall time       {summary['wall_s']:.3f} s",
    ]
    if summary["out"] is not None:
        lines.append(f"  saved           {summary['out']}")
    lines.insert(1, f"  layout          {summary['layout']}")
    return "\n".join(lines)
