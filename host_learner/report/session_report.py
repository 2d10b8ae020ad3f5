"""The report of one treadmill session: reward per attempt, the best attempt's joint angles
and belt travel, and the babbling coverage of the joint space."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from host_learner.report.page import Headline, Rendered
from host_learner.report.plots import new_figure, save
from host_learner.report.stats import best_so_far
from host_learner.report.summary import FIGURES_DIR, attempt_events, treadmill_summary
from host_learner.session import Session
from host_learner.trajectory import JointRange, attempt_kinematics
from host_learner.treadmill_config import TreadmillConfig

#: A babbling sample counts as near a joint limit within this fraction of that joint's range.
NEAR_LIMIT_FRACTION = 0.05
#: The page's animation of the best attempt: a file beside it, its first seconds only (a
#: sweep writes a report for each of its runs).
ANIMATION_NAME = "best_attempt.mp4"
ANIMATION_S = 4.0


def render_treadmill_session(root: Path, summary: dict[str, Any] | None) -> Rendered:
    """Figures and headline numbers of the treadmill session in `root` (summary.json is
    recomputed from the event log, so sessions recorded before it existed report too)."""
    session = Session.open(root)
    summary = treadmill_summary(session)
    config = TreadmillConfig.from_dict(session.meta["config"])
    events = session.events()
    attempts = attempt_events(session)
    figures_dir = root / FIGURES_DIR
    notes: list[str] = []
    partial = summary["status"] != "finished"
    if partial:
        notes.append("Partial: the session has no `finished` event (still running, or stopped "
                     "before the end); this report shows what exists so far.")
    figures = [reward_figure(session.name, attempts, summary, figures_dir / "reward.png", partial)]
    if not attempts:
        notes.append("No attempts yet: no best attempt to show.")
    elif not summary["crossed"]:
        notes.append(f"No attempt reached the {summary['threshold_mm']:g} mm threshold; the best "
                     "attempt shown is below it.")
    videos = [best_attempt_animation(session, root / ANIMATION_NAME)] if attempts else []
    babble_map = next((e for e in events if e["kind"] == "babble_map"), None)
    babble_run = next((e for e in events if e["kind"] == "babble_run"), None)
    coverage = None
    if babble_map is not None and attempts:
        best = attempts[summary["best_attempt"] - 1]
        columns, _ = session.load_run(best["run_id"])
        figures.append(best_attempt_figure(best, columns, config, JointRange.from_dict(
            babble_map["joint_range"]), figures_dir / "best_attempt.png"))
    if babble_run is not None:
        columns, _ = session.load_run(babble_run["run_id"])
        coverage = near_limit_fraction(columns["hip_deg"], columns["knee_deg"])
        figures.append(coverage_figure(columns, config, coverage, figures_dir / "babble_coverage.png"))
    else:
        notes.append("No babbling run yet: no coverage figure.")
    return Rendered(title=f"Treadmill session {session.name}", kind="treadmill", partial=partial,
                    headline=session_headline(summary, coverage), figures=figures, videos=videos,
                    notes=notes,
                    numbers={**summary, "babble_near_limit_fraction": coverage},
                    settings=session.meta["config"])


def best_attempt_animation(session: Session, path: Path) -> Path:
    """The first ANIMATION_S seconds of the best attempt as `g2p animate` draws them, at `path`."""
    from host_learner.animation.animate import write_animation
    from host_learner.animation.clip import choose_frames, load_clip

    clip = load_clip(session, "best")
    write_animation(clip, choose_frames(clip, ANIMATION_S), path)
    return path


def session_headline(summary: dict[str, Any], coverage: float | None) -> list[Headline]:
    """The table at the top of a session's page."""
    replay = summary.get("replay") or {}

    def mm(value: float | None) -> str:
        return "—" if value is None else f"{value:.1f} mm"

    rows = [
        Headline("seed", str(summary["seed"])),
        Headline("status", f"{summary['status']} (search phase: {summary['phase']})"),
        Headline("attempts", f"{summary['attempts']} (exploration cap {summary['max_explore']})"),
        Headline(f"crossed {summary['threshold_mm']:g} mm",
                 f"at attempt {summary['crossed_at']}" if summary["crossed"] else "never"),
        Headline("reward at crossing", mm(summary["reward_at_crossing_mm"])),
        Headline("best reward", f"{mm(summary['best_reward_mm'])} at attempt {summary['best_attempt']}"
                 if summary["best_attempt"] else "—"),
        Headline("exploitation gain", mm(summary["exploit_gain_mm"])),
        Headline("attempts above threshold", str(summary["above_threshold"])),
    ]
    for label, text in (("best_map", "replay: best features, map that earned them"),
                        ("final_map", "replay: best features, final map")):
        if label in replay:
            r = replay[label]
            rows.append(Headline(text, f"{mm(r['reward_mm'])} (map {r['map_version']})"))
    if coverage is not None:
        rows.append(Headline(f"babbling samples within {NEAR_LIMIT_FRACTION:.0%} of a joint limit",
                             f"{coverage:.1%}"))
    rows.append(Headline("session wall time", f"{summary['wall_s']:.0f} s"))
    return rows


def near_limit_fraction(hip_deg: np.ndarray, knee_deg: np.ndarray) -> float:
    """Fraction of babbling samples with either joint within NEAR_LIMIT_FRACTION of that
    joint's range from its minimum or maximum (the babbled extremes)."""
    near = np.zeros(len(hip_deg), dtype=bool)
    for q in (np.asarray(hip_deg), np.asarray(knee_deg)):
        lo, hi = float(q.min()), float(q.max())
        margin = NEAR_LIMIT_FRACTION * (hi - lo)
        near |= (q <= lo + margin) | (q >= hi - margin)
    return float(near.mean()) if len(near) else 0.0


