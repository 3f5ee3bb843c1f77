"""Seeded scene generation for episodes: where the obstacles are and where the robot starts."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sonar_env.geometry import Pose
from sonar_env.scene import PAPER_CYLINDER_RADIUS, Scene, Wall

#: ``shadowed(scene, pose) -> bool per cylinder``, the simulator's occlusion labels.
ShadowLabeller = Callable[[Scene, Pose], NDArray[np.bool_]]


@dataclass(frozen=True)
class ScenarioConfig:
    """How episodes are drawn.

    Attributes:
        n_obstacles: Inclusive range of the obstacle count.
        min_spacing: Minimum centre-to-centre distance between obstacles, metres.
        cluster_radius: Obstacles lie within this distance of the cluster centre, metres;
            it keeps them inside the bar-frame ROI from every pose that faces the cluster.
        view_range: Distance from the start pose to the cluster centre, metres.
        start_jitter_xy: Half-range of the start position's uniform jitter, metres.
        start_jitter_heading: Half-range of the start heading's uniform jitter, radians.
        mode: "occluded" guarantees at least ``min_shadowed`` obstacles shadowed from the
            start pose; "random" places them freely.
        min_shadowed: Shadowed obstacles required in "occluded" mode.
        shadow_depth: Range (min, max) behind its occluder of a planted shadowed obstacle, m.
        radius: Cylinder radius, metres.
        walls: Put walls around the arena (echoes from walls are then simulated).
        max_tries: Rejection-sampling attempts before giving up with an error.
    """

    n_obstacles: tuple[int, int] = (2, 4)
    min_spacing: float = 0.05
    cluster_radius: float = 0.09
    view_range: float = 0.60
    start_jitter_xy: float = 0.03
    start_jitter_heading: float = math.radians(5.0)
    mode: Literal["occluded", "random"] = "occluded"
    min_shadowed: int = 1
    shadow_depth: tuple[float, float] = (0.05, 0.10)
    radius: float = PAPER_CYLINDER_RADIUS
    walls: bool = False
    max_tries: int = 200

    def __post_init__(self) -> None:
        lo, hi = self.n_obstacles
        if not 1 <= lo <= hi:
            raise ValueError(
                f"ScenarioConfig.n_obstacles must be 1 <= min <= max, got {self.n_obstacles}"
            )
        if self.mode not in ("occluded", "random"):
            raise ValueError(
                f"ScenarioConfig.mode must be 'occluded' or 'random', got {self.mode!r}"
            )
        if self.mode == "occluded" and not (self.min_shadowed >= 1 and lo >= 2 * self.min_shadowed):
            raise ValueError(
                "'occluded' mode needs min_shadowed >= 1 and at least 2 obstacles per shadowed one "
                f"(an occluder and what it hides), got min_shadowed={self.min_shadowed}, "
                f"n_obstacles={self.n_obstacles}"
            )
        if not self.min_spacing >= 2 * self.radius:
            raise ValueError(
                "ScenarioConfig.min_spacing must be at least one diameter: cylinders cannot overlap"
            )
        if not 0 < self.shadow_depth[0] <= self.shadow_depth[1]:
            raise ValueError(
                f"ScenarioConfig.shadow_depth must be 0 < min <= max, got {self.shadow_depth}"
            )


#: Named difficulty levels (obstacle count, spacing, how many shadowed).
DIFFICULTIES: dict[str, ScenarioConfig] = {
    "easy": ScenarioConfig(n_obstacles=(2, 2), min_shadowed=1, shadow_depth=(0.06, 0.10)),
    "medium": ScenarioConfig(n_obstacles=(2, 4), min_shadowed=1),
    "hard": ScenarioConfig(
        n_obstacles=(4, 5), min_spacing=0.04, min_shadowed=2, shadow_depth=(0.04, 0.09)
    ),
}


@dataclass(frozen=True)
class Scenario:
    """One episode's world.

    Attributes:
        scene: The obstacles.
        start: The bar's start pose.
        shadowed: Per obstacle, shadowed from ``start`` (the labeller's answer), when the
            generator computed it; None when unknown.
    """

    scene: Scene
    start: Pose
    shadowed: NDArray[np.bool_] | None = None


def check_scene(scene: Scene, arena: tuple[float, float, float, float]) -> None:
    """Refuse a scene the simulator would accept but no one can have meant.

    A pole outside the arena is never seen and never reachable; two poles at one spot, or
    overlapping, are one solid the echo model treats as two reflectors.

    Args:
        scene: The scene a user passed (``reset(options={"scene": ...})``).
        arena: (x0, y0, width, height) of the arena, metres.

    Raises:
        ValueError: Naming the pole and the fix.
    """
    x0, y0, w, h = arena
    for i, c in enumerate(scene.cylinders):
        if not (
            x0 + c.radius <= c.x <= x0 + w - c.radius and y0 + c.radius <= c.y <= y0 + h - c.radius
        ):
            raise ValueError(
                f"pole {i} at ({c.x:g}, {c.y:g}) m is not inside the arena "
                f"x in [{x0:g}, {x0 + w:g}], y in [{y0:g}, {y0 + h:g}] m: move it inside "
                "(the whole pole, radius included), or pick a larger geometry"
            )
    centres, radii = scene.centers, scene.radii
    for i in range(len(scene)):
        for j in range(i + 1, len(scene)):
            gap = math.dist(centres[i], centres[j]) - radii[i] - radii[j]
            if gap < 0:
                what = "at the same spot" if gap <= -radii[i] - radii[j] + 1e-9 else "overlapping"
                raise ValueError(
                    f"poles {i} and {j} are {what} ({centres[i, 0]:g}, {centres[i, 1]:g}) and "
                    f"({centres[j, 0]:g}, {centres[j, 1]:g}) m, {-100 * gap:.2f} cm inside each "
                    "other: remove the duplicate, or move them at least a diameter apart"
                )


class ScenarioGenerator:
    """Draws scenarios from a seeded generator; the same generator state gives the same scene."""

    def __init__(
        self,
        config: ScenarioConfig,
        arena: tuple[float, float, float, float],
        shadowed: ShadowLabeller,
    ) -> None:
        """Create a generator.

        Args:
            config: What to draw.
            arena: (x0, y0, width, height) of the arena, metres.
            shadowed: The simulator's occlusion labeller, used to guarantee occlusion.
        """
        self.config = config
        self.arena = arena
        self.shadowed = shadowed

    def start_pose(self, rng: np.random.Generator) -> Pose:
        """A start pose near the middle of the arena's -x edge, facing +x."""
        x0, y0, _, h = self.arena
        c = self.config
        jx, jy, jh = rng.uniform(-1.0, 1.0, 3).tolist()
        return Pose(
            x0 + 0.05 + c.start_jitter_xy * jx,
            y0 + h / 2 + c.start_jitter_xy * jy,
            c.start_jitter_heading * jh,
        )

    def sample(self, rng: np.random.Generator) -> Scenario:
        """Draw one scenario.

        Raises:
            RuntimeError: If no scene meets the constraints in ``max_tries`` attempts.
        """
        c = self.config
        for _ in range(c.max_tries):
            start = self.start_pose(rng)
            centre = (
                start.x + c.view_range * math.cos(start.heading),
                start.y + c.view_range * math.sin(start.heading),
            )
            n = int(rng.integers(c.n_obstacles[0], c.n_obstacles[1] + 1))
            pts = self._place(rng, start, centre, n)
            if pts is None:
                continue
            scene = Scene([(x, y, c.radius) for x, y in pts], walls=self._walls())
            if c.mode == "random":
                return Scenario(scene, start)
            shadowed = self.shadowed(scene, start)
            if int(np.count_nonzero(shadowed)) >= c.min_shadowed:
                return Scenario(scene, start, shadowed)
        raise RuntimeError(
            f"could not draw a scene meeting {c} in {c.max_tries} tries: loosen min_spacing, "
            "cluster_radius or min_shadowed"
        )

    def _place(
        self, rng: np.random.Generator, start: Pose, centre: tuple[float, float], n: int
    ) -> list[tuple[float, float]] | None:
        # Two to five points: scalar arithmetic, as numpy's per-call overhead would dominate.
        c = self.config
        cx, cy = centre
        pts: list[tuple[float, float]] = []
        if c.mode == "occluded":
            # Plant occluder/shadowed pairs on the line of sight from the bar's centre.
            for _ in range(min(c.min_shadowed, n // 2)):
                ox, oy = rng.uniform(-0.5, 0.5, 2).tolist()
                fx, fy = cx + ox * c.cluster_radius, cy + oy * c.cluster_radius
                rx, ry = fx - start.x, fy - start.y
                norm = math.hypot(rx, ry)
                depth = float(rng.uniform(*c.shadow_depth))
                pts += [(fx, fy), (fx + rx / norm * depth, fy + ry / norm * depth)]
        while len(pts) < n:
            r, t = math.sqrt(rng.random()), 2 * math.pi * rng.random()
            pts.append(
                (cx + r * math.cos(t) * c.cluster_radius, cy + r * math.sin(t) * c.cluster_radius)
            )
        if any(math.hypot(x - cx, y - cy) > c.cluster_radius + 1e-9 for x, y in pts):
            return None
        for i, (xi, yi) in enumerate(pts):
            for xj, yj in pts[:i]:
                if math.hypot(xi - xj, yi - yj) < c.min_spacing:
                    return None
        return pts

    def _walls(self) -> list[Wall]:
        if not self.config.walls:
            return []
        x0, y0, w, h = self.arena
        corners = [(x0, y0), (x0 + w, y0), (x0 + w, y0 + h), (x0, y0 + h)]
        return [Wall(corners[i], corners[(i + 1) % 4]) for i in range(4)]
