"""Rendering of the mapping env: a top view drawn with numpy (fast, no display needed)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid
from sonar_env.acoustics.rig import Rig
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap, WorldGrid
from sonar_env.scene import Scene


class RenderedEnv(Protocol):
    """What the renderer reads of an env (a :class:`SonarMappingEnv` has it all).

    A protocol rather than the env class, so that the env can import its renderer without
    the renderer importing the env back.
    """

    map: OccupancyMap
    scene: Scene
    shadowed_at_start: NDArray[np.bool_]
    pose: Pose
    rig: Rig


#: Pixels per world cell.
SCALE = 12
BACKGROUND = np.array([30, 30, 38], dtype=np.float64)
FREE = np.array([235, 235, 228], dtype=np.float64)
OCCUPIED = np.array([20, 90, 200], dtype=np.float64)
OBSTACLE = (200, 40, 40)
SHADOWED = (255, 170, 0)
BAR = (20, 160, 60)
BEAM = (120, 200, 140)


class MapRenderer:
    """Draws frames of the mapping env (a :class:`RenderedEnv`); opens a window for "human"."""

    def __init__(self, world: WorldGrid, roi: RoiGrid, mode: str, fps: int) -> None:
        self.world, self.roi, self.mode, self.fps = world, roi, mode, fps
        self._figure: Any = None
        self._image: Any = None

    def draw(self, env: RenderedEnv) -> NDArray[np.uint8] | None:
        """Return the frame (rgb_array) or show it (human)."""
        frame = self.frame(env)
        if self.mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def frame(self, env: RenderedEnv) -> NDArray[np.uint8]:
        """The top view as uint8 (H, W, 3): map colours, obstacles, the bar and its ROI."""
        p = env.map.probability
        seen = env.map.views > 0
        # Unknown cells stay dark; observed cells shade from free (light) to occupied (blue).
        rgb = np.where(seen[..., None], FREE + (OCCUPIED - FREE) * p[..., None], BACKGROUND)
        img = np.repeat(np.repeat(rgb[::-1], SCALE, axis=0), SCALE, axis=1).astype(np.uint8)
        img = np.ascontiguousarray(img)
        self._roi_outline(img, env)
        for i, c in enumerate(env.scene.cylinders):
            shadowed = i < len(env.shadowed_at_start) and bool(env.shadowed_at_start[i])
            self._disc(img, (c.x, c.y), c.radius, OBSTACLE)
            if shadowed:
                self._ring(img, (c.x, c.y), c.radius + 0.008, SHADOWED)
        self._bar(img, env)
        return img

    def close(self) -> None:
        """Close the window."""
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None

    # -------------------------------------------------------------- drawing primitives
    def _px(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """World (..., 2) to pixel (col, row) coordinates."""
        xy = np.asarray(xy, dtype=float)
        x0, y0 = self.world.origin
        k = SCALE / self.world.resolution
        h = self.world.shape[0] * SCALE
        return np.stack([(xy[..., 0] - x0) * k, h - (xy[..., 1] - y0) * k], axis=-1)

    def _disc(
        self, img: NDArray[np.uint8], xy: tuple[float, float], r: float, color: tuple[int, int, int]
    ) -> None:
        cx, cy = self._px(np.array(xy))
        rp = max(r * SCALE / self.world.resolution, 2.0)
        self._mask(
            img, lambda xx, yy: (xx - cx) ** 2 + (yy - cy) ** 2 <= rp**2, (cx, cy), rp + 1, color
        )

    def _ring(
        self, img: NDArray[np.uint8], xy: tuple[float, float], r: float, color: tuple[int, int, int]
    ) -> None:
        cx, cy = self._px(np.array(xy))
        rp = r * SCALE / self.world.resolution
        self._mask(
            img,
            lambda xx, yy: np.abs(np.hypot(xx - cx, yy - cy) - rp) <= 1.5,
            (cx, cy),
            rp + 2,
            color,
        )

    @staticmethod
    def _mask(
        img: NDArray[np.uint8],
        inside: Any,
        c: tuple[float, float],
        half: float,
        color: tuple[int, int, int],
    ) -> None:
        h, w = img.shape[:2]
        r0, r1 = max(int(c[1] - half), 0), min(int(c[1] + half) + 2, h)
        c0, c1 = max(int(c[0] - half), 0), min(int(c[0] + half) + 2, w)
        if r0 >= r1 or c0 >= c1:
            return
        yy, xx = np.mgrid[r0:r1, c0:c1]
        img[r0:r1, c0:c1][inside(xx + 0.5, yy + 0.5)] = color

    def _line(
        self,
        img: NDArray[np.uint8],
        a: NDArray[np.float64],
        b: NDArray[np.float64],
        color: tuple[int, int, int],
        width: int = 1,
    ) -> None:
        pa, pb = self._px(a), self._px(b)
        n = int(np.ceil(np.hypot(*(pb - pa)))) + 1
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = np.rint(pa + t * (pb - pa)).astype(int)
        h, w = img.shape[:2]
        for dx in range(-(width // 2), width // 2 + 1):
            for dy in range(-(width // 2), width // 2 + 1):
                c, r = pts[:, 0] + dx, pts[:, 1] + dy
                ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
                img[r[ok], c[ok]] = color

    def _roi_outline(self, img: NDArray[np.uint8], env: RenderedEnv) -> None:
        g = self.roi
        hx, hy = g.rows * g.pitch / 2, g.cols * g.pitch / 2
        cx, cy = g.center
        corners = env.pose.to_world(
            np.array(
                [[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy]]
            )
        )
        for i in range(4):
            self._line(img, corners[i], corners[(i + 1) % 4], BEAM)
        # Beam edges from the bar to the ROI's near corners.
        for k in (0, 3):
            self._line(img, np.array([env.pose.x, env.pose.y]), corners[k], BEAM)

    def _bar(self, img: NDArray[np.uint8], env: RenderedEnv) -> None:
        pos = env.rig.position_array
        ends = env.pose.to_world(np.array([[0.0, pos[:, 1].min()], [0.0, pos[:, 1].max()]]))
        self._line(img, ends[0], ends[1], BAR, width=3)
        tip = env.pose.to_world(np.array([0.06, 0.0]))
        self._line(img, np.array([env.pose.x, env.pose.y]), tip, BAR, width=3)
        for p in env.pose.to_world(pos):
            self._disc(img, (float(p[0]), float(p[1])), 0.006, (255, 255, 255))

    def _show(self, frame: NDArray[np.uint8]) -> None:
        import matplotlib.pyplot as plt

        if self._figure is None:
            plt.ion()
            self._figure, ax = plt.subplots(figsize=(6, 6 * frame.shape[0] / frame.shape[1]))
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(1.0 / self.fps)
