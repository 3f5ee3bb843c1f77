"""What a v1 policy can read from an observation: the egocentric map, its blobs and footprints.

The v1 observation is a 64 x 64 window of the fused map in the bar's frame (rows: x from
0.4 m behind to 1.2 m ahead; columns: y from 0.8 m left to 0.8 m right; 2.5 cm cells).
Everything here is a function of that window alone, so the baselines that use it run
unchanged on the board: no pose prior, no ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from sonar_env.envs.active_mapping import (
    EGO_BEHIND,
    EGO_CELLS,
    EGO_RESOLUTION,
    MIN_POLE_DISTANCE,
)
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import FusionConfig
from sonar_env.robot import Command, target_pose
from sonar_env.tasks import V1_ROI

#: Cells outside the world read 255 in both images.
OFF_WORLD = 255
#: One view of a cell reads 17 in "observed" (views x 17, saturating at 15 views).
ONE_VIEW = 17

# Bar-frame coordinates of each window cell's centre, (64, 64) each.
_R, _C = np.meshgrid(np.arange(EGO_CELLS), np.arange(EGO_CELLS), indexing="ij")
CELL_X = (_R + 0.5) * EGO_RESOLUTION - EGO_BEHIND
CELL_Y = EGO_CELLS * EGO_RESOLUTION / 2 - (_C + 0.5) * EGO_RESOLUTION


def occupied_level(threshold: float = FusionConfig().occupied) -> int:
    """The "occupancy" byte above which the map calls a cell occupied (log-odds > threshold)."""
    return int(np.rint(255.0 / (1.0 + math.exp(-threshold))))


@dataclass(frozen=True)
class Blob:
    """A connected group of occupied cells in the window, in the bar frame (metres)."""

    x: float
    y: float
    cells: int

    @property
    def range(self) -> float:
        """Distance from the bar's centre, metres."""
        return math.hypot(self.x, self.y)

    @property
    def bearing(self) -> float:
        """Bearing from the bar's heading, radians (positive: to the left)."""
        return math.atan2(self.y, self.x)


