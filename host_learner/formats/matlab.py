"""MATLAB `.mat` (level 5, scipy.io): one run as the matrices the original analysis code used.

Variables (N rows, one per tick):
    kinematics    N×2  hip and knee angles, rad (MATLAB's trigonometry takes radians)
    activations   N×3  applied activations of m0, m1, m2, 0..1
    t_s           N×1  tick start, s since the run's first tick
    treadmill_mm  N×1  belt travel since the run start, mm, backward positive
    power_w       N×3  mean electrical power per motor over the tick, W
    log           struct of every run-log column under its own name and unit (protocol.columns)
    run_id        char
    summary_json  char, the daemon's run summary as JSON ('' when unknown)
All float64, stored exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from host_learner.formats.targets import RunLog
from protocol.columns import APPLIED, POWER


def mat_variables(run: RunLog) -> dict[str, object]:
    """The `.mat` file's variables for `run` (see the module docstring)."""
    c = run.columns
    column = lambda name: np.asarray(c[name], dtype=np.float64).reshape(-1, 1)  # noqa: E731
    return {
        "kinematics": np.radians(np.hstack([column("hip_deg"), column("knee_deg")])),
        "activations": np.hstack([column(a) for a in APPLIED]),
        "t_s": column("t_start_s"),
        "treadmill_mm": column("treadmill_mm"),
        "power_w": np.hstack([column(p) for p in POWER]),
        "log": {name: np.asarray(values).reshape(-1, 1) for name, values in c.items()},
        "run_id": run.run_id,
        "summary_json": "" if run.summary is None else json.dumps(run.summary, sort_keys=True),
    }


def write_mat(path: Path, run: RunLog) -> None:
    """Write `run` as a MATLAB level-5 `.mat` file (compressed)."""
    import scipy.io  # the host extra

    scipy.io.savemat(path, mat_variables(run), do_compression=True, oned_as="column")
