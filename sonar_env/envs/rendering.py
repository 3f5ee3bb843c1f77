"""Rendering of SonarMapping-v1: a top view with a metre scale, a legend, the step and reward."""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap
from sonar_env.scene import Scene


class RenderedActiveEnv(Protocol):
    """What the renderer reads of a v1 env (an ``ActiveMappingEnv`` has it all)."""

    map: OccupancyMap
    scene: Scene
    shadowed_at_start: NDArray[np.bool_]
    pose: Pose
    true_pose: Pose
    roi: RoiGrid
    bounds: tuple[float, float, float, float]

    @property
    def steps(self) -> int:
        """Steps taken in the episode."""
        ...

    @property
    def last_reward(self) -> float:
        """The last step's reward."""
        ...


def draw_axes(
    ax: Any,
    env: RenderedActiveEnv,
    title: str | None = None,
    view: tuple[float, float, float, float] | None = None,
) -> None:
    """Draw the env's state on matplotlib axes: map, truth, bar, field of view, scale, legend.

    Args:
        ax: The axes.
        env: The env (its map, scene, poses, field of view).
        title: The axes' title; by default the step, the last reward and the pose.
        view: (x0, y0, x1, y1) of the world to show; by default the floor the bar may
            stand on.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon

    world = env.map.world
    x0, y0 = world.origin
    extent = (x0, x0 + world.width, y0, y0 + world.height)
    ax.imshow(env.map.probability, origin="lower", extent=extent, cmap="gray_r", vmin=0, vmax=1)
    for w in env.scene.walls:
        ax.plot([w.start[0], w.end[0]], [w.start[1], w.end[1]], color="0.25", lw=2)
    sh = env.shadowed_at_start.tolist()
    for i, c in enumerate(env.scene.cylinders):
        shadowed = i < len(sh) and sh[i]
        ax.add_patch(
            Circle((c.x, c.y), c.radius, fill=False, lw=1.5, ec="orange" if shadowed else "red")
        )
    occ = env.map.occupied_points()
    if len(occ):
        ax.plot(occ[:, 0], occ[:, 1], "s", ms=3, color="tab:blue", alpha=0.8)
    p = env.pose
    roi = env.roi
    (r0, c0), (r1, c1) = _roi_extent(roi)
    corners = np.array([[r0, c0], [r1, c0], [r1, c1], [r0, c1]])
    ax.add_patch(
        Polygon(p.to_world(corners), closed=True, fill=False, ls="--", ec="tab:green", lw=1)
    )
    ax.plot([p.x], [p.y], "o", color="tab:green", ms=6)
    ax.arrow(
        p.x,
        p.y,
        0.12 * math.cos(p.heading),
        0.12 * math.sin(p.heading),
        color="tab:green",
        width=0.008,
    )
    t = env.true_pose
    if (t.x, t.y) != (p.x, p.y):
        ax.plot([t.x], [t.y], "x", color="tab:purple", ms=6)
    # The floor the bar may stand on (a room is smaller than its world grid), with a margin.
    x0b, y0b, x1b, y1b = view if view is not None else env.bounds
    # A one-metre scale bar in the lower left.
    sx, sy = max(x0, x0b - 0.1) + 0.1, max(y0, y0b - 0.1) + 0.08
    ax.plot([sx, sx + 1.0], [sy, sy], color="k", lw=3)
    ax.text(sx + 0.5, sy + 0.04, "1 m", ha="center", fontsize=8)
    ax.set_xlim(max(extent[0], x0b - 0.1), min(extent[1], x1b + 0.1))
    ax.set_ylim(max(extent[2], y0b - 0.1), min(extent[3], y1b + 0.1))
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(
        title
        or f"step {env.steps}  reward {env.last_reward:+.2f}  pose ({p.x:.2f}, {p.y:.2f}, "
        f"{math.degrees(p.heading):.0f}\N{DEGREE SIGN})",
        fontsize=8,
    )
    handles = [
        Line2D([], [], marker="o", ls="", mfc="none", mec="red", label="pole"),
        Line2D([], [], marker="o", ls="", mfc="none", mec="orange", label="shadowed at start"),
        Line2D([], [], marker="s", ls="", color="tab:blue", label="occupied cell"),
        Line2D([], [], ls="--", color="tab:green", label="field of view"),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=6, framealpha=0.8)


def _roi_extent(roi: RoiGrid) -> tuple[tuple[float, float], tuple[float, float]]:
    c = roi.centers
    h = roi.pitch / 2
    return (float(c[:, 0].min() - h), float(c[:, 1].min() - h)), (
        float(c[:, 0].max() + h),
        float(c[:, 1].max() + h),
    )


class ActiveMapRenderer:
    """Draws frames of the v1 env with matplotlib's Agg canvas; opens a window for "human"."""

    def __init__(self, mode: str, fps: int) -> None:
        self.mode, self.fps = mode, fps
        self._window: Any = None

    def frame(self, env: RenderedActiveEnv) -> NDArray[np.uint8]:
        """The top view as uint8 (H, W, 3)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(5, 5), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.02, 0.02, 0.96, 0.92))
        draw_axes(ax, env)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def draw(self, env: RenderedActiveEnv) -> NDArray[np.uint8] | None:
        """Return the frame (rgb_array) or show it (human)."""
        frame = self.frame(env)
        if self.mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt

        if self._window is None:
            plt.ion()
            fig, ax = plt.subplots()
            self._window = (fig, ax.imshow(frame))
            ax.axis("off")
        else:
            self._window[1].set_data(frame)
        self._window[0].canvas.draw_idle()
        plt.pause(1.0 / self.fps)
        return None

    def close(self) -> None:
        """Close the window, if one is open."""
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