@dataclass(frozen=True)
class EgoMap:
    """One observation's window, decoded.

    Attributes:
        occupancy: Occupancy probability bytes, (64, 64).
        views: Views of each cell (0 to 15), (64, 64).
        inside: Cells on the world's floor, (64, 64).
        occupied: Cells the map calls occupied, (64, 64).
    """

    occupancy: NDArray[np.uint8]
    views: NDArray[np.int64]
    inside: NDArray[np.bool_]
    occupied: NDArray[np.bool_]

    @classmethod
    def from_obs(cls, obs: dict[str, NDArray[Any]]) -> EgoMap:
        """Decode an observation of SonarMapping-v1 (one env, not a batch).

        Raises:
            ValueError: If the observation is not a single v1 observation.
        """
        occ = np.asarray(obs["occupancy"])
        seen = np.asarray(obs["observed"])
        if occ.shape[-2:] != (EGO_CELLS, EGO_CELLS) or occ.size != EGO_CELLS * EGO_CELLS:
            raise ValueError(
                f"expected one SonarMapping-v1 observation (1, {EGO_CELLS}, {EGO_CELLS}), "
                f"got occupancy of shape {occ.shape}: pass one env's observation"
            )
        occ = occ.reshape(EGO_CELLS, EGO_CELLS)
        seen = seen.reshape(EGO_CELLS, EGO_CELLS)
        inside = seen != OFF_WORLD
        views = np.where(inside, seen.astype(np.int64) // ONE_VIEW, 0)
        occupied = inside & (occ > occupied_level())
        return cls(occ, views, inside, occupied)

    @property
    def unknown(self) -> NDArray[np.bool_]:
        """Cells on the floor never observed."""
        return self.inside & (self.views == 0)

    def blobs(self, min_cells: int = 1) -> list[Blob]:
        """Connected (8-neighbour) groups of occupied cells, nearest first."""
        labels, n = ndimage.label(self.occupied, structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            return []
        idx = np.arange(1, n + 1)
        weight = self.occupancy.astype(float)
        xs = ndimage.sum(weight * CELL_X, labels, idx) / ndimage.sum(weight, labels, idx)
        ys = ndimage.sum(weight * CELL_Y, labels, idx) / ndimage.sum(weight, labels, idx)
        counts = ndimage.sum(np.ones_like(weight), labels, idx)
        out = [
            Blob(float(x), float(y), int(c))
            for x, y, c in zip(xs, ys, counts, strict=True)
            if c >= min_cells
        ]
        return sorted(out, key=lambda b: b.range)

    def fresh(self) -> bool:
        """Whether this looks like an episode's first observation (one reading, at most).

        Lets a stateful baseline notice a new episode when its caller passes no
        ``episode_start``: after reset every cell has at most one view and the views cover
        about one footprint.
        """
        return int(self.views.max(initial=0)) <= 1 and int((self.views > 0).sum()) <= 260


def near_mask(blobs: list[Blob], radius: float) -> NDArray[np.bool_]:
    """Window cells within ``radius`` of any blob's centre."""
    mask = np.zeros((EGO_CELLS, EGO_CELLS), dtype=bool)
    for b in blobs:
        mask |= (CELL_X - b.x) ** 2 + (CELL_Y - b.y) ** 2 <= radius**2
    return mask


def behind_mask(blobs: list[Blob], depth: float, width: float = 0.05) -> NDArray[np.bool_]:
    """Window cells up to ``depth`` behind a blob as seen from the bar (its acoustic shadow)."""
    mask = np.zeros((EGO_CELLS, EGO_CELLS), dtype=bool)
    for b in blobs:
        r = max(b.range, 1e-6)
        ux, uy = b.x / r, b.y / r
        along = (CELL_X - b.x) * ux + (CELL_Y - b.y) * uy
        across = np.abs(-(CELL_X - b.x) * uy + (CELL_Y - b.y) * ux)
        mask |= (along > 0.0) & (along <= depth) & (across <= width)
    return mask


@dataclass(frozen=True)
class Footprint:
    """Where a reading from a pose would look, in the current bar frame.

    Attributes:
        pose: The commanded pose, in the current bar frame.
        cells: Flat window indices the ROI covers from there (unique).
        cell_xy: Their centres, (k, 2), current bar frame.
        length: Path length from the current pose, metres.
    """

    pose: Pose
    cells: NDArray[np.int64]
    cell_xy: NDArray[np.float64]
    length: float


def _footprint(pose: Pose, length: float) -> Footprint:
    pts = np.asarray(V1_ROI.centers, dtype=float)
    c, s = math.cos(pose.heading), math.sin(pose.heading)
    x = pose.x + c * pts[:, 0] - s * pts[:, 1]
    y = pose.y + s * pts[:, 0] + c * pts[:, 1]
    r = np.floor((x + EGO_BEHIND) / EGO_RESOLUTION).astype(np.int64)
    col = np.floor((EGO_CELLS * EGO_RESOLUTION / 2 - y) / EGO_RESOLUTION).astype(np.int64)
    ok = (r >= 0) & (r < EGO_CELLS) & (col >= 0) & (col < EGO_CELLS)
    cells = np.unique(r[ok] * EGO_CELLS + col[ok])
    xy = np.stack([CELL_X.reshape(-1)[cells], CELL_Y.reshape(-1)[cells]], axis=1)
    return Footprint(pose, cells, xy, length)


@cache
def footprints(action: int, repeats: int) -> tuple[Footprint, ...]:
    """The footprints after 1..``repeats`` times ``action`` from the current pose (cached)."""
    pose, length, out = Pose(), 0.0, []
    for _ in range(repeats):
        nxt = target_pose(pose, action)
        length += math.hypot(nxt.x - pose.x, nxt.y - pose.y)
        pose = nxt
        out.append(_footprint(pose, length))
    return tuple(out)


def visible(fp: Footprint, blobs: list[Blob], radius: float = 0.02) -> NDArray[np.bool_]:
    """Which of a footprint's cells no blob hides from the footprint's pose (a ray test)."""
    ok = np.ones(len(fp.cells), dtype=bool)
    if not blobs:
        return ok
    sx, sy = fp.pose.x, fp.pose.y
    dx, dy = fp.cell_xy[:, 0] - sx, fp.cell_xy[:, 1] - sy
    d2 = np.maximum(dx * dx + dy * dy, 1e-12)
    for b in blobs:
        t = ((b.x - sx) * dx + (b.y - sy) * dy) / d2
        px, py = sx + t * dx - b.x, sy + t * dy - b.y
        ok &= ~((t > 0.0) & (t < 1.0 - 1e-9) & (px * px + py * py <= radius * radius))
    return ok


def reachable(pose: Pose, ego: EgoMap, blobs: list[Blob]) -> bool:
    """Whether the bar may stand at ``pose`` as far as the map knows (floor, pole distance)."""
    r = math.floor((pose.x + EGO_BEHIND) / EGO_RESOLUTION)
    c = math.floor((EGO_CELLS * EGO_RESOLUTION / 2 - pose.y) / EGO_RESOLUTION)
    if not (0 <= r < EGO_CELLS and 0 <= c < EGO_CELLS) or not ego.inside[r, c]:
        return False
    # Walls and boxes are on the map as occupied cells too: keep the wall margin from them.
    near_wall = (CELL_X - pose.x) ** 2 + (CELL_Y - pose.y) ** 2 <= 0.15**2
    if (near_wall & ego.occupied).any() or (near_wall & ~ego.inside).any():
        return False
    return all(math.hypot(b.x - pose.x, b.y - pose.y) >= MIN_POLE_DISTANCE for b in blobs)


MOVES_V1 = tuple(int(a) for a in Command if a > Command.ACQUIRE)
