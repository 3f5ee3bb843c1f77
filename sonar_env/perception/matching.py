"""Scoring a map against the truth: occupied blobs, matched one-to-one to the poles.

A *blob* is a group of 8-connected occupied cells; its position is the log-odds-weighted
mean of its cell centres. Blobs and poles are matched one to one by optimal assignment
(Kuhn-Munkres, scipy.optimize.linear_sum_assignment) with a tolerance below half the
task's minimum pole spacing. A pole is *resolved* when it has a match; a blob with no match
is a *false positive*, unless it lies on a wall or a box (structure the scene holds, not a
pole that is not there). Below half the spacing no blob is within tolerance of two poles,
so a greedy nearest-pole pass finds the optimal assignment: the compiled batch kernel uses
it, and the tests check it against linear_sum_assignment.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from sonar_env._jit import jit
from sonar_env.perception.mapping import WorldGrid
from sonar_env.scene import Wall

#: A blob within this distance of a wall or box face is structure, not a false positive, m.
WALL_TOLERANCE = 0.05


@dataclass(frozen=True)
class MatchScore:
    """How a map's blobs match the true poles.

    Attributes:
        resolved: Per pole, whether a blob is matched to it.
        false_positives: Blobs matched to no pole and lying on no wall.
        blobs: Blob positions in the world, shape (k, 2).
        false_positive_blobs: The false positives' positions, shape (false_positives, 2).
    """

    resolved: NDArray[np.bool_]
    false_positives: int
    blobs: NDArray[np.float64]
    false_positive_blobs: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def exact(self) -> bool:
        """Every pole matched and no false positive."""
        return bool(self.resolved.all()) and self.false_positives == 0


def blobs(log_odds: NDArray[np.float64], world: WorldGrid, occupied: float) -> NDArray[np.float64]:
    """Blob positions of a map, shape (k, 2), in the order of their first cell (row-major)."""
    ny, nx = world.shape
    out = np.empty((ny * nx // 2 + 1, 2))
    k = _blobs(
        np.ascontiguousarray(log_odds, dtype=np.float64).reshape(-1),
        occupied,
        nx,
        ny,
        world.origin[0],
        world.origin[1],
        world.resolution,
        np.zeros(ny * nx, dtype=np.int32),
        np.empty(ny * nx, dtype=np.int64),
        out,
    )
    return out[:k].copy()


def match(
    blob_xy: NDArray[np.float64],
    poles: NDArray[np.float64],
    tolerance: float,
    walls: NDArray[np.float64] | None = None,
) -> MatchScore:
    """Optimal one-to-one matching of blobs to poles (linear_sum_assignment).

    Args:
        blob_xy: Blob positions, shape (k, 2).
        poles: True pole centres, shape (n, 2).
        tolerance: A blob matches a pole only within this distance, metres.
        walls: Wall segments (x0, y0, x1, y1), shape (w, 4): unmatched blobs on them are not
            false positives.

    Returns:
        The score.
    """
    b = np.asarray(blob_xy, dtype=float).reshape(-1, 2)
    p = np.asarray(poles, dtype=float).reshape(-1, 2)
    resolved = np.zeros(len(p), dtype=bool)
    matched = np.zeros(len(b), dtype=bool)
    if len(b) and len(p):
        d = np.linalg.norm(b[:, None, :] - p[None, :, :], axis=-1)
        # Pairs beyond tolerance cost more than any feasible set of matches.
        cost = np.where(d <= tolerance, d, 1e6)
        rows, cols = linear_sum_assignment(cost)
        ok = d[rows, cols] <= tolerance
        resolved[cols[ok]] = True
        matched[rows[ok]] = True
    w = np.zeros((0, 4)) if walls is None else np.asarray(walls, dtype=float).reshape(-1, 4)
    fp = [
        int(i)
        for i in np.flatnonzero(~matched)
        if _wall_distance(b[i, 0], b[i, 1], w) > WALL_TOLERANCE
    ]
    return MatchScore(resolved, len(fp), b, b[fp])


def score(
    log_odds: NDArray[np.float64],
    world: WorldGrid,
    occupied: float,
    poles: NDArray[np.float64],
    tolerance: float,
    walls: NDArray[np.float64] | None = None,
) -> MatchScore:
    """:func:`match` of the map's :func:`blobs`."""
    return match(blobs(log_odds, world, occupied), poles, tolerance, walls)