def reward_figure(name: str, attempts: list[dict[str, Any]], summary: dict[str, Any], path: Path,
                  partial: bool) -> Path:
    """Reward per attempt, best so far, the threshold and the explore/exploit phases."""
    from matplotlib.ticker import MaxNLocator

    fig, (ax,) = new_figure(8.0, 4.2)
    threshold = summary["threshold_mm"]
    if attempts:
        k = np.array([a["attempt"] for a in attempts])
        rewards = np.array([a["reward_mm"] for a in attempts])
        explore = np.array([a["phase"] == "explore" for a in attempts])
        if summary["crossed_at"] is not None:
            ax.axvspan(0.5, summary["crossed_at"] + 0.5, color="tab:blue", alpha=0.07)
            ax.axvspan(summary["crossed_at"] + 0.5, k[-1] + 0.5, color="tab:orange", alpha=0.1)
        ax.plot(k[explore], rewards[explore], "o", color="tab:blue", ms=4, label="exploration attempt")
        ax.plot(k[~explore], rewards[~explore], "s", color="tab:orange", ms=4,
                label="exploitation attempt")
        ax.step(k, best_so_far(rewards), where="post", color="black", lw=1.2, label="best so far")
        if summary["crossed_at"] is not None:
            ax.plot([summary["crossed_at"]], [rewards[summary["crossed_at"] - 1]], "^", color="red",
                    ms=9, label=f"first crossing (attempt {summary['crossed_at']})")
        ax.set_xlim(0.5, k[-1] + 0.5)
    else:
        ax.text(0.5, 0.5, "no attempts yet", transform=ax.transAxes, ha="center", va="center")
    ax.axhline(threshold, color="red", ls="--", lw=1, label=f"threshold {threshold:g} mm")
    ax.set_xlabel("attempt")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # attempts are whole numbers
    ax.set_ylabel("reward: belt travel per attempt (mm)")
    ax.set_title(f"{name}: reward per attempt" + (" (partial)" if partial else ""))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save(fig, path)


def best_attempt_figure(best: dict[str, Any], columns: dict[str, np.ndarray], config: TreadmillConfig,
                        joint_range: JointRange, path: Path) -> Path:
    """The best attempt: planned vs measured hip and knee angles, and the belt travel."""
    planned = attempt_kinematics(np.asarray(best["features"]), joint_range, config.rate_hz,
                                 config.cycles, config.cycle)
    t_plan = np.arange(len(planned)) / config.rate_hz
    t = columns["t_start_s"]
    fig, axes = new_figure(9.0, 7.0, rows=3, sharex=True)
    for ax, col, name, label in ((axes[0], 0, "hip_deg", "hip"), (axes[1], 3, "knee_deg", "knee")):
        ax.plot(t_plan, planned[:, col], color="tab:gray", lw=1.2, label="desired")
        ax.plot(t, columns[name], color="tab:blue", lw=0.9, label="measured")
        ax.set_ylabel(f"{label} angle (deg)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[2].plot(t, columns["treadmill_mm"], color="tab:green", lw=1.2, label="belt position")
    axes[2].set_ylabel("belt travel (mm, backward +)")
    axes[2].set_xlabel("time since the attempt's first tick (s)")
    axes[2].grid(alpha=0.3)
    axes[2].legend(loc="upper left", fontsize=8)
    axes[0].set_title(f"best attempt {best['attempt']} ({best['reward_mm']:.1f} mm, map "
                      f"{best['controller_map_version']}): desired vs measured joint angles")
    return save(fig, path)


def coverage_figure(columns: dict[str, np.ndarray], config: TreadmillConfig, near_limit: float,
                    path: Path) -> Path:
    """2-D histogram of the babbling samples in (hip, knee), with the range attempts reach."""
    hip, knee = columns["hip_deg"], columns["knee_deg"]
    from matplotlib.colors import LogNorm

    fig, (ax,) = new_figure(6.6, 6.0)
    counts = ax.hist2d(hip, knee, bins=40, cmap="viridis", cmin=1, norm=LogNorm())
    fig.colorbar(counts[3], ax=ax, label="babbling samples per bin (log scale)")
    joint_range = JointRange.from_angles(hip, knee)
    (c1, c2), (h1, h2) = joint_range.centre_deg, joint_range.half_span_deg
    f1, f2 = config.cycle.range_fraction
    ax.add_patch(_rectangle(c1 - h1 * f1, c2 - h2 * f2, 2 * h1 * f1, 2 * h2 * f2,
                            label=f"reach of a feature of 1 ({f1:g} × hip, {f2:g} × knee range)"))
    for lo, half, setter in ((c1, h1, ax.set_xlim), (c2, h2, ax.set_ylim)):
        setter(lo - 1.1 * half, lo + 1.1 * half)
    ax.set_xlabel("hip angle (deg)")
    ax.set_ylabel("knee angle (deg)")
    ax.set_title(f"babbling coverage: {len(hip)} samples, {near_limit:.1%} within "
                 f"{NEAR_LIMIT_FRACTION:.0%} of a limit")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=8)
    return save(fig, path)


def _rectangle(x: float, y: float, w: float, h: float, label: str) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, fill=False, ec="red", lw=1.2, ls="--", label=label)
