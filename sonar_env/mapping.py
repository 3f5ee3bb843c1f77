"""World map fusion: bar-frame reconstructions into a log-odds occupancy grid.

Each reading is a reconstruction on the bar-frame ROI grid at a known pose. Every world cell
whose centre falls inside the ROI footprint is updated: detected cells raise their log-odds,
cells seen empty lower it, and cells in the acoustic shadow of a detection (behind it, as
seen from the bar) are left alone: nothing was learnt about them (Elfes 1989, occupancy grids;
Thrun, Burgard & Fox 2005, ch. 9, for the log-odds form).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid
from sonar_env.geometry import Pose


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


@dataclass(frozen=True)
class FusionConfig:
    """Log-odds increments of the inverse sensor model.

    Attributes:
        hit: Added to a cell where the reconstruction detects an obstacle.
        miss: Added (it is negative) to a cell seen empty.
        clamp: Log-odds are kept in [-clamp, clamp] so the map stays revisable.
        shadow_margin: Angular half-width added around a detection's shadow, radians.
        occupied: Log-odds above which a cell counts as occupied.
    """

    hit: float = 1.0
    miss: float = -0.5
    clamp: float = 6.0
    shadow_margin: float = 0.03
    occupied: float = 0.5

    def __post_init__(self) -> None:
        if not self.hit > 0:
            raise ValueError(f"FusionConfig.hit must be positive, got {self.hit}")
        if not self.miss < 0:
            raise ValueError(f"FusionConfig.miss must be negative, got {self.miss}")
        if not self.clamp > max(self.hit, -self.miss):
            raise ValueError("FusionConfig.clamp must exceed both |hit| and |miss|")
        if not 0 <= self.occupied < self.clamp:
            raise ValueError(
                f"FusionConfig.occupied must be in [0, clamp): a negative threshold would call "
                f"unknown cells occupied; got {self.occupied}"
            )


class OccupancyMap:
    """A log-odds occupancy grid over the world, fused from bar-frame reconstructions.

    Usable on its own in any simulation loop: build it from a :class:`WorldGrid` and the ROI
    grid of the sensing matrix, then call :meth:`fuse` with each reading.
    """

    def __init__(
        self,
        world: WorldGrid,
        roi: RoiGrid,
        config: FusionConfig | None = None,
        obstacle_radius: float = 0.0125,
    ) -> None:
        self.world = world
        self.roi = roi
        self.config = config or FusionConfig()
        self.obstacle_radius = obstacle_radius
        self._centers = world.centers.reshape(-1, 2)
        self.log_odds = np.zeros(world.shape)
        self.views = np.zeros(world.shape, dtype=np.int32)
        self.hits = np.zeros(world.shape, dtype=np.int32)
        self._mark = np.zeros(self._centers.shape[0], dtype=bool)  # scratch: hit cells of a reading

    def reset(self) -> None:
        """Forget everything: every cell back to unknown (log-odds 0)."""
        self.log_odds.fill(0.0)
        self.views.fill(0)
        self.hits.fill(0)

    def footprint(
        self, pose: Pose
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """World cells inside the ROI at ``pose``.

        Returns:
            Flat world-cell indices, the ROI cell over each, and each one's bar-frame centre.
        """
        roi = self.roi
        hx, hy = roi.rows * roi.pitch / 2.0, roi.cols * roi.pitch / 2.0
        cx, cy = roi.center
        corners = pose.to_world(
            np.array(
                [[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy]]
            )
        )
        # Only the world cells under the ROI's bounding box can be in it: a few hundred of
        # the map's cells, not all of them.
        ny, nx = self.world.shape
        res, (x0, y0) = self.world.resolution, self.world.origin
        i0, j0 = np.floor((corners.min(axis=0) - (x0, y0)) / res).astype(int)
        i1, j1 = np.ceil((corners.max(axis=0) - (x0, y0)) / res).astype(int)
        i0, i1, j0, j1 = max(i0, 0), min(i1, nx), max(j0, 0), min(j1, ny)
        if i0 >= i1 or j0 >= j1:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros((0, 2))
        flat = (np.arange(j0, j1)[:, None] * nx + np.arange(i0, i1)[None, :]).reshape(-1)
        bar = pose.to_bar(self._centers[flat])
        rc = roi.cell_of(bar)
        inside = rc[:, 0] >= 0
        return flat[inside], rc[inside, 0] * roi.cols + rc[inside, 1], bar[inside]

    def fuse(self, pose: Pose, detected: NDArray[np.bool_]) -> NDArray[np.int64]:
        """Fuse one reading.

        The world cells holding a detection's centre are hits; the other world cells in the
        ROI footprint are free unless a detection hides them. The ROI may be finer than the
        world grid (a finer H suffers less from off-grid obstacles).

        Args:
            pose: The bar pose the reading was taken at (the believed pose).
            detected: Boolean per ROI cell (length ``roi.n_cells``): the reconstruction's
                detections (OMP support, or a thresholded image).

        Returns:
            Flat indices of the world cells that were updated.
        """
        detected = np.asarray(detected, dtype=bool).reshape(-1)
        if detected.shape != (self.roi.n_cells,):
            raise ValueError(
                f"detected must have one entry per ROI cell ({self.roi.n_cells}), "
                f"got {detected.shape}"
            )
        cells, _, bar = self.footprint(pose)
        det_bar = self.roi.centers[detected]
        free = ~self.in_shadow(bar, det_bar)
        lo = self.log_odds.reshape(-1)
        views = self.views.reshape(-1)
        cfg = self.config
        hit_cells = np.zeros(0, dtype=np.int64)
        if len(det_bar):
            hit_cells = self.cells_of(pose.to_world(det_bar))
            self._mark[hit_cells] = True
            free &= ~self._mark[cells]
            self._mark[hit_cells] = False
            lo[hit_cells] += cfg.hit
            views[hit_cells] += 1
            self.hits.reshape(-1)[hit_cells] += 1
        free_cells = cells[free]
        lo[free_cells] += cfg.miss
        views[free_cells] += 1
        np.clip(lo, -cfg.clamp, cfg.clamp, out=lo)
        return np.concatenate([hit_cells, free_cells])

    def cells_of(self, points: NDArray[np.float64]) -> NDArray[np.int64]:
        """Flat indices of the distinct world cells holding ``points`` (outside ones dropped)."""
        ny, nx = self.world.shape
        ij = np.floor(
            (np.asarray(points, dtype=float).reshape(-1, 2) - self.world.origin)
            / self.world.resolution
        )
        ij = ij.astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        return np.unique(ij[ok, 1] * nx + ij[ok, 0])

    def in_shadow(
        self, points: NDArray[np.float64], detections: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """True for bar-frame points behind any detection, as seen from the bar centre."""
        if len(detections) == 0:
            return np.zeros(len(points), dtype=bool)
        r_p = np.hypot(points[:, 0], points[:, 1])
        a_p = np.arctan2(points[:, 1], points[:, 0])
        r_d = np.hypot(detections[:, 0], detections[:, 1])
        a_d = np.arctan2(detections[:, 1], detections[:, 0])
        # An obstacle of radius a at range r hides the bearing cone +-(a / r); the cell pitch
        # and the margin widen it because a detection only says "somewhere in this cell".
        half = (self.obstacle_radius + 0.5 * self.roi.pitch) / r_d + self.config.shadow_margin
        behind = r_p[:, None] > r_d[None, :] + 0.5 * self.roi.pitch
        close = np.abs(a_p[:, None] - a_d[None, :]) < half[None, :]
        return np.any(behind & close, axis=1)

    @property
    def probability(self) -> NDArray[np.float64]:
        """Occupancy probability per world cell, shape (ny, nx)."""
        return 1.0 / (1.0 + np.exp(-self.log_odds))

    @property
    def occupied(self) -> NDArray[np.bool_]:
        """Cells whose log-odds exceed the occupied threshold."""
        return self.log_odds > self.config.occupied

    def entropy(self) -> float:
        """Total Shannon entropy of the map in bits (unknown cells count 1 bit each)."""
        p = np.clip(self.probability, 1e-12, 1 - 1e-12)
        return float(-np.sum(p * np.log2(p) + (1 - p) * np.log2(1 - p)))

    def occupied_points(self) -> NDArray[np.float64]:
        """World centres of the occupied cells, shape (k, 2)."""
        return self._centers[self.occupied.reshape(-1)]


@dataclass(frozen=True)
class MapScore:
    """How a map compares with the true obstacles.

    Attributes:
        resolved: Per true obstacle, whether an occupied cell lies within tolerance of it.
        false_positive_cells: Occupied cells farther than tolerance from every obstacle.
        true_positive_cells: Occupied cells within tolerance of some obstacle.
    """

    resolved: NDArray[np.bool_]
    false_positive_cells: int
    true_positive_cells: int

    @property
    def exact(self) -> bool:
        """Every obstacle resolved and no false positive."""
        return bool(self.resolved.all()) and self.false_positive_cells == 0


def score_map(
    occupied_points: NDArray[np.float64], obstacles: NDArray[np.float64], tolerance: float
) -> MapScore:
    """Compare occupied world cells with the true obstacle centres.

    Args:
        occupied_points: World centres of occupied cells, shape (k, 2).
        obstacles: True obstacle centres, shape (n, 2).
        tolerance: Distance (metres) within which a cell counts for an obstacle; one and a
            half cells is the natural choice for off-grid obstacles.

    Returns:
        The score.
    """
    occ = np.asarray(occupied_points, dtype=float).reshape(-1, 2)
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 2)
    if len(obs) == 0:
        return MapScore(np.zeros(0, dtype=bool), len(occ), 0)
    if len(occ) == 0:
        return MapScore(np.zeros(len(obs), dtype=bool), 0, 0)
    d = np.linalg.norm(occ[:, None, :] - obs[None, :, :], axis=-1)
    near = d <= tolerance
    cell_ok = near.any(axis=1)
    return MapScore(near.any(axis=0), int((~cell_ok).sum()), int(cell_ok.sum()))