def wall_segments(walls: tuple[Wall, ...]) -> NDArray[np.float64]:
    """Scene walls as an array of segments (x0, y0, x1, y1), shape (w, 4)."""
    return np.array([[*w.start, *w.end] for w in walls], dtype=np.float64).reshape(-1, 4)


def score_batch(
    log_odds: NDArray[np.float64],
    world: WorldGrid,
    occupied: float,
    poles: NDArray[np.float64],
    counts: NDArray[np.int64],
    walls: NDArray[np.float64],
    wall_counts: NDArray[np.int64],
    tolerance: float,
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64]]:
    """The score of every map of a batch, in one compiled call.

    Args:
        log_odds: Maps, shape (B, n_cells).
        world: Their grid.
        occupied: Log-odds threshold of an occupied cell.
        poles: Pole centres padded to K per map, shape (B, K, 2).
        counts: Poles per map.
        walls: Wall segments padded to W per map, shape (B, W, 4).
        wall_counts: Walls per map.
        tolerance: Matching tolerance, metres.

    Returns:
        Resolved poles (B, K) (padding False), false positives per map (B,) and blobs per
        map (B,).
    """
    B = log_odds.shape[0]
    ny, nx = world.shape
    resolved = np.zeros(poles.shape[:2], dtype=np.bool_)
    fps = np.zeros(B, dtype=np.int64)
    nblobs = np.zeros(B, dtype=np.int64)
    _score_batch(
        log_odds,
        occupied,
        nx,
        ny,
        world.origin[0],
        world.origin[1],
        world.resolution,
        poles,
        counts,
        walls,
        wall_counts,
        tolerance,
        WALL_TOLERANCE,
        resolved,
        fps,
        nblobs,
    )
    return resolved, fps, nblobs


# ---------------------------------------------------------------------- compiled kernels
@jit
def _blobs(
    log_odds: NDArray[np.float64],
    occupied: float,
    nx: int,
    ny: int,
    x0: float,
    y0: float,
    res: float,
    label: NDArray[np.int32],
    stack: NDArray[np.int64],
    out: NDArray[np.float64],
) -> int:  # pragma: no cover (compiled)
    """8-connected components of the occupied cells; writes their centroids, returns k."""
    label[:] = 0
    k = 0
    for start in range(nx * ny):
        if label[start] != 0 or not log_odds[start] > occupied:
            continue
        k += 1
        label[start] = k
        top = 0
        stack[0] = start
        sw = 0.0
        sx = 0.0
        sy = 0.0
        while top >= 0:
            c = stack[top]
            top -= 1
            iy = c // nx
            ix = c - iy * nx
            w = log_odds[c]
            sw += w
            sx += w * (x0 + (ix + 0.5) * res)
            sy += w * (y0 + (iy + 0.5) * res)
            for dy in range(-1, 2):
                jy = iy + dy
                if jy < 0 or jy >= ny:
                    continue
                for dx in range(-1, 2):
                    jx = ix + dx
                    if jx < 0 or jx >= nx:
                        continue
                    j = jy * nx + jx
                    if label[j] == 0 and log_odds[j] > occupied:
                        label[j] = k
                        top += 1
                        stack[top] = j
        out[k - 1, 0] = sx / sw
        out[k - 1, 1] = sy / sw
    return k


