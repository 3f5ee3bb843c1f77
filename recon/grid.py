"""The reconstruction grid: cell centres of the region of interest in the bar's frame."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class RoiGrid:
    """A rectangular grid of square cells in the sensor bar's frame.

    The bar's frame follows the robotics convention: x forward (range), y left. Row ``r``
    runs along x (row 0 nearest the bar) and column ``c`` along y (column 0 at the most
    negative y, i.e. the right-hand side seen from the bar). Cell ``i = r * cols + c``.

    Attributes:
        rows: Cells along x (range).
        cols: Cells along y (lateral).
        pitch: Cell size, metres.
        center: Bar-frame (x, y) of the grid's centre, metres.
    """

    rows: int = 5
    cols: int = 5
    pitch: float = 0.025
    center: tuple[float, float] = (0.60, 0.0)

    def __post_init__(self) -> None:
        if (
            int(self.rows) != self.rows
            or self.rows < 1
            or int(self.cols) != self.cols
            or self.cols < 1
        ):
            raise ValueError(
                f"RoiGrid needs positive integer rows and cols, got {self.rows} x {self.cols}"
            )
        if not (math.isfinite(self.pitch) and self.pitch > 0):
            raise ValueError(f"RoiGrid.pitch must be a positive number of metres, got {self.pitch}")
        cx, cy = (float(v) for v in self.center)
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise ValueError(f"RoiGrid.center must be finite, got {self.center}")
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "center", (cx, cy))

    @classmethod
    def paper(cls) -> RoiGrid:
        """The paper's ROI: 5 x 5 cells of 2.5 cm, centred 60 cm in front of the bar."""
        return cls(5, 5, 0.025, (0.60, 0.0))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return (self.rows, self.cols)

    @property
    def n_cells(self) -> int:
        """Number of cells, the number of columns of H."""
        return self.rows * self.cols

    @cached_property
    def centers(self) -> NDArray[np.float64]:
        """Bar-frame cell centres, shape (n_cells, 2), in cell order (read-only, cached)."""
        r, c = np.divmod(np.arange(self.n_cells), self.cols)
        x = self.center[0] + (r - (self.rows - 1) / 2.0) * self.pitch
        y = self.center[1] + (c - (self.cols - 1) / 2.0) * self.pitch
        centers = np.stack([x, y], axis=1)
        centers.setflags(write=False)  # shared by every caller: nobody may edit it
        return centers

    def cell_of(self, points: NDArray[np.float64]) -> NDArray[np.int64]:
        """Return the (row, col) of the cell holding each bar-frame point, -1 where outside."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        r = np.floor((p[:, 0] - self.center[0]) / self.pitch + self.rows / 2.0).astype(np.int64)
        c = np.floor((p[:, 1] - self.center[1]) / self.pitch + self.cols / 2.0).astype(np.int64)
        inside = (r >= 0) & (r < self.rows) & (c >= 0) & (c < self.cols)
        return np.where(inside[:, None], np.stack([r, c], axis=1), -1)

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready description (used in saved sensing matrices)."""
        return {
            "rows": self.rows,
            "cols": self.cols,
            "pitch": self.pitch,
            "center": list(self.center),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RoiGrid:
        """Inverse of :meth:`to_dict`."""
        cx, cy = d["center"]
        return cls(int(d["rows"]), int(d["cols"]), float(d["pitch"]), (float(cx), float(cy)))
