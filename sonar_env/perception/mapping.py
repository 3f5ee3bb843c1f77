"""World map fusion: bar-frame reconstructions into a log-odds occupancy grid.

Each reading is a reconstruction on the bar-frame ROI grid at a known pose. Every world cell
whose centre falls inside the ROI footprint is updated: detected cells raise their log-odds,
cells seen empty lower it, and cells in the acoustic shadow of a detection (behind it, as
seen from the bar) are left alone: nothing was learnt about them (Elfes 1989, occupancy grids;
Thrun, Burgard & Fox 2005, ch. 9, for the log-odds form).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid
from sonar_env._jit import jit
from sonar_env.geometry import Pose, WorldGrid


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
        self._grids = _grid_scalars(world, roi)
        self.log_odds = np.zeros(world.shape)
        self.views = np.zeros(world.shape, dtype=np.int32)
        self.hits = np.zeros(world.shape, dtype=np.int32)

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
        return _footprint(*_pose_scalars(pose), self._grids)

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
            Flat indices of the world cells that were updated: the hit cells (ascending),
            then the free ones.
        """
        detected = np.asarray(detected, dtype=bool).reshape(-1)
        if detected.shape != (self.roi.n_cells,):
            raise ValueError(
                f"detected must have one entry per ROI cell ({self.roi.n_cells}), "
                f"got {detected.shape}"
            )
        return self.fuse_detections(pose, self.roi.centers[detected])

    def fuse_detections(self, pose: Pose, detections: NDArray[np.float64]) -> NDArray[np.int64]:
        """:meth:`fuse` with the detections given as bar-frame points.

        The points need not be ROI cell centres (a detector with sub-cell peaks, say); each
        one is a hit in the world cell holding it and casts its shadow from there.

        Args:
            pose: The bar pose the reading was taken at (the believed pose).
            detections: Bar-frame points, shape (k, 2); k may be 0 (nothing seen).

        Returns:
            Flat indices of the updated world cells, as :meth:`fuse` returns them.
        """
        return _fuse(
            self.log_odds.reshape(-1),
            self.views.reshape(-1),
            self.hits.reshape(-1),
            0,
            *_pose_scalars(pose),
            self._grids,
            np.ascontiguousarray(detections, dtype=np.float64).reshape(-1, 2),
            _model_scalars(self.config, self.obstacle_radius),
        )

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
        return _in_shadow(
            np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(detections, dtype=np.float64).reshape(-1, 2),
            self.obstacle_radius,
            self.roi.pitch,
            self.config.shadow_margin,
        )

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

    def score(self, obstacles: NDArray[np.float64], tolerance: float) -> MapScore:
        """:func:`score_map` of this map's occupied cells, without listing them first.

        Args:
            obstacles: True obstacle centres, shape (n, 2).
            tolerance: Distance (metres) within which a cell counts for an obstacle.

        Returns:
            The score, equal to ``score_map(self.occupied_points(), obstacles, tolerance)``.
        """
        x0, y0, res, nx = self._grids[:4]
        resolved, fp, tp = _score_cells(
            self.log_odds.reshape(-1),
            self.config.occupied,
            x0,
            y0,
            res,
            nx,
            np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 2),
            float(tolerance),
        )
        return MapScore(resolved, int(fp), int(tp))

    def occupied_points(self) -> NDArray[np.float64]:
        """World centres of the occupied cells, shape (k, 2)."""
        return self._centers[self.occupied.reshape(-1)]

    def to_occupancy_grid(self, frame_id: str = "map", stamp: float = 0.0) -> OccupancyGrid:
        """The map as a ROS 2 ``nav_msgs/msg/OccupancyGrid``, field for field, as nested dicts.

        The layout is ROS's (REP 103, ``nav_msgs/msg/MapMetaData``): cell ``(ix, iy)`` is
        ``data[iy * width + ix]``, row-major from the origin, x along a row; the origin is
        the world pose of cell (0, 0)'s outer corner. Values are occupancy probability in
        percent, 0..100, and -1 for cells no reading has covered.

        Args:
            frame_id: The header's frame (``map`` by default).
            stamp: The header's time stamp (and ``info.map_load_time``), seconds.

        Returns:
            ``{"header": {"stamp": {"sec", "nanosec"}, "frame_id"}, "info":
            {"map_load_time", "resolution", "width", "height", "origin": {"position":
            {"x", "y", "z"}, "orientation": {"x", "y", "z", "w"}}}, "data"}``: resolution
            in m/cell, width and height in cells, data an int8 array of ``width * height``.
            The flat keys of earlier versions (``frame_id``, ``stamp`` in float seconds,
            ``resolution``, ``width``, ``height``, ``origin``) are still there, reading
            them warns (DeprecationWarning), for this version only
            (:class:`OccupancyGrid`).
        """
        ny, nx = self.world.shape
        percent = np.rint(100.0 * self.probability).astype(np.int8)
        percent[self.views == 0] = -1
        x0, y0 = self.world.origin
        time = ros_time(stamp)
        return OccupancyGrid(
            {
                "header": {"stamp": time, "frame_id": frame_id},
                "info": {
                    "map_load_time": dict(time),
                    "resolution": float(self.world.resolution),
                    "width": nx,
                    "height": ny,
                    "origin": {
                        "position": {"x": float(x0), "y": float(y0), "z": 0.0},
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    },
                },
                # (ny, nx) with row iy along world y is already ROS's row-major order.
                "data": percent.reshape(-1),
            },
            stamp=float(stamp),
        )


