"""What the sonar looks at: vertical cylinders and walls on the floor."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

#: The paper's obstacle: a 2.5 cm diameter, 25 cm tall cylinder (paper section 3).
PAPER_CYLINDER_RADIUS = 0.0125


@dataclass(frozen=True)
class Cylinder:
    """A vertical rigid cylinder.

    Attributes:
        x: Centre along world x, metres.
        y: Centre along world y, metres.
        radius: Radius, metres.
    """

    x: float
    y: float
    radius: float = PAPER_CYLINDER_RADIUS

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise ValueError(f"Cylinder centre must be finite, got ({self.x}, {self.y})")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(
                f"Cylinder radius must be a positive number of metres, got {self.radius}"
            )


@dataclass(frozen=True)
class Wall:
    """A vertical plane wall, seen from above as a segment.

    Attributes:
        start: First end point (x, y), metres.
        end: Second end point (x, y), metres.
    """

    start: tuple[float, float]
    end: tuple[float, float]

    def __post_init__(self) -> None:
        a, b = np.asarray(self.start, float), np.asarray(self.end, float)
        if a.shape != (2,) or b.shape != (2,) or not np.all(np.isfinite([*a, *b])):
            raise ValueError(
                f"Wall end points must be finite (x, y) pairs, got {self.start}, {self.end}"
            )
        if np.allclose(a, b):
            raise ValueError("Wall start and end coincide: a wall needs a length")
        object.__setattr__(self, "start", (float(a[0]), float(a[1])))
        object.__setattr__(self, "end", (float(b[0]), float(b[1])))


@dataclass(frozen=True)
class Scene:
    """Obstacles in world coordinates.

    Attributes:
        cylinders: The cylinders; plain ``(x, y)`` or ``(x, y, radius)`` tuples are accepted.
        walls: The walls; plain ``((x0, y0), (x1, y1))`` pairs are accepted.
    """

    cylinders: tuple[Cylinder, ...] = field(default_factory=tuple)
    walls: tuple[Wall, ...] = field(default_factory=tuple)

    def __init__(
        self,
        cylinders: Iterable[Cylinder | Sequence[float]] = (),
        walls: Iterable[Wall | Sequence[Sequence[float]]] = (),
    ) -> None:
        cyl = tuple(c if isinstance(c, Cylinder) else Cylinder(*map(float, c)) for c in cylinders)
        wal = tuple(w if isinstance(w, Wall) else Wall(tuple(w[0]), tuple(w[1])) for w in walls)  # type: ignore[arg-type]
        object.__setattr__(self, "cylinders", cyl)
        object.__setattr__(self, "walls", wal)

    @cached_property
    def centers(self) -> NDArray[np.float64]:
        """Cylinder centres, shape (n, 2) (read-only, cached: the scene is immutable)."""
        a = np.array([[c.x, c.y] for c in self.cylinders], dtype=float).reshape(-1, 2)
        a.setflags(write=False)
        return a

    @cached_property
    def radii(self) -> NDArray[np.float64]:
        """Cylinder radii, shape (n,) (read-only, cached)."""
        a = np.array([c.radius for c in self.cylinders], dtype=float)
        a.setflags(write=False)
        return a

    def __len__(self) -> int:
        return len(self.cylinders)
