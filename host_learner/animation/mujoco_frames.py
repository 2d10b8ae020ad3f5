"""The leg rendered by the simulated rig's MuJoCo model, posed at each frame's logged angles.

The host never imports the simulated rig (docs/design.md §1): the rendering runs as a
process of its own, `python -m sim_bridge.replay_render`, which reads the poses from a
file and writes each image to its stdout as raw RGB bytes. Its MuJoCo renders off screen
through EGL (or whatever MUJOCO_GL names); a machine without it gets one line saying what
to install.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from host_learner.animation.clip import Clip, Frames
from host_learner.animation.drawing import LEG_HEIGHT_PX, LEG_WIDTH_PX
from host_learner.errors import LearnerError

RENDER_MODULE = "sim_bridge.replay_render"
DEFAULT_GL = "egl"  #: MUJOCO_GL when the environment sets none


class RendererUnavailable(LearnerError):
    """The MuJoCo rendering process could not start or render (no MuJoCo, no GL backend)."""


def check_renderable(clip: Clip) -> None:
    """Refuse a clip the model cannot replay: one recorded on a rig other than the simulated."""
    if clip.rig != "sim":
        raise LearnerError(f"--render mujoco replays a simulated session into its model; "
                           f"{clip.session} was recorded on the {clip.rig!r} rig (draw it without "
                           "--render mujoco)")


def rendered_frames(clip: Clip, frames: Frames) -> Iterator[np.ndarray]:
    """One (LEG_HEIGHT_PX, LEG_WIDTH_PX, 3) uint8 image per frame, from the rendering process;
    RendererUnavailable if it fails (its last line of stderr says why)."""
    ticks = frames.ticks
    size = LEG_HEIGHT_PX * LEG_WIDTH_PX * 3
    with tempfile.TemporaryDirectory(prefix="g2p-render-") as tmp:
        poses = Path(tmp) / "poses.npz"
        np.savez(poses, hip_deg=clip.hip_deg[ticks], knee_deg=clip.knee_deg[ticks],
                 belt_mm=clip.belt_mm[ticks], scene=clip.scene, width=LEG_WIDTH_PX,
                 height=LEG_HEIGHT_PX)
        errors = Path(tmp) / "stderr"
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", DEFAULT_GL)}
        with errors.open("wb") as err:
            proc = subprocess.Popen([sys.executable, "-m", RENDER_MODULE, str(poses)],
                                    stdout=subprocess.PIPE, stderr=err, env=env)
        assert proc.stdout is not None
        try:
            for _ in ticks:
                raw = proc.stdout.read(size)
                if len(raw) < size:
                    break
                yield np.frombuffer(raw, np.uint8).reshape(LEG_HEIGHT_PX, LEG_WIDTH_PX, 3)
            else:
                if proc.wait() == 0:
                    return
            status = proc.wait()
            # its own line, `error: …` (what MuJoCo prints at exit may follow it), else its last
            lines = errors.read_text(errors="replace").strip().splitlines()
            said = [line.removeprefix("error: ") for line in lines if line.startswith("error: ")]
            why = (said or lines or [f"exit status {status}"])[-1]
            raise RendererUnavailable(f"--render mujoco: {why}")
        finally:
            proc.stdout.close()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
