"""The original rig's 8-column layout: Order, Start_Time, End_Time, PWM1–3, HIP(deg), KNEE(deg).

Times in s since the run's first tick, PWM on the original 0–1000 scale (1000 × the
applied activation of motors m0, m1, m2), angles in degrees; Order counts rows from 1.
Written with `repr` like our run logs, so values read back within one rounding of the
×1000 scale (relative 1e-15).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host_learner.errors import DataError
from host_learner.logfile import write_log_csv
from protocol.columns import APPLIED

PAPER_COLUMNS = ("Order", "Start_Time", "End_Time", "PWM1", "PWM2", "PWM3", "HIP(deg)", "KNEE(deg)")
PWM_COLUMNS = ("PWM1", "PWM2", "PWM3")
PWM_FULL_SCALE = 1000.0  #: the original rig's PWM value at activation 1
#: our column for each of the layout's (Order is our tick + 1, PWM our act_* × 1000)
OURS = {"Start_Time": "t_start_s", "End_Time": "t_end_s", "HIP(deg)": "hip_deg",
        "KNEE(deg)": "knee_deg", **dict(zip(PWM_COLUMNS, APPLIED, strict=True))}
PLAUSIBLE_DEG = 180.0  #: a joint angle beyond ± this is not a reading of the leg


def to_paper(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Our run-log columns → the 8 columns of the original layout."""
    paper: dict[str, np.ndarray] = {"Order": np.asarray(columns["tick"], dtype=np.int64) + 1}
    for name in PAPER_COLUMNS[1:]:
        values = np.asarray(columns[OURS[name]], dtype=np.float64)
        paper[name] = values * PWM_FULL_SCALE if name in PWM_COLUMNS else values
    return paper


def write_paper_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write a run log in the original layout."""
    write_log_csv(path, to_paper(columns))


def is_paper(names: list[str]) -> bool:
    """True if a CSV header is (meant to be) the original layout rather than ours."""
    return bool(set(names) & set(PAPER_COLUMNS[1:]))


def from_paper(path: Path, paper: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], list[str]]:
    """The original layout's columns → ours (tick, times, act_*, angles) and warnings, one per
    column with values outside a plausible range (angles beyond ±180°, PWM outside 0–1000),
    with their counts: they are kept, so the fit is not silent about them."""
    missing = [name for name in PAPER_COLUMNS if name not in paper]
    if missing:
        raise DataError(f"{path}: line 1: the original layout's column(s) {', '.join(missing)} are "
                        f"missing (expected {', '.join(PAPER_COLUMNS)})")
    warnings = []
    for name, low, high, unit in (("HIP(deg)", -PLAUSIBLE_DEG, PLAUSIBLE_DEG, "°"),
                                  ("KNEE(deg)", -PLAUSIBLE_DEG, PLAUSIBLE_DEG, "°"),
                                  *((p, 0.0, PWM_FULL_SCALE, "") for p in PWM_COLUMNS)):
        outside = int(np.count_nonzero((paper[name] < low) | (paper[name] > high)))
        if outside:
            warnings.append(f"{path}: {outside} of {len(paper[name])} {name} values are outside "
                            f"{low:g}{unit}..{high:g}{unit} (kept; check the column's units)")
    ours = {"tick": np.asarray(paper["Order"]) - 1}
    for name, column in OURS.items():
        values = np.asarray(paper[name], dtype=np.float64)
        ours[column] = values / PWM_FULL_SCALE if name in PWM_COLUMNS else values
    return ours, warnings
