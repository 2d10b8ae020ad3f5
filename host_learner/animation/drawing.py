"""The frames of an animation, drawn with matplotlib (Agg, off screen).

Each frame is the leg at one tick above two panels over the whole run: the belt travel
and the three applied activations, with a cursor at the tick. The leg is drawn from the
logged angles (`leg.joint_points`), or is an image rendered by the simulated rig's model
(`mujoco_frames`) put in its place.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from host_learner.animation.clip import Clip, Frames
from host_learner.animation.leg import HIP_HEIGHT_M, SHANK_M, THIGH_M, joint_points
from protocol.columns import MOTORS

WIDTH_PX, HEIGHT_PX = 640, 720  #: the video's size (multiples of 16, as H.264 wants)
DPI = 100
#: the part of the frame the leg takes, px (what a rendered image is drawn into)
LEG_WIDTH_PX, LEG_HEIGHT_PX = 640, 400
TRAIL_S = 1.0  #: the ankle's path is drawn over this much of the past, s
BELT_MARK_M = 0.05  #: spacing of the marks that show the belt moving, m
MOTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green")


class Animation:
    """The figure of one clip, redrawn for each frame."""

    def __init__(self, clip: Clip, frames: Frames, *, rendered: bool = False) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.clip, self.frames, self.rendered = clip, frames, rendered
        self.fig = Figure(figsize=(WIDTH_PX / DPI, HEIGHT_PX / DPI), dpi=DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        top = 1 - LEG_HEIGHT_PX / HEIGHT_PX
        self.leg_ax = self.fig.add_axes((0.0, top, 1.0, 1 - top))
        belt_ax = self.fig.add_axes((0.12, 0.265, 0.84, 0.15))
        act_ax = self.fig.add_axes((0.12, 0.07, 0.84, 0.15), sharex=belt_ax)
        self.knee, self.ankle = joint_points(clip.hip_deg, clip.knee_deg)
        self._panels(belt_ax, act_ax)
        self.image: Any = None
        if rendered:
            self.leg_ax.set_axis_off()
            self.image = self.leg_ax.imshow(np.zeros((LEG_HEIGHT_PX, LEG_WIDTH_PX, 3), np.uint8),
                                            extent=(0, 1, 0, 1), aspect="auto", animated=True)
        else:
            self._leg()
        ink = "white" if rendered else "black"
        title = self.leg_ax.text(0.5, 0.97, f"{clip.session}: {clip.label}",
                                 transform=self.leg_ax.transAxes, ha="center", va="top", fontsize=10,
                                 color=ink, animated=True)
        self.caption = self.leg_ax.text(0.02, 0.91, "", transform=self.leg_ax.transAxes, ha="left",
                                        va="top", fontsize=9, family="monospace", color=ink,
                                        animated=True)
        # in drawing order: a rendered image first, the words over it
        self.moving = [*([self.image] if rendered else [self.marks, self.trail, self.bone]),
                       title, self.caption, *self.cursors, self.belt_dot]
        self.canvas.draw()  # everything that stays put, once; each frame draws only `moving`
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def _leg(self) -> None:
        ax, clip = self.leg_ax, self.clip
        hip_h = HIP_HEIGHT_M[clip.scene]
        # limits of the box's own aspect ratio, so that a metre is as long across as up
        y_span = hip_h + 0.2
        x_span = max(2.3 * (THIGH_M + SHANK_M), y_span * LEG_WIDTH_PX / LEG_HEIGHT_PX)
        y_span = x_span * LEG_HEIGHT_PX / LEG_WIDTH_PX
        ax.set_xlim(-x_span / 2, x_span / 2)
        ax.set_ylim(0.15 - y_span, 0.15)
        ax.text(0.0, -hip_h + 0.01, "← backward (the belt's propulsion)      m      forward →",
                ha="center", va="bottom", fontsize=8)
        ax.tick_params(labelsize=7, direction="in", labelleft=False)
        ax.add_patch(_rectangle(-0.05, 0.0, 0.1, 0.03, "0.6"))
        ax.fill_between([-2.0, 2.0], -hip_h - 0.02, -hip_h, color="0.35", lw=0)
        self.marks = ax.vlines(np.zeros(1), -hip_h - 0.02, -hip_h, color="white", lw=1.5,
                               animated=True)
        (self.trail,) = ax.plot([], [], color="tab:red", lw=0.8, alpha=0.6, animated=True)
        (self.bone,) = ax.plot([], [], "-o", color="0.15", lw=5, ms=7, mfc="white", mew=1.5,
                               solid_capstyle="round", animated=True)

    def _panels(self, belt_ax: Any, act_ax: Any) -> None:
        clip = self.clip
        belt_ax.plot(clip.t_s, clip.belt_mm, color="tab:green", lw=1.2)
        belt_ax.set_ylabel("belt (mm)", fontsize=8)
        for m, colour in enumerate(MOTOR_COLOURS):
            act_ax.plot(clip.t_s, clip.activations[:, m], color=colour, lw=0.9, label=MOTORS[m])
        act_ax.set_ylim(0.0, 1.05)
        act_ax.set_ylabel("activation", fontsize=8)
        act_ax.set_xlabel("time since the run's first tick (s)", fontsize=8)
        act_ax.legend(loc="upper right", fontsize=7, ncol=3, framealpha=0.8)
        belt_ax.set_xlim(clip.t_s[0], clip.t_s[-1])
        for ax in (belt_ax, act_ax):
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        belt_ax.tick_params(labelbottom=False)
        self.cursors = [ax.axvline(clip.t_s[0], color="black", lw=1, animated=True)
                        for ax in (belt_ax, act_ax)]
        (self.belt_dot,) = belt_ax.plot([], [], "o", color="tab:green", ms=5, animated=True)

    def draw(self, tick: int, image: np.ndarray | None = None) -> np.ndarray:
        """The frame of row `tick`, (HEIGHT_PX, WIDTH_PX, 3) uint8 RGB; `image` is the rendered
        leg (LEG_HEIGHT_PX, LEG_WIDTH_PX, 3) when the animation is `rendered`."""
        clip = self.clip
        t = float(clip.t_s[tick])
        if self.rendered:
            self.image.set_data(image)
        else:
            knee, ankle = self.knee[tick], self.ankle[tick]
            self.bone.set_data([0.0, knee[0], ankle[0]], [0.0, knee[1], ankle[1]])
            first = int(np.searchsorted(clip.t_s, t - TRAIL_S))
            self.trail.set_data(self.ankle[first:tick + 1, 0], self.ankle[first:tick + 1, 1])
            # the belt runs backward (to the left) by its logged travel
            shift = -(clip.belt_mm[tick] / 1000.0) % BELT_MARK_M
            xs = np.arange(-0.6, 0.6, BELT_MARK_M) + shift
            hip_h = HIP_HEIGHT_M[clip.scene]
            self.marks.set_segments([np.array([[x, -hip_h - 0.02], [x, -hip_h]]) for x in xs])
        for cursor in self.cursors:
            cursor.set_xdata([t, t])
        self.belt_dot.set_data([t], [clip.belt_mm[tick]])
        self.caption.set_text(f"t {t:6.2f} s  hip {clip.hip_deg[tick]:6.1f}°  knee "
                              f"{clip.knee_deg[tick]:6.1f}°  belt {clip.belt_mm[tick]:6.1f} mm")
        self.canvas.restore_region(self.background)
        for artist in self.moving:
            self.fig.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def frames_of(self, images: Iterable[np.ndarray] | None = None) -> Iterator[np.ndarray]:
        """Every frame in order; `images` gives the rendered leg of each, if rendered."""
        if images is None:
            for tick in self.frames.ticks:
                yield self.draw(int(tick))
        else:
            for tick, image in zip(self.frames.ticks, images, strict=True):
                yield self.draw(int(tick), image)


def _rectangle(x: float, y: float, w: float, h: float, colour: str) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, color=colour)
