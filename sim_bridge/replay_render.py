"""Render logged poses of the leg with the MuJoCo model, off screen (`g2p animate --render mujoco`).

    python -m sim_bridge.replay_render POSES.npz

POSES.npz holds `hip_deg`, `knee_deg` (degrees) and `belt_mm` (mm, backward positive), one
value per frame, the `scene` and the image's `width` and `height` in pixels. The model is
the simulated rig's with its default parameters, posed at each frame's angles (the
passive ankle at its rest angle, the belt at its travel; no physics is stepped); each
image goes to stdout as height × width × 3 bytes of RGB, seen from the side the paper's
figures are drawn from (backward to the left). MuJoCo opens its GL context as MUJOCO_GL
says (the host sets egl when it is unset). A failure is one line on stderr, `error: …`,
and exit status 1.

The host starts this as a process (host_learner/animation/mujoco_frames.py): it never
imports the simulated rig itself (docs/design.md §1).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.params import SimParams

#: where the camera looks from: the side (azimuth −90°: +x, backward, to the left), level
CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG = -90.0, -5.0
#: the vertical field of view the picture is fitted to (MuJoCo's default fovy is 45°)
VISIBLE_PER_DISTANCE = 2 * math.tan(math.radians(45.0 / 2))
COLOURS = {"thigh": (0.85, 0.45, 0.15, 1.0), "shank": (0.85, 0.45, 0.15, 1.0),
           "foot": (0.2, 0.2, 0.2, 1.0), "belt": (0.35, 0.35, 0.4, 1.0),
           "carriage": (0.6, 0.6, 0.6, 1.0)}
GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"


class RenderError(Exception):
    """A reason the poses cannot be rendered, in one line."""


def render(poses: dict[str, Any], out: Any) -> int:
    """Write one RGB image per pose to the binary stream `out`; returns the images written."""
    try:
        import mujoco

        from sim_bridge.model import build_model, hip_height_in
    except Exception as exc:  # an unknown MUJOCO_GL is refused at import
        raise RenderError(f"MuJoCo cannot be loaded here: {exc}") from None
    params = SimParams()
    scene = str(poses["scene"])
    width, height = int(poses["width"]), int(poses["height"])
    model = build_model(params, scene)
    for name, rgba in COLOURS.items():
        model.geom_rgba[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)] = rgba
    model.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    model.vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
    model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    data = mujoco.MjData(model)
    address = {name: int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])
               for name in ("hip", "knee", "ankle", "belt")}
    hip_z = hip_height_in(params, scene)
    camera = mujoco.MjvCamera()
    camera.azimuth, camera.elevation = CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG
    camera.lookat[:] = (0.0, 0.0, (hip_z + 0.05) / 2)
    camera.distance = (hip_z + 0.15) / VISIBLE_PER_DISTANCE
    gl = os.environ.get("MUJOCO_GL", "(unset)")
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:
        raise RenderError(f"no off-screen OpenGL for MuJoCo with MUJOCO_GL={gl} "
                          f"({type(exc).__name__}: {exc}); on Debian: apt-get install {GL_PACKAGES} "
                          "(deploy/system-packages.sh)") from None
    count = 0
    try:
        for hip, knee, belt in zip(poses["hip_deg"], poses["knee_deg"], poses["belt_mm"], strict=True):
            data.qpos[address["hip"]] = math.radians(float(hip))
            data.qpos[address["knee"]] = math.radians(float(knee))
            data.qpos[address["ankle"]] = math.radians(params.ankle_rest_deg)
            data.qpos[address["belt"]] = float(belt) / 1000.0
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera=camera)
            out.write(np.ascontiguousarray(renderer.render()).tobytes())
            count += 1
        out.flush()
    finally:
        renderer.close()
    return count


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    if len(words) != 1:
        print("usage: python -m sim_bridge.replay_render POSES.npz", file=sys.stderr)
        return 2
    try:
        with np.load(Path(words[0])) as loaded:
            poses = {key: loaded[key] for key in loaded.files}
        render(poses, sys.stdout.buffer)
    except BrokenPipeError:  # the host stopped reading: it has what it wanted
        return 0
    except (RenderError, OSError, KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
