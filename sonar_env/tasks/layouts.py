"""Seeded episode layouts of SonarMapping-v1: poles, walls and boxes around a random start pose.

Nothing ties the obstacles to the start pose's geometry but what the task says: the first
cluster lies at a random range and bearing, the others anywhere (or, with
``LayoutConfig.sector_clusters="all"``, in the same sector, and the clutter in its own
``clutter_range``), and the start pose itself
is uniform over the free floor with a uniform heading. Every layout holds at least one pole
shadowed from the start pose (planted on the line of sight, then checked by the simulator's
occlusion labeller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sonar_env.geometry import Pose
from sonar_env.scenarios import ShadowLabeller
from sonar_env.scene import Scene, Wall
from sonar_env.tasks.config import CLEARANCE, LayoutConfig

#: A rectangle (x0, y0, x1, y1), metres.
Rect = tuple[float, float, float, float]

__all__ = ["CLEARANCE", "Layout", "LayoutGenerator", "Rect", "box_walls", "rect_distance"]


@dataclass(frozen=True)
class Layout:
    """One episode's world.

    Attributes:
        scene: Poles and walls (a box is four walls).
        start: The bar's start pose.
        shadowed: Per pole, shadowed from ``start``.
        bounds: The floor the bar may stand on (the arena, or the room inside it).
        boxes: Box footprints the bar may not enter.
    """

    scene: Scene
    start: Pose
    shadowed: NDArray[np.bool_]
    bounds: Rect
    boxes: tuple[Rect, ...] = ()


def box_walls(box: Rect) -> list[Wall]:
    """The four walls of an axis-aligned box footprint."""
    x0, y0, x1, y1 = box
    c = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [Wall(c[i], c[(i + 1) % 4]) for i in range(4)]


class LayoutGenerator:
    """Draws layouts from a seeded generator; the same generator state gives the same layout.

    Args:
        config: What to draw.
        arena: (x0, y0, width, height) of the world grid, metres.
        shadowed: The simulator's occlusion labeller.
        max_tries: Rejection-sampling attempts before giving up.
    """

    def __init__(
        self,
        config: LayoutConfig,
        arena: tuple[float, float, float, float],
        shadowed: ShadowLabeller,
        max_tries: int = 500,
    ) -> None:
        self.config = config
        self.arena = arena
        self.shadowed = shadowed
        self.max_tries = max_tries

    def sample(self, rng: np.random.Generator) -> Layout:
        """Draw one layout.

        Raises:
            RuntimeError: If no layout meets the constraints in ``max_tries`` attempts.
        """
        for _ in range(self.max_tries):
            layout = self._try(rng)
            if layout is not None:
                return layout
        raise RuntimeError(
            f"could not draw a layout meeting {self.config} in {self.max_tries} tries: "
            "loosen min_spacing or the pole counts"
        )

    # ------------------------------------------------------------------ one attempt
    def _try(self, rng: np.random.Generator) -> Layout | None:
        c = self.config
        bounds = self._bounds(rng)
        start = self._start(rng, bounds)
        poles: list[tuple[float, float, float]] = []
        n_clusters = int(rng.integers(c.n_clusters[0], c.n_clusters[1] + 1))
        if not self._first_cluster(rng, start, bounds, poles):
            return None
        for _ in range(n_clusters - 1):
            placed = (
                self._cluster_in_sector(rng, bounds, start, poles)
                if c.sector_clusters == "all"
                else self._cluster_anywhere(rng, bounds, start, poles)
            )
            if not placed:
                return None
        extra = (
            int(rng.integers(c.poles[0], c.poles[1] + 1)) - len(poles)
            if c.kind == "room"
            else int(rng.integers(c.clutter[0], c.clutter[1] + 1))
        )
        for _ in range(max(extra, 0)):
            if not self._lone_pole(rng, bounds, start, poles):
                return None
        boxes = self._boxes(rng, bounds, start, poles)
        if boxes is None:
            return None
        walls: list[Wall] = []
        if c.kind == "room":
            walls += box_walls(bounds)
        for b in boxes:
            walls += box_walls(b)
        scene = Scene(poles, walls=walls)
        shadowed = np.asarray(self.shadowed(scene, start), dtype=bool)
        if not shadowed.any():
            return None
        return Layout(scene, start, shadowed, bounds, tuple(boxes))

    def _bounds(self, rng: np.random.Generator) -> Rect:
        x0, y0, w, h = self.arena
        if self.config.kind != "room":
            return (x0, y0, x0 + w, y0 + h)
        lo, hi = self.config.room_size
        rw, rh = (min(float(v), w, h) for v in rng.uniform(lo, hi, 2))
        return (x0, y0, x0 + rw, y0 + rh)

    def _start(self, rng: np.random.Generator, bounds: Rect) -> Pose:
        x0, y0, x1, y1 = bounds
        m = CLEARANCE
        u, v, t = rng.random(3).tolist()
        return Pose(
            x0 + m + u * (x1 - x0 - 2 * m), y0 + m + v * (y1 - y0 - 2 * m), math.pi * (2 * t - 1)
        )

    def _radius(self, rng: np.random.Generator, clutter: bool = False) -> float:
        lo, hi = self.config.clutter_radius if clutter else self.config.pole_radius
        return float(rng.uniform(lo, hi)) if hi > lo else lo

    def _fits(
        self, x: float, y: float, bounds: Rect, start: Pose, poles: list[tuple[float, float, float]]
    ) -> bool:
        x0, y0, x1, y1 = bounds
        m = 0.1
        if not (x0 + m <= x <= x1 - m and y0 + m <= y <= y1 - m):
            return False
        if math.hypot(x - start.x, y - start.y) < CLEARANCE:
            return False
        s = self.config.min_spacing
        return all(math.hypot(x - px, y - py) >= s for px, py, _ in poles)

    def _first_cluster(
        self,
        rng: np.random.Generator,
        start: Pose,
        bounds: Rect,
        poles: list[tuple[float, float, float]],
    ) -> bool:
        c = self.config
        rng_, bearing = rng.uniform(*c.cluster_range), math.radians(c.cluster_bearing_deg)
        b = start.heading + float(rng.uniform(-bearing, bearing))
        cx, cy = start.x + rng_ * math.cos(b), start.y + rng_ * math.sin(b)
        # Plant an occluder and the pole it hides on the line of sight from the bar.
        ox, oy = (rng.uniform(-0.5, 0.5, 2) * c.cluster_radius).tolist()
        fx, fy = cx + ox, cy + oy
        rx, ry = fx - start.x, fy - start.y
        norm = math.hypot(rx, ry)
        depth = float(rng.uniform(*c.shadow_depth))
        pair = [(fx, fy), (fx + rx / norm * depth, fy + ry / norm * depth)]
        for x, y in pair:
            if not self._fits(x, y, bounds, start, poles):
                return False
            poles.append((x, y, self._radius(rng)))
        return self._fill_cluster(rng, (cx, cy), bounds, start, poles, len(pair))

    def _cluster_anywhere(
        self,
        rng: np.random.Generator,
        bounds: Rect,
        start: Pose,
        poles: list[tuple[float, float, float]],
    ) -> bool:
        x0, y0, x1, y1 = bounds
        m = self.config.cluster_radius + 0.1
        for _ in range(20):
            cx, cy = (
                x0 + m + rng.random() * (x1 - x0 - 2 * m),
                y0 + m + rng.random() * (y1 - y0 - 2 * m),
            )
            # Clusters apart from each other: each is a place to go and look at.
            if all(math.hypot(cx - px, cy - py) >= self.config.cluster_gap for px, py, _ in poles):
                return self._fill_cluster(rng, (cx, cy), bounds, start, poles, 0)
        return False

    def _cluster_in_sector(
        self,
        rng: np.random.Generator,
        bounds: Rect,
        start: Pose,
        poles: list[tuple[float, float, float]],
    ) -> bool:
        """A cluster centred in the sector of ``cluster_range`` and ``cluster_bearing_deg``."""
        c = self.config
        x0, y0, x1, y1 = bounds
        m = c.cluster_radius + 0.1
        bearing = math.radians(c.cluster_bearing_deg)
        for _ in range(20):
            r = float(rng.uniform(*c.cluster_range))
            b = start.heading + float(rng.uniform(-bearing, bearing))
            cx, cy = start.x + r * math.cos(b), start.y + r * math.sin(b)
            if not (x0 + m <= cx <= x1 - m and y0 + m <= cy <= y1 - m):
                continue
            if all(math.hypot(cx - px, cy - py) >= c.cluster_gap for px, py, _ in poles):
                return self._fill_cluster(rng, (cx, cy), bounds, start, poles, 0)
        return False

    def _fill_cluster(
        self,
        rng: np.random.Generator,
        centre: tuple[float, float],
        bounds: Rect,
        start: Pose,
        poles: list[tuple[float, float, float]],
        placed: int,
    ) -> bool:
        c = self.config
        n = int(rng.integers(c.poles_per_cluster[0], c.poles_per_cluster[1] + 1))
        cx, cy = centre
        for _ in range(40 * n):
            if placed >= n:
                return True
            r, t = math.sqrt(rng.random()) * c.cluster_radius, 2 * math.pi * rng.random()
            x, y = cx + r * math.cos(t), cy + r * math.sin(t)
            if self._fits(x, y, bounds, start, poles):
                poles.append((x, y, self._radius(rng)))
                placed += 1
        return placed >= n

    def _lone_pole(
        self,
        rng: np.random.Generator,
        bounds: Rect,
        start: Pose,
        poles: list[tuple[float, float, float]],
    ) -> bool:
        x0, y0, x1, y1 = bounds
        c = self.config
        for _ in range(40):
            if c.clutter_range is None:
                x, y = x0 + rng.random() * (x1 - x0), y0 + rng.random() * (y1 - y0)
            else:
                r = float(rng.uniform(*c.clutter_range))
                b = start.heading + float(rng.uniform(-1.0, 1.0)) * math.radians(
                    c.clutter_bearing_deg
                )
                x, y = start.x + r * math.cos(b), start.y + r * math.sin(b)
            # Clutter keeps clear of clusters by more than the spacing: a lone pole, not a
            # cluster member.
            if self._fits(x, y, bounds, start, poles) and all(
                math.hypot(x - px, y - py) >= 0.15 for px, py, _ in poles
            ):
                poles.append((x, y, self._radius(rng, clutter=self.config.kind == "multi")))
                return True
        return False

    def _boxes(
        self,
        rng: np.random.Generator,
        bounds: Rect,
        start: Pose,
        poles: list[tuple[float, float, float]],
    ) -> list[Rect] | None:
        c = self.config
        n = int(rng.integers(c.boxes[0], c.boxes[1] + 1))
        boxes: list[Rect] = []
        x0, y0, x1, y1 = bounds
        for _ in range(n):
            for _ in range(40):
                sx, sy = rng.uniform(*c.box_size, 2).tolist()
                bx = x0 + 0.1 + rng.random() * (x1 - x0 - 0.2 - sx)
                by = y0 + 0.1 + rng.random() * (y1 - y0 - 0.2 - sy)
                box = (bx, by, bx + sx, by + sy)
                if rect_distance(box, start.x, start.y) < CLEARANCE + 0.1:
                    continue
                if any(rect_distance(box, px, py) < 0.12 for px, py, _ in poles):
                    continue
                if any(_rects_overlap(box, other, 0.3) for other in boxes):
                    continue
                boxes.append(box)
                break
            else:
                return None
        return boxes


def rect_distance(rect: Rect, x: float, y: float) -> float:
    """Distance from the point (x, y) to an axis-aligned rectangle, metres (0 inside it)."""
    x0, y0, x1, y1 = rect
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    return math.hypot(dx, dy)


def _rects_overlap(a: Rect, b: Rect, gap: float) -> bool:
    return not (
        a[2] + gap <= b[0] or b[2] + gap <= a[0] or a[3] + gap <= b[1] or b[3] + gap <= a[1]
    )
