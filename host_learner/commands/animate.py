"""`g2p animate SESSION`: a video of one recorded run, the leg drawn from its logged angles.

    g2p animate sessions/run-A                      the best attempt, ./RUN_ID.mp4
    g2p animate sessions/run-A --attempt 3 --out a3.gif
    g2p animate sessions/run-A --attempt babble --seconds 10 --render mujoco

The leg (segment lengths of the rig's model) moves as the log says, with the belt travel
and the three applied activations under it. Logs are at the rig's rate (78 Hz): one tick
in three is drawn, 26 frames per second, so the video plays in real time. `--render
mujoco` shows the simulated rig's MuJoCo model posed at the logged angles instead (a
simulated session only; needs the sim extra and an off-screen OpenGL, EGL by default).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from protocol.cli_args import positive_float


def register(subparsers: Any) -> None:
    """Add the `animate` subcommand to an argparse subparsers object."""
    from host_learner.animation.animate import RENDERS

    parser = subparsers.add_parser("animate", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("session", type=Path, help="a session folder")
    parser.add_argument("--attempt", default="best",
                        help="best (the default), babble, or a number: the treadmill's attempt N, "
                             "an air session's run N")
    parser.add_argument("--out", type=Path,
                        help="the video to write, .mp4 or .gif (default: ./RUN_ID.mp4)")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument("--render", choices=RENDERS, default="matplotlib",
                        help="draw the leg from its angles (matplotlib, the default) or render the "
                             "simulated rig's model posed at them (mujoco)")
    parser.add_argument("--seconds", type=positive_float,
                        help="only the run's first SECONDS (default: all of it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Check everything, then write the video and say what was written; returns the exit status."""
    from host_learner.animation.animate import write_animation
    from host_learner.animation.clip import choose_frames, load_clip
    from host_learner.animation.drawing import HEIGHT_PX, WIDTH_PX
    from host_learner.animation.video import check_out
    from host_learner.session import Session

    session = Session.open_recorded(args.session)
    clip = load_clip(session, args.attempt)
    frames = choose_frames(clip, args.seconds)
    out = check_out(args.out or Path(f"{clip.run_id}.mp4"), args.force)
    if args.render == "mujoco":
        from host_learner.animation.mujoco_frames import check_renderable

        check_renderable(clip)
    start = time.monotonic()
    count = write_animation(clip, frames, out, args.render)
    wall = time.monotonic() - start
    report = {"path": str(out), "session": str(args.session), "run_id": clip.run_id,
              "label": clip.label, "render": args.render, "frames": count, "fps": frames.fps,
              "step": frames.step, "rate_hz": clip.rate_hz, "width": WIDTH_PX, "height": HEIGHT_PX,
              "bytes": out.stat().st_size, "wall_s": wall}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{clip.label}: {frames.describe(clip)}")
        print(f"wrote {out} ({count} frames, {WIDTH_PX}×{HEIGHT_PX}, {report['bytes'] / 1e3:.0f} kB, "
              f"in {wall:.1f} s)")
    return 0
