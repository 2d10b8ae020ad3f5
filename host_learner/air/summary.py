"""The session folder's report files: `summary.json` (its `kind` and headline numbers) and
the `figures/` directory, shared with the other experiment commands."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Any

from host_learner.report.summary import SUMMARY_NAME
from host_learner.session import Session
from protocol.files import write_atomic


def machine() -> dict[str, Any]:
    """What the experiment ran on: OS, Python, CPU model and core count."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"platform": platform.platform(), "python": platform.python_version(), "cpu": cpu,
            "cores": os.cpu_count()}


def figures_dir(session: Session) -> Path:
    """`<session>/figures/`, created on first use."""
    path = session.root / "figures"
    path.mkdir(exist_ok=True)
    return path


def write_summary(session: Session, kind: str, wall_s: float, **numbers: Any) -> dict[str, Any]:
    """Write `<session>/summary.json` and return it: kind, session, seed, wall time, machine,
    the figures written so far and the experiment's own numbers."""
    figures = sorted(p.name for p in (session.root / "figures").glob("*.png"))
    summary = {"kind": kind, "session": str(session.root), "seed": session.seed,
               "wall_s": wall_s, "machine": machine(), "figures": figures, **numbers}
    write_atomic(session.root / SUMMARY_NAME, json.dumps(summary, indent=1, sort_keys=True))
    return summary
