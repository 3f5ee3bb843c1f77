"""Poses and frame transforms, in the robotics convention.

x is forward, y is left, heading is counter-clockwise from +x (REP 103). At heading 0 the
bar faces +x and its transducers spread along y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Pose:
    """A planar pose of the sensor bar in the world.

    Attributes:
        x: Position of the bar centre along world x, metres.
        y: Position of the bar centre along world y, metres.
        heading: Direction the bar faces, radians counter-clockwise from +x.
    """

    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "heading"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"Pose.{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))

    @cached_property
    def rotation(self) -> NDArray[np.float64]:
        """The 2x2 rotation taking bar-frame vectors to world-frame vectors (read-only)."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        r = np.array([[c, -s], [s, c]])
        r.setflags(write=False)
        return r

    @cached_property
    def _origin(self) -> NDArray[np.float64]:
        o = np.array([self.x, self.y])
        o.setflags(write=False)
        return o

    def to_world(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map bar-frame points of shape (..., 2) to world coordinates."""
        p = np.asarray(points, dtype=float)
        return p @ self.rotation.T + self._origin

    def to_bar(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map world points of shape (..., 2) into the bar's frame."""
        p = np.asarray(points, dtype=float)
        return (p - self._origin) @ self.rotation

    def compose(self, dx: float, dy: float, dheading: float) -> Pose:
        """Return the pose after a move (dx, dy) in the bar's frame and a turn dheading."""
        # Scalar arithmetic: a 2-vector through numpy costs more than the whole formula.
        c, s = math.cos(self.heading), math.sin(self.heading)
        return Pose(
            self.x + c * dx - s * dy, self.y + s * dx + c * dy, wrap_angle(self.heading + dheading)
        )

    def relative(self, other: Pose) -> tuple[float, float, float]:
        """``other`` in this pose's frame: the inverse of :meth:`compose`.

        ``self.compose(*self.relative(other))`` is ``other``, up to rounding (the turn comes
        unwrapped; compose wraps it).

        Args:
            other: A pose in the world.

        Returns:
            ``(dx, dy, dheading)``: its position in this bar's frame, metres, and the turn
            from this heading to its heading, radians.
        """
        c, s = math.cos(self.heading), math.sin(self.heading)
        dx, dy = other.x - self.x, other.y - self.y
        return dx * c + dy * s, dy * c - dx * s, other.heading - self.heading

    def inverse(self) -> Pose:
        """The inverse transform: ``self.compose(*self.inverse().as_array())`` is the origin."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        return Pose(-(c * self.x + s * self.y), s * self.x - c * self.y, wrap_angle(-self.heading))

    def as_array(self) -> NDArray[np.float64]:
        """Return ``[x, y, heading]``."""
        return np.array([self.x, self.y, self.heading])


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class WorldGrid:
    """The world's cell grid.

    Arrays over it have shape ``(ny, nx)``: row ``iy`` runs along world y, column ``ix``
    along world x, so an image with origin at the lower left shows the world from above.

    Attributes:
        width: Extent along x, metres.
        height: Extent along y, metres.
        resolution: Cell size, metres.
        origin: World (x, y) of the grid's lower-left corner, metres.
    """

    width: float = 1.0
    height: float = 1.0
    resolution: float = 0.025
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("width", "height", "resolution"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"WorldGrid.{name} must be a positive number of metres, got {v}")
        if self.resolution > min(self.width, self.height):
            raise ValueError("WorldGrid.resolution is larger than the arena: no cell fits")
        for name in ("width", "height"):
            cells = getattr(self, name) / self.resolution
            if abs(cells - round(cells)) > 1e-6:
                raise ValueError(
                    f"WorldGrid.{name} ({getattr(self, name)} m) must be a whole number of "
                    f"cells of {self.resolution} m"
                )

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return (round(self.height / self.resolution), round(self.width / self.resolution))

    @property
    def centers(self) -> NDArray[np.float64]:
        """World cell centres, shape (ny, nx, 2)."""
        ny, nx = self.shape
        xs = self.origin[0] + (np.arange(nx) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(ny) + 0.5) * self.resolution
        return np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)

    def contains(self, points: NDArray[np.float64], margin: float = 0.0) -> NDArray[np.bool_]:
        """True for the world points (..., 2) inside the arena shrunk by ``margin``."""
        p = np.asarray(points, dtype=float)
        x0, y0 = self.origin
        return (
            (p[..., 0] >= x0 + margin)
            & (p[..., 0] <= x0 + self.width - margin)
            & (p[..., 1] >= y0 + margin)
            & (p[..., 1] <= y0 + self.height - margin)
        )
