"""One row per attempt: the `attempt` event's record, `attempts.csv`, and the table that
`g2p treadmill` prints as it goes and `g2p show` prints afterwards (no torch here, so listing
sessions stays quick)."""

from __future__ import annotations

import csv
import io
from dataclasses import asdict, dataclass, fields
from typing import Any

from host_learner.cycle_shape import N_SPOKES
from host_learner.search import SearchConfig

ATTEMPTS_NAME = "attempts.csv"
#: The reward that ended exploration in the paper, mm (the search's default).
PAPER_THRESHOLD_MM = SearchConfig.threshold_mm


@dataclass
class AttemptRecord:
    """One attempt as logged (the `attempt` event, docs/sessions.md)."""

    attempt: int  #: 1-based
    run_id: str  #: the run that completed (`-rN` after a retried fault)
    phase: str  #: the search's phase before the attempt: explore or exploit
    features: list[float]  #: the 10 spoke lengths, fractions of the reach
    reward_mm: float  #: belt travel backward during the run, mm
    mean_power_w: float  #: mean electrical power of the motors during the run, W
    best_reward_mm: float  #: best reward so far, this attempt included, mm
    sigma: float | None  #: spread of the exploitation draw (None while exploring)
    controller_map_version: int  #: map version that turned the features into activations
    map_version: int  #: map version saved after this attempt's refinement
    refine_epochs: int  #: Levenberg–Marquardt epochs of the refinement
    val_mse: float  #: validation MSE of the refined map, activation units squared
    run_s: float  #: start, wait and fetch of the run, s
    refine_s: float  #: the refinement, s
    turnaround_s: float  #: the rest of the attempt (trajectory, activations, storing, refinement), s
    faults: int  #: runs of this attempt that did not complete before this one

    @classmethod
    def from_event(cls, event: dict[str, Any]) -> AttemptRecord:
        """The record of an `attempt` event; events logged before `controller_map_version`
        existed ran attempt k through map version k − 1."""
        event = {"controller_map_version": int(event["attempt"]) - 1, **event}
        return cls(**{f.name: event[f.name] for f in fields(cls)})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: Columns of attempts.csv, in order, with their units (docs/sessions.md).
CSV_COLUMNS: tuple[tuple[str, str], ...] = (
    ("attempt", "1-based"),
    ("run_id", ""),
    ("phase", "explore or exploit, before the attempt"),
    *((f"feature_{i}", "fraction of the reach") for i in range(N_SPOKES)),
    ("reward_mm", "mm"),
    ("mean_power_w", "W"),
    ("best_reward_mm", "mm"),
    ("sigma", "empty while exploring"),
    ("controller_map_version", ""),
    ("map_version", ""),
    ("refine_epochs", ""),
    ("val_mse", "activation units squared"),
    ("run_s", "s"),
    ("refine_s", "s"),
    ("turnaround_s", "s"),
    ("faults", ""),
)


def attempts_csv(records: list[AttemptRecord]) -> str:
    """The text of attempts.csv: a header of CSV_COLUMNS' names, then one row per attempt
    (numbers as Python writes them, so they read back exactly)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(name for name, _ in CSV_COLUMNS)
    for r in records:
        writer.writerow([r.attempt, r.run_id, r.phase, *map(repr, r.features), repr(r.reward_mm),
                         repr(r.mean_power_w), repr(r.best_reward_mm),
                         "" if r.sigma is None else repr(r.sigma), r.controller_map_version,
                         r.map_version, r.refine_epochs, repr(r.val_mse), repr(r.run_s),
                         repr(r.refine_s), repr(r.turnaround_s), r.faults])
    return out.getvalue()


def legend(threshold_mm: float) -> list[str]:
    """What the table's columns mean, printed once above it (lines under 100 characters)."""
    paper = "the paper's threshold" if threshold_mm == PAPER_THRESHOLD_MM else \
        f"the paper's is {PAPER_THRESHOLD_MM:g} mm"
    return [
        f"reward   belt travel backward during the attempt, mm; reaching {threshold_mm:g} mm "
        f"({paper}) ends exploration",
        "best     the best reward so far, mm",
        "sigma    spread of the exploitation draws around the best features ('-' while exploring)",
        "val MSE  validation error of the map refined after the attempt, activations squared",
        "seconds  the whole attempt: run, trajectory, storing, refinement",
    ]


HEADER = (f"{'attempt':>7} {'phase':<8} {'reward mm':>10} {'best mm':>9} {'sigma':>6} "
          f"{'val MSE':>9} {'seconds':>8}")


def format_row(a: AttemptRecord) -> str:
    """One attempt as a line of the table under HEADER."""
    sigma = f"{a.sigma:.3f}" if a.sigma is not None else "-"
    return (f"{a.attempt:>7} {a.phase:<8} {a.reward_mm:>10.1f} {a.best_reward_mm:>9.1f} "
            f"{sigma:>6} {a.val_mse:>9.5f} {a.run_s + a.turnaround_s:>8.2f}")
