"""Writing frames as a video file: mp4 (H.264 by the ffmpeg of imageio-ffmpeg) or gif
(Pillow). The file appears whole or not at all: frames go to a hidden file beside it,
renamed into place once the last is written, removed if anything fails."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from host_learner.errors import DataError

SUFFIXES = (".mp4", ".gif")


def check_out(path: Path, force: bool) -> Path:
    """`path` if a video can be written there: an .mp4 or .gif name, not a folder, not a file
    that exists unless `force`, in a folder that exists and takes files (a DataError naming
    the problem otherwise). Nothing is written."""
    if path.is_dir():
        raise DataError(f"--out: {path} is a folder; give the file to write")
    if path.suffix.lower() not in SUFFIXES:
        raise DataError(f"--out: {path} must end in .mp4 or .gif")
    if path.exists() and not force:
        raise DataError(f"--out: {path} exists (give --force to replace it)")
    folder = path.parent
    if not folder.is_dir():
        raise DataError(f"--out: the folder {folder} does not exist")
    try:  # what the writer will do (os.access would say yes to root on a read-only folder)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        raise DataError(f"--out: the folder {folder} is not writable") from None
    return path


def write_video(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write `frames` ((H, W, 3) uint8 RGB, all the same size) to `path` at `fps` frames per
    second, as its suffix says; returns the number of frames written."""
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        if path.suffix.lower() == ".gif":
            count = _write_gif(partial, frames, fps)
        else:
            count = _write_mp4(partial, frames, fps)
        if count == 0:
            raise DataError(f"{path}: no frames to write")
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return count


def _write_mp4(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    import imageio_ffmpeg

    writer = None
    count = 0
    try:
        for frame in frames:
            if writer is None:
                height, width = frame.shape[:2]
                writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps,
                                                     codec="libx264", pix_fmt_out="yuv420p",
                                                     quality=6, ffmpeg_log_level="error")
                writer.send(None)
            writer.send(np.ascontiguousarray(frame))
            count += 1
    finally:
        if writer is not None:
            writer.close()
    return count


def _write_gif(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """A gif's delays are whole centiseconds: each frame's is rounded so that the frames'
    start times stay within 5 ms of real time."""
    from PIL import Image

    images = [Image.fromarray(frame).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
              for frame in frames]
    if not images:
        return 0
    starts_cs = np.round(np.arange(len(images) + 1) * 100.0 / fps)
    durations_ms = [int(d) * 10 for d in np.diff(starts_cs)]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=durations_ms, loop=0, optimize=False)
    return len(images)