@jit
def _infogain_counts(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    occupied: float,
    nx: int,
    ny: int,
    x0: float,
    y0: float,
    res: float,
    radius: float,
    out_near: NDArray[np.int64],
    out_far: NDArray[np.int64],
    out_blobs: NDArray[np.int64],
) -> None:  # pragma: no cover (compiled)
    """Per map: observed cells within ``radius`` of a blob, other observed cells, blobs."""
    n = nx * ny
    label = np.zeros(n, dtype=np.int32)
    stack = np.empty(n, dtype=np.int64)
    out = np.empty((n // 2 + 1, 2))
    r2 = radius * radius
    for b in range(log_odds.shape[0]):
        k = _blobs(log_odds[b], occupied, nx, ny, x0, y0, res, label, stack, out)
        near = 0
        far = 0
        for c in range(n):
            if views[b, c] == 0:
                continue
            iy = c // nx
            cx = x0 + (c - iy * nx + 0.5) * res
            cy = y0 + (iy + 0.5) * res
            is_near = False
            for i in range(k):
                if (cx - out[i, 0]) ** 2 + (cy - out[i, 1]) ** 2 <= r2:
                    is_near = True
                    break
            if is_near:
                near += 1
            else:
                far += 1
        out_near[b] = near
        out_far[b] = far
        out_blobs[b] = k


def infogain_counts(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    world: WorldGrid,
    occupied: float,
    radius: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Per map of a batch (B, n_cells): observed cells near a blob, other observed cells, blobs.

    "Near" is within ``radius`` of a blob's position: the neighbourhood where something may
    hide behind what was found.
    """
    ny, nx = world.shape
    B = log_odds.shape[0]
    near, far, nb = (np.zeros(B, dtype=np.int64) for _ in range(3))
    _infogain_counts(
        np.ascontiguousarray(log_odds, dtype=np.float64).reshape(B, -1),
        np.ascontiguousarray(views, dtype=np.int32).reshape(B, -1),
        occupied,
        nx,
        ny,
        world.origin[0],
        world.origin[1],
        world.resolution,
        radius,
        near,
        far,
        nb,
    )
    return near, far, nb


@jit
def _segment_distance(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:  # pragma: no cover (compiled)
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / n2 if n2 > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return (ex * ex + ey * ey) ** 0.5


@jit
def _wall_distance(px: float, py: float, walls: NDArray[np.float64]) -> float:  # pragma: no cover
    best = np.inf
    for i in range(walls.shape[0]):
        d = _segment_distance(px, py, walls[i, 0], walls[i, 1], walls[i, 2], walls[i, 3])
        best = min(best, d)
    return best


@jit
def _score_batch(
    log_odds: NDArray[np.float64],
    occupied: float,
    nx: int,
    ny: int,
    x0: float,
    y0: float,
    res: float,
    poles: NDArray[np.float64],
    counts: NDArray[np.int64],
    walls: NDArray[np.float64],
    wall_counts: NDArray[np.int64],
    tolerance: float,
    wall_tolerance: float,
    resolved: NDArray[np.bool_],
    fps: NDArray[np.int64],
    nblobs: NDArray[np.int64],
) -> None:  # pragma: no cover (compiled)
    n = nx * ny
    label = np.zeros(n, dtype=np.int32)
    stack = np.empty(n, dtype=np.int64)
    out = np.empty((n // 2 + 1, 2))
    for b in range(log_odds.shape[0]):
        k = _blobs(log_odds[b], occupied, nx, ny, x0, y0, res, label, stack, out)
        nblobs[b] = k
        m = counts[b]
        wb = walls[b, : wall_counts[b]]
        # Tolerance below half the spacing: each blob is within reach of at most one pole,
        # so each pole takes its nearest blob in reach (the optimal assignment).
        taken = np.zeros(k, dtype=np.bool_)
        for j in range(m):
            best = -1
            bd = tolerance
            for i in range(k):
                if taken[i]:
                    continue
                d = ((out[i, 0] - poles[b, j, 0]) ** 2 + (out[i, 1] - poles[b, j, 1]) ** 2) ** 0.5
                if d <= bd:
                    bd = d
                    best = i
            if best >= 0:
                taken[best] = True
                resolved[b, j] = True
        fp = 0
        for i in range(k):
            if not taken[i] and _wall_distance(out[i, 0], out[i, 1], wb) > wall_tolerance:
                fp += 1
        fps[b] = fp
