"""What the view shows of a session folder: its attempt table, its reward so far, the runs
it holds, and one run's trace to scrub through.

Everything here reads the folder as it is at the moment of the call, so a session still
being written (an experiment's `--view`) shows what it has recorded so far. Angles are in
degrees, belt travel in mm (backward positive), power in W, times in s since the run's
first tick; a value that is not a number (NaN) goes to the page as null.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.attempt_table import AttemptRecord
from host_learner.errors import LearnerError
from host_learner.session import SESSION_NAME, Session, SessionError, read_json, recorded_runs
from protocol.columns import APPLIED, POWER

#: The attempt table's columns as the page heads them (units in the heading).
TREADMILL_COLUMNS = ("attempt", "phase", "reward mm", "best mm", "sigma", "val MSE", "seconds")
AIR_COLUMNS = ("run", "run_id", "rows")


def open_recorded(root: Path, *, need_runs: bool = True) -> Session:
    """The session at `root` for `g2p view SESSION`: a folder that is not a session, or
    (with `need_runs`) a session that has recorded no runs, is a LearnerError saying so."""
    if not (root / SESSION_NAME).is_file():
        raise LearnerError(f"{root} is not a session (it has no {SESSION_NAME})"
                           if root.is_dir() else f"{root} is not a session folder")
    session = Session.open(root)
    if need_runs and not recorded_runs(session.events()):
        raise LearnerError(f"{root} has recorded no runs: nothing to view")
    return session


def session_state(root: Path) -> dict[str, Any]:
    """The session as the page's side panel shows it: name, kind, rig, the runs it holds
    (run_id and label, in the order recorded), the attempt table and the reward so far.
    A folder not (yet) a session is `{"waiting": path}`."""
    if not (root / SESSION_NAME).is_file():
        return {"waiting": str(root)}
    session = Session.open(root)
    events = session.events()
    runs = [{"run_id": run_id, "label": step} for step, run_id in recorded_runs(events)]
    hello = session.meta.get("hello") or {}
    state: dict[str, Any] = {"name": session.name, "kind": session.kind,
                             "rig": hello.get("rig", "unknown"), "runs": runs}
    attempts = [AttemptRecord.from_event(e) for e in events if e["kind"] == "attempt"]
    if session.kind in ("treadmill", "babble"):
        state["columns"] = TREADMILL_COLUMNS
        state["rows"] = [[a.attempt, a.phase, round(a.reward_mm, 1), round(a.best_reward_mm, 1),
                          None if a.sigma is None else round(a.sigma, 3), round(a.val_mse, 5),
                          round(a.run_s + a.turnaround_s, 2)] for a in attempts]
        state["rewards_mm"] = [a.reward_mm for a in attempts]
        state["best_mm"] = attempts[-1].best_reward_mm if attempts else None
    else:
        air = [e for e in events if e["kind"] == "air_run"]
        state["columns"] = AIR_COLUMNS
        state["rows"] = [[e["step"], e["run_id"], _rows(session, str(e["run_id"]))] for e in air]
        state["rewards_mm"], state["best_mm"] = [], None
    return state


def run_trace(root: Path, run_id: str) -> dict[str, Any]:
    """One recorded run of the session at `root`, every row: `t_s`, `hip_deg`, `knee_deg`,
    the desired `des_hip_deg`/`des_knee_deg` (a feedback run's logged ones, else a
    treadmill attempt's cycle from its features, else null), `belt_mm`, `activations` (3
    lists, [0, 1]) and `power_w` (the three motors' sum). A run the session does not hold
    is a SessionError."""
    session = Session.open(root)
    events = session.events()
    if run_id not in {r for _, r in recorded_runs(events)}:
        raise SessionError(f"{root} holds no run {run_id!r}")
    columns, _ = session.load_run(run_id)
    n = len(columns["t_start_s"])
    des_hip, des_knee = _desired(session, events, run_id, columns, n)
    return {
        "run_id": run_id,
        "t_s": _numbers(columns["t_start_s"]),
        "hip_deg": _numbers(columns["hip_deg"]),
        "knee_deg": _numbers(columns["knee_deg"]),
        "des_hip_deg": _numbers(des_hip),
        "des_knee_deg": _numbers(des_knee),
        "belt_mm": _numbers(columns["treadmill_mm"]),
        "activations": [_numbers(columns[c]) for c in APPLIED],
        "power_w": _numbers(sum(np.asarray(columns[c], dtype=np.float64) for c in POWER)),
    }


def _desired(session: Session, events: list[dict[str, Any]], run_id: str,
             columns: dict[str, np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    """The run's desired hip and knee angles, degrees, (n,) each; NaN where none is known."""
    if "des_hip_deg" in columns and np.isfinite(columns["des_hip_deg"]).any():
        return (np.asarray(columns["des_hip_deg"], dtype=np.float64),
                np.asarray(columns["des_knee_deg"], dtype=np.float64))
    attempt = next((e for e in events if e["kind"] == "attempt" and e["run_id"] == run_id), None)
    babble_map = next((e for e in events if e["kind"] == "babble_map"), None)
    if attempt is None or babble_map is None:
        return np.full(n, np.nan), np.full(n, np.nan)
    from host_learner.trajectory import JointRange, cycle_from_features  # scipy
    from host_learner.treadmill_config import TreadmillConfig

    shape = TreadmillConfig.from_dict(session.meta["config"]).cycle
    cycle = cycle_from_features(np.asarray(attempt["features"]),
                                JointRange.from_dict(babble_map["joint_range"]), shape)
    tiled = np.resize(cycle, (n, 2))  # the cycle repeated, as the attempt's activations were
    return tiled[:, 0], tiled[:, 1]


def _rows(session: Session, run_id: str) -> int | None:
    """The row count a stored run's summary file gives, None if it cannot be read."""
    try:
        info = read_json(session.runs_dir / f"{run_id}.json")
    except SessionError:
        return None
    rows = info.get("rows") if isinstance(info, dict) else None
    return rows if isinstance(rows, int) else None


def _numbers(values: Any) -> list[float | None]:
    """A column as JSON numbers, NaN and infinities as null."""
    return [v if math.isfinite(v) else None for v in np.asarray(values, dtype=np.float64).tolist()]
