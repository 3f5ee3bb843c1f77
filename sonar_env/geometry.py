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
