"""One call from a clip to its video file: the frames drawn (with the leg rendered by
MuJoCo if asked) and written."""

from __future__ import annotations

from pathlib import Path

from host_learner.animation.clip import Clip, Frames
from host_learner.animation.drawing import Animation
from host_learner.animation.video import write_video

RENDERS = ("matplotlib", "mujoco")  #: how the leg is drawn: from its angles, or by the model


def write_animation(clip: Clip, frames: Frames, path: Path, render: str = "matplotlib") -> int:
    """Write the video of `clip`'s `frames` to `path` (.mp4 or .gif); returns the frame count."""
    if render == "mujoco":
        from host_learner.animation.mujoco_frames import check_renderable, rendered_frames

        check_renderable(clip)
        animation = Animation(clip, frames, rendered=True)
        return write_video(path, animation.frames_of(rendered_frames(clip, frames)), frames.fps)
    return write_video(path, Animation(clip, frames).frames_of(), frames.fps)
