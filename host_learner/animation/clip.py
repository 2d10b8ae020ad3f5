"""The run `g2p animate` draws, and the ticks of it that become frames.

`--attempt` names the run: `best` (the treadmill search's best attempt), a number (the
treadmill's attempt N, or an air experiment's run N, its `air_run` step), or `babble`.
Logs are at the rig's rate (78 Hz); a video shows every k-th tick, k chosen for about
TARGET_FPS frames per second, so that it plays in real time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from host_learner.animation.leg import HIP_HEIGHT_M
from host_learner.errors import DataError
from host_learner.search import SearchState
from host_learner.session import Session, recorded_runs
from protocol.columns import APPLIED

TARGET_FPS = 26.0  #: frames per second a video aims at (78 Hz / 3)


@dataclass(frozen=True)
class Clip:
    """One recorded run, as the animation needs it. Times in s since the run's first tick,
    angles in degrees, belt travel in mm (backward positive), activations in [0, 1]."""

    session: str
    run_id: str
    label: str  #: what the run is, in words ("attempt 3 (best), 121.4 mm")
    scene: str  #: "treadmill" or "air": where the belt is
    rig: str  #: the rig that recorded it (the daemon's hello: "sim", "hardware", ...)
    rate_hz: float
    t_s: np.ndarray
    hip_deg: np.ndarray
    knee_deg: np.ndarray
    belt_mm: np.ndarray
    activations: np.ndarray  #: (N, 3), the applied activations of m0, m1, m2


@dataclass(frozen=True)
class Frames:
    """The ticks a video shows: every `step`-th row from 0, at `fps` = rate / step."""

    ticks: np.ndarray
    step: int
    fps: float

    def describe(self, clip: Clip) -> str:
        """One line saying how the log became frames."""
        return (f"{clip.rate_hz:g} Hz log, 1 tick in {self.step} drawn: {len(self.ticks)} frames "
                f"at {self.fps:.4g} fps, real time")


def choose_frames(clip: Clip, seconds: float | None = None) -> Frames:
    """The frames of `clip` (its first `seconds` only, if given)."""
    step = max(1, round(clip.rate_hz / TARGET_FPS))
    n = len(clip.t_s)
    if seconds is not None:
        n = min(n, max(1, int(round(seconds * clip.rate_hz))))
    return Frames(ticks=np.arange(0, n, step), step=step, fps=clip.rate_hz / step)


def load_clip(session: Session, attempt: str) -> Clip:
    """The run `attempt` names in `session` (`best`, `babble` or a number); a session with
    no runs, or a run it does not hold, is a DataError naming what there is."""
    events = session.events()
    if not recorded_runs(events):
        raise DataError(f"{session.root} has recorded no runs: nothing to animate")
    run_id, label, scene = _pick(session, events, attempt)
    columns, summary = session.load_run(run_id)
    t = np.asarray(columns["t_start_s"], dtype=np.float64)
    if len(t) < 2:
        raise DataError(f"run {run_id} has {len(t)} rows: too short to animate")
    timing = summary.get("timing") or {}
    rate = float(timing.get("target_rate_hz") or 1.0 / float(np.median(np.diff(t))))
    return Clip(session=session.name, run_id=run_id, label=label, scene=scene,
                rig=str(session.meta.get("hello", {}).get("rig", "unknown")), rate_hz=rate, t_s=t,
                hip_deg=np.asarray(columns["hip_deg"], dtype=np.float64),
                knee_deg=np.asarray(columns["knee_deg"], dtype=np.float64),
                belt_mm=np.asarray(columns["treadmill_mm"], dtype=np.float64),
                activations=np.stack([np.asarray(columns[c], dtype=np.float64) for c in APPLIED], 1))


def _pick(session: Session, events: list[dict[str, Any]], attempt: str) -> tuple[str, str, str]:
    """(run_id, label, scene) of the run `attempt` names."""
    config = session.meta["config"]
    offered = "scene" in (session.meta.get("hello") or {}).get("features", {})

    def scene(recorded: Any, default: str) -> str:
        # the scene option as sent; a rig without scenes is a real treadmill, the leg over its belt
        if not offered:
            return "treadmill"
        return recorded if recorded in HIP_HEIGHT_M else default

    babble = next((e for e in events if e["kind"] == "babble_run"), None)
    if attempt == "babble":
        if babble is None:
            raise DataError(f"{session.root} has no babble run")
        return str(babble["run_id"]), "babble", scene(config.get("babble_scene"), "air")
    air = session.kind not in ("treadmill", "babble")
    if air:
        runs = [e for e in events if e["kind"] == "air_run"]
        if attempt == "best":
            raise DataError(f"{session.root} is a {session.kind} session, which has no best attempt: "
                            f"give --attempt N (one of its {len(runs)} runs) or babble")
        number = _number(attempt)
        match = next((e for e in runs if e["step"] == number), None)
        if match is None:
            raise DataError(f"--attempt {attempt}: {session.root} has runs 1 to {len(runs)}"
                            if runs else f"--attempt {attempt}: {session.root} has no air runs")
        return str(match["run_id"]), f"run {number}", scene(config.get("scene"), "air")
    attempts = [e for e in events if e["kind"] == "attempt"]
    if not attempts:
        raise DataError(f"{session.root} has no attempts yet: give --attempt babble")
    chosen: dict[str, Any] | None
    if attempt == "best":  # as the search recorded it (older sessions: the highest reward)
        recorded = SearchState.from_dict(attempts[-1]["search"]).best_attempt
        chosen = (next((e for e in attempts if e["attempt"] == recorded), None) if recorded is not None
                  else max(attempts, key=lambda e: float(e["reward_mm"])))
    else:
        chosen = next((e for e in attempts if e["attempt"] == _number(attempt)), None)
    if chosen is None:
        raise DataError(f"--attempt {attempt}: {session.root} has attempts 1 to {len(attempts)}")
    label = f"attempt {chosen['attempt']}" + (" (best)" if attempt == "best" else "")
    return (str(chosen["run_id"]), f"{label}, {float(chosen['reward_mm']):.1f} mm",
            scene(config.get("scene"), "treadmill"))


def _number(attempt: str) -> int:
    try:
        number = int(attempt)
    except ValueError:
        raise DataError(f"--attempt: {attempt!r} is not best, babble or a number") from None
    if number < 1:
        raise DataError(f"--attempt: {number} is not a run (they count from 1)")
    return number

