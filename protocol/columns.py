"""The run log: one row per loop tick, the CSV-equivalent table of the paper's rig.

Both sides name columns from here: the daemon's journal, the `fetch` reply, the
host's session files and every reader of them. Times are seconds since the
run's first tick; activations and duties are fractions in [0, 1].
"""

from __future__ import annotations

import struct

import numpy as np

MOTORS = ("m0", "m1", "m2")

#: (column name, numpy dtype string, unit / meaning)
LOG_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("tick", "<u4", "tick index from 0"),
    ("t_start_s", "<f8", "tick start, s since the run's first deadline"),
    ("t_end_s", "<f8", "tick end (outputs written), s since the run's first deadline"),
    *((f"req_{m}", "<f8", f"requested activation of {m}, [0, 1]") for m in MOTORS),
    *((f"act_{m}", "<f8", f"applied activation of {m} after the clamp, [0, 1]") for m in MOTORS),
    *((f"duty_{m}", "<f8", f"PWM duty written for {m}, [0, 1]") for m in MOTORS),
    ("hip_deg", "<f8", "proximal joint angle, degrees"),
    ("knee_deg", "<f8", "distal joint angle, degrees"),
    ("treadmill_mm", "<f8", "belt position since the run start, mm, backward (propulsion) positive"),
    *((f"power_{m}_w", "<f8", f"mean electrical power of {m} over the tick, W") for m in MOTORS),
    *((f"energy_{m}_j", "<f8", f"electrical energy of {m} over the tick, J") for m in MOTORS),
    ("lateness_ms", "<f8", "tick start minus its deadline, ms"),
    ("flags", "<u4", "bit set of FLAG_* values"),
    # A feedback run's controller (docs/protocol.md §8.1); NaN in every other run.
    ("des_hip_deg", "<f8", "desired proximal joint angle of a feedback run, degrees"),
    ("des_knee_deg", "<f8", "desired distal joint angle of a feedback run, degrees"),
    ("fb_hip_deg", "<f8", "proximal angle the controller used (the reading delay_ticks "
                          "earlier), degrees; NaN before the first has arrived"),
    ("fb_knee_deg", "<f8", "distal angle the controller used (the reading delay_ticks "
                           "earlier), degrees; NaN before the first has arrived"),
)

COLUMN_NAMES: tuple[str, ...] = tuple(name for name, _, _ in LOG_COLUMNS)

#: The columns a feedback run adds, NaN in every other run (the last four of a row).
FEEDBACK_COLUMNS: tuple[str, ...] = ("des_hip_deg", "des_knee_deg", "fb_hip_deg", "fb_knee_deg")
#: The columns of every run log, also those written before feedback runs existed (journal
#: format 1, session run logs of 23 columns).
BASE_COLUMN_NAMES: tuple[str, ...] = COLUMN_NAMES[: -len(FEEDBACK_COLUMNS)]

#: numpy structured dtype of one row, as stored in the journal's rows.bin.
ROW_DTYPE = np.dtype([(name, dtype) for name, dtype, _ in LOG_COLUMNS])

#: the same row as a `struct.Struct` (packed, little-endian, as ROW_DTYPE): the loop writes
#: a row's Python values with one `pack_into`, ~0.4 µs against ~0.9 µs for assigning a
#: tuple to a structured array's element.
ROW_STRUCT = struct.Struct("<" + "".join({"<u4": "I", "<f8": "d"}[dtype]
                                         for _, dtype, _ in LOG_COLUMNS))

REQUESTED = tuple(f"req_{m}" for m in MOTORS)
APPLIED = tuple(f"act_{m}" for m in MOTORS)
DUTY = tuple(f"duty_{m}" for m in MOTORS)
POWER = tuple(f"power_{m}_w" for m in MOTORS)
ENERGY = tuple(f"energy_{m}_j" for m in MOTORS)

# Per-row flags.
FLAG_HIP_INVALID = 1 << 0  #: hip encoder read failed; hip_deg repeats the last good value
FLAG_KNEE_INVALID = 1 << 1  #: knee encoder read failed; knee_deg repeats the last good value
FLAG_TREADMILL_INVALID = 1 << 2  #: treadmill counter unavailable (reserved: no rig sets it)
FLAG_POWER_INVALID = 1 << 3  #: a power sensor did not answer; its power/energy are 0
FLAG_CLAMPED = 1 << 4  #: the requested activation was clamped into the tension band
FLAG_LATE = 1 << 5  #: the tick started later than the lateness tolerance
FLAG_OVERRUN = 1 << 6  #: the tick's work ran past the next deadline
FLAG_OVERCURRENT = 1 << 7  #: a motor exceeded its power limit on this tick
#: this tick's reading ended the run with a fault: act_* hold the idle tension the outputs
#: went to, duty_* are NaN (the loop wrote no duty); it is the run's last row
FLAG_FAULT = 1 << 8

def empty_rows(n: int) -> np.ndarray:
    """A zeroed structured array of `n` log rows."""
    return np.zeros(n, dtype=ROW_DTYPE)


def as_current_rows(rows: np.ndarray) -> np.ndarray:
    """Rows of an older layout (a structured array whose columns are a subset of
    ROW_DTYPE's) as ROW_DTYPE rows: the columns they lack are NaN."""
    if rows.dtype == ROW_DTYPE:
        return rows
    out = np.zeros(len(rows), dtype=ROW_DTYPE)
    for name in FEEDBACK_COLUMNS:
        out[name] = np.nan
    for name in rows.dtype.names or ():
        out[name] = rows[name]
    return out


def rows_to_columns(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Split a structured row array into contiguous per-column arrays (the wire form)."""
    return {name: np.ascontiguousarray(rows[name]) for name in COLUMN_NAMES}