def ros_time(seconds: float) -> dict[str, int]:
    """``builtin_interfaces/msg/Time`` of ``seconds``: ``{"sec", "nanosec"}``, whole ns.

    Raises:
        ValueError: If ``seconds`` is not finite.
    """
    if not math.isfinite(seconds):
        raise ValueError(f"a ROS time stamp must be a finite number of seconds, got {seconds}")
    # Floor division keeps nanosec in [0, 1e9) for times before 0 too, as ROS 2 does.
    ns = round(seconds * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


class OccupancyGrid(dict[str, Any]):
    """A ``nav_msgs/msg/OccupancyGrid`` as nested dicts (``header``, ``info``, ``data``).

    The flat keys of the earlier ``to_occupancy_grid()`` (``frame_id``, ``stamp`` in float
    seconds, ``resolution``, ``width``, ``height``, ``origin``) are still there for one
    version, after the message's three fields, so that code which lists or tests the keys
    keeps working; reading one through ``[]`` or ``get`` gives a DeprecationWarning naming
    its new place. :attr:`MESSAGE_FIELDS` are the message's own.

    Args:
        fields: The message's three fields.
        stamp: The header's stamp in float seconds (what the flat ``stamp`` key holds).
    """

    #: The fields of nav_msgs/msg/OccupancyGrid, in the message's order.
    MESSAGE_FIELDS: ClassVar[tuple[str, ...]] = ("header", "info", "data")
    #: Deprecated flat key -> its place in the message.
    FLAT_KEYS: ClassVar[dict[str, tuple[str, str]]] = {
        "frame_id": ("header", "frame_id"),
        "stamp": ("header", "stamp"),
        "resolution": ("info", "resolution"),
        "width": ("info", "width"),
        "height": ("info", "height"),
        "origin": ("info", "origin"),
    }

    def __init__(self, fields: dict[str, Any], stamp: float = 0.0) -> None:
        super().__init__(fields)
        for key, (outer, inner) in self.FLAT_KEYS.items():
            # The flat stamp was float seconds; the nested one is a Time.
            super().__setitem__(key, float(stamp) if key == "stamp" else fields[outer][inner])

    def __getitem__(self, key: str) -> Any:
        if key in self.FLAT_KEYS:
            self._warn(key, stacklevel=3)
        return super().__getitem__(key)

    def get(self, key: str, default: Any = None) -> Any:
        """``self[key]`` (a deprecated flat key warns), or ``default`` if there is none."""
        if key in self.FLAT_KEYS:
            self._warn(key, stacklevel=3)
        return super().get(key, default)

    def message(self) -> dict[str, Any]:
        """The message's fields alone (:attr:`MESSAGE_FIELDS`), without the flat keys."""
        return {k: super(OccupancyGrid, self).__getitem__(k) for k in self.MESSAGE_FIELDS}

    def _warn(self, key: str, stacklevel: int) -> None:
        outer, inner = self.FLAT_KEYS[key]
        hint = f"grid[{outer!r}][{inner!r}]" + (
            " (a builtin_interfaces/msg/Time: sec, nanosec)" if key == "stamp" else ""
        )
        warnings.warn(
            f"OccupancyGrid[{key!r}] is deprecated and goes in the next version: the grid is "
            f"nested as the ROS 2 message, read {hint}",
            DeprecationWarning,
            stacklevel=stacklevel,
        )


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


def fuse_batch(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    hits: NDArray[np.int32],
    rows: NDArray[np.int64],
    poses: list[Pose],
    detections: list[NDArray[np.float64]],
    world: WorldGrid,
    roi: RoiGrid,
    config: FusionConfig,
    obstacle_radius: float,
) -> None:
    """:meth:`OccupancyMap.fuse_detections` of many readings into a stack of maps at once.

    Args:
        log_odds: Maps, shape (n_maps, ny * nx), updated in place (C-contiguous).
        views: Their view counts, same shape, int32.
        hits: Their hit counts, same shape, int32.
        rows: The map each reading goes into.
        poses: The believed pose of each reading.
        detections: The bar-frame detections of each reading, shape (k, 2) each.
        world: The maps' grid.
        roi: The sensing matrix's grid.
        config: The inverse sensor model.
        obstacle_radius: Radius of the shadow a detection casts.
    """
    n = len(poses)
    if not (len(rows) == len(detections) == n):
        raise ValueError("rows, poses and detections need one entry per reading")
    ny, nx = world.shape
    # The kernel writes where these say, unchecked: everything is checked here.
    if (
        log_odds.ndim != 2
        or log_odds.shape[1] != ny * nx
        or log_odds.dtype != np.float64
        or not log_odds.flags.c_contiguous
    ):
        raise ValueError(
            f"log_odds must be C-contiguous float64 of shape (n_maps, {ny * nx}) for a "
            f"{ny} x {nx} world, got {log_odds.dtype} {log_odds.shape}"
        )
    for name, a, dtype in (("views", views, np.int32), ("hits", hits, np.int32)):
        if not a.flags.c_contiguous or a.shape != log_odds.shape or a.dtype != dtype:
            raise ValueError(
                f"{name} must be C-contiguous {np.dtype(dtype)} of shape {log_odds.shape}, "
                f"got {a.dtype} {a.shape}"
            )
    rows = np.asarray(rows)
    if (
        rows.shape != (n,)
        or rows.dtype.kind not in "iu"
        or (n and not 0 <= rows.min() <= rows.max() < log_odds.shape[0])
    ):
        raise ValueError(f"rows must be {n} map indices in [0, {log_odds.shape[0]}), got {rows}")
    if any(np.ndim(d) != 2 or np.shape(d)[1] != 2 for d in detections if len(d)):
        raise ValueError("each reading's detections must be bar-frame points of shape (k, 2)")
    pose = np.array([_pose_scalars(p) for p in poses])
    counts = np.array([len(d) for d in detections], dtype=np.int64)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    points = (
        np.concatenate(detections).astype(np.float64, copy=False).reshape(-1, 2)
        if n
        else np.zeros((0, 2))
    )
    _fuse_batch(
        log_odds.reshape(-1),
        views.reshape(-1),
        hits.reshape(-1),
        np.asarray(rows, dtype=np.int64) * (ny * nx),
        np.ascontiguousarray(pose).reshape(-1, 4),
        np.ascontiguousarray(points),
        offsets,
        _grid_scalars(world, roi),
        _model_scalars(config, obstacle_radius),
    )


def score_batch(
    log_odds: NDArray[np.float64],
    obstacles: NDArray[np.float64],
    counts: NDArray[np.int64],
    world: WorldGrid,
    occupied: float,
    tolerance: float,
) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """:meth:`OccupancyMap.score` of a stack of maps at once.

    Args:
        log_odds: Maps, shape (n_maps, ny * nx).
        obstacles: True obstacle centres per map, padded: shape (n_maps, k, 2).
        counts: How many of each map's ``k`` obstacles are real (the first ones).
        world: The maps' grid.
        occupied: Log-odds above which a cell is occupied.
        tolerance: Distance (metres) within which a cell counts for an obstacle.

    Returns:
        ``resolved`` (n_maps, k), False at padding, and the false-positive cells per map.
    """
    ny, nx = world.shape
    n_maps, k = obstacles.shape[:2]
    counts = np.asarray(counts, dtype=np.int64)
    if (
        log_odds.shape != (n_maps, ny * nx)
        or obstacles.shape[2:] != (2,)
        or counts.shape != (n_maps,)
        or (n_maps and not 0 <= counts.min() <= counts.max() <= k)
    ):
        raise ValueError(
            f"score_batch needs log_odds (n_maps, {ny * nx}), obstacles (n_maps, k, 2) and "
            f"counts (n_maps,) in [0, k]; got {log_odds.shape}, {obstacles.shape}, "
            f"{counts.shape}"
        )
    resolved = np.zeros((n_maps, k), dtype=bool)
    fps = np.zeros(n_maps, dtype=np.int64)
    _score_batch(
        np.ascontiguousarray(log_odds, dtype=np.float64),
        np.ascontiguousarray(obstacles, dtype=np.float64),
        counts,
        float(occupied),
        world.origin[0],
        world.origin[1],
        world.resolution,
        nx,
        float(tolerance),
        resolved,
        fps,
    )
    return resolved, fps


#: What the map kernels take of the world grid and the ROI grid: x0, y0, resolution, nx,
#: ny, then the ROI's centre x, y, pitch, rows and cols.
_Grids = tuple[float, float, float, int, int, float, float, float, int, int]


def _grid_scalars(world: WorldGrid, roi: RoiGrid) -> _Grids:
    """The world and ROI grids as the map kernels take them (see ``_Grids``)."""
    ny, nx = world.shape
    x0, y0 = (float(v) for v in world.origin)
    cx, cy = roi.center
    return (x0, y0, float(world.resolution), nx, ny, cx, cy, roi.pitch, roi.rows, roi.cols)


def _pose_scalars(pose: Pose) -> tuple[float, float, float, float]:
    return pose.x, pose.y, math.cos(pose.heading), math.sin(pose.heading)


def _model_scalars(config: FusionConfig, obstacle_radius: float) -> tuple[float, ...]:
    """The inverse sensor model as :func:`_fuse` takes it."""
    return (float(obstacle_radius), config.shadow_margin, config.hit, config.miss, config.clamp)


# ---------------------------------------------------------------------- kernels
# One reading touches a few hundred cells: in numpy that is ~60 calls of a few microseconds
# each, as JIT-compiled loops one call. ``cache=True`` keeps the machine code beside the
# module, so only the first import on a machine compiles.


@jit
def _footprint(
    px: float, py: float, c: float, s: float, grid: _Grids
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:  # pragma: no cover
    x0, y0, res, nx, ny, cx, cy, pitch, rows, cols = grid
    # Only the world cells under the ROI's bounding box can be in it.
    hx, hy = rows * pitch / 2.0, cols * pitch / 2.0
    xmin, xmax, ymin, ymax = np.inf, -np.inf, np.inf, -np.inf
    for bx, by in ((cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)):
        wx = bx * c - by * s + px
        wy = bx * s + by * c + py
        xmin, xmax, ymin, ymax = min(xmin, wx), max(xmax, wx), min(ymin, wy), max(ymax, wy)
    i0 = max(int(np.floor((xmin - x0) / res)), 0)
    i1 = min(int(np.ceil((xmax - x0) / res)), nx)
    j0 = max(int(np.floor((ymin - y0) / res)), 0)
    j1 = min(int(np.ceil((ymax - y0) / res)), ny)
    n = max(i1 - i0, 0) * max(j1 - j0, 0)
    cells = np.empty(n, np.int64)
    roi_cell = np.empty(n, np.int64)
    bar = np.empty((n, 2))
    k = 0
    for j in range(j0, j1):
        dy = y0 + (j + 0.5) * res - py
        for i in range(i0, i1):
            dx = x0 + (i + 0.5) * res - px
            bx = dx * c + dy * s
            by = dy * c - dx * s
            r = np.floor((bx - cx) / pitch + rows / 2.0)
            q = np.floor((by - cy) / pitch + cols / 2.0)
            if 0 <= r < rows and 0 <= q < cols:
                cells[k] = j * nx + i
                roi_cell[k] = int(r) * cols + int(q)
                bar[k, 0] = bx
                bar[k, 1] = by
                k += 1
    return cells[:k], roi_cell[:k], bar[:k]


@jit
def _in_shadow(
    points: NDArray[np.float64],
    detections: NDArray[np.float64],
    obstacle_radius: float,
    pitch: float,
    margin: float,
) -> NDArray[np.bool_]:  # pragma: no cover
    n, m = points.shape[0], detections.shape[0]
    out = np.zeros(n, np.bool_)
    if m == 0:
        return out
    r_d = np.empty(m)
    a_d = np.empty(m)
    half = np.empty(m)
    for d in range(m):
        r_d[d] = np.hypot(detections[d, 0], detections[d, 1])
        a_d[d] = np.arctan2(detections[d, 1], detections[d, 0])
        # An obstacle of radius a at range r hides the bearing cone +-(a / r); the cell
        # pitch and the margin widen it because a detection only says "somewhere in this
        # cell".
        half[d] = (obstacle_radius + 0.5 * pitch) / r_d[d] + margin
    for k in range(n):
        r_p = np.hypot(points[k, 0], points[k, 1])
        a_p = np.arctan2(points[k, 1], points[k, 0])
        for d in range(m):
            if r_p > r_d[d] + 0.5 * pitch and abs(a_p - a_d[d]) < half[d]:
                out[k] = True
                break
    return out


@jit
def _fuse(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    hits: NDArray[np.int32],
    offset: int,
    px: float,
    py: float,
    c: float,
    s: float,
    grid: _Grids,
    detections: NDArray[np.float64],
    model: tuple[float, ...],
) -> NDArray[np.int64]:  # pragma: no cover
    """One reading into the flat maps, whose cells start at ``offset`` (a batch of maps).

    ``model`` is the inverse sensor model: obstacle radius, shadow margin, hit, miss, clamp.
    """
    x0, y0, res, nx, ny, _, _, pitch, _, _ = grid
    obstacle_radius, margin, hit, miss, clamp = model
    cells, _, bar = _footprint(px, py, c, s, grid)
    m = detections.shape[0]
    held = np.empty(m, np.int64)
    n_held = 0
    for d in range(m):
        bx, by = detections[d, 0], detections[d, 1]
        i = int(np.floor((bx * c - by * s + px - x0) / res))
        j = int(np.floor((bx * s + by * c + py - y0) / res))
        if 0 <= i < nx and 0 <= j < ny:
            held[n_held] = j * nx + i
            n_held += 1
    hit_cells = np.unique(held[:n_held])
    shadow = _in_shadow(bar, detections, obstacle_radius, pitch, margin)
    out = np.empty(hit_cells.size + cells.size, np.int64)
    n = 0
    for h in hit_cells:
        v = log_odds[offset + h] + hit
        log_odds[offset + h] = min(max(v, -clamp), clamp)
        views[offset + h] += 1
        hits[offset + h] += 1
        out[n] = h
        n += 1
    for k in range(cells.size):
        cell = cells[k]
        if shadow[k] or np.any(hit_cells == cell):
            continue
        v = log_odds[offset + cell] + miss
        log_odds[offset + cell] = min(max(v, -clamp), clamp)
        views[offset + cell] += 1
        out[n] = cell
        n += 1
    return out[:n]


@jit
def _score_cells(
    log_odds: NDArray[np.float64],
    occupied: float,
    x0: float,
    y0: float,
    res: float,
    nx: int,
    obstacles: NDArray[np.float64],
    tolerance: float,
) -> tuple[NDArray[np.bool_], int, int]:  # pragma: no cover
    """score_map over the cells above ``occupied``: resolved mask, false and true positives."""
    m = obstacles.shape[0]
    resolved = np.zeros(m, np.bool_)
    fp = tp = 0
    for cell in range(log_odds.size):
        if not log_odds[cell] > occupied:
            continue
        x = x0 + (cell % nx + 0.5) * res
        y = y0 + (cell // nx + 0.5) * res
        near = False
        for o in range(m):
            if np.sqrt((x - obstacles[o, 0]) ** 2 + (y - obstacles[o, 1]) ** 2) <= tolerance:
                resolved[o] = near = True
        if near:
            tp += 1
        else:
            fp += 1
    return resolved, fp, tp


@jit
def _fuse_batch(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    hits: NDArray[np.int32],
    offsets_cells: NDArray[np.int64],
    pose: NDArray[np.float64],
    points: NDArray[np.float64],
    offsets: NDArray[np.int64],
    grid: _Grids,
    model: tuple[float, ...],
) -> None:  # pragma: no cover
    for b in range(pose.shape[0]):
        p = pose[b]
        cloud = points[offsets[b] : offsets[b + 1]]
        _fuse(log_odds, views, hits, offsets_cells[b], p[0], p[1], p[2], p[3], grid, cloud, model)


@jit
def _score_batch(
    log_odds: NDArray[np.float64],
    obstacles: NDArray[np.float64],
    counts: NDArray[np.int64],
    occupied: float,
    x0: float,
    y0: float,
    res: float,
    nx: int,
    tolerance: float,
    resolved: NDArray[np.bool_],
    fps: NDArray[np.int64],
) -> None:  # pragma: no cover
    for b in range(log_odds.shape[0]):
        k = counts[b]
        r, fp, _ = _score_cells(log_odds[b], occupied, x0, y0, res, nx, obstacles[b, :k], tolerance)
        resolved[b, :k] = r
        fps[b] = fp
