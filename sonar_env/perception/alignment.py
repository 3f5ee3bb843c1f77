"""Scan-to-map alignment: correct the odometry pose of a reading before it is fused.

With odometry noise the believed pose drifts from the true one, and a reading fused at the
believed pose smears the map: 2 degrees of heading error move a pole 0.6 m ahead by 2 cm,
most of the scoring tolerance. :func:`align_points` first runs a coarse correlative search
of the reading's detections against the world points of earlier detections (a window wide
enough for a 3-sigma heading error, where nearest-neighbour pairing alone would pair with
the wrong pole), then point-to-point ICP (Besl & McKay 1992) from the best candidate,
linearised and solved with a Gaussian prior on the correction (damped Gauss-Newton,
repeated), so that an uninformative reading keeps the odometry.

It works on points, below the map's 2.5 cm cell. A correlative search over the occupancy
grid (Olson 2009, "Real-time correlative scan matching") was tried first and held only
the cell's precision: with 1 cm / 2 deg odometry noise and an orbit plan over 40 scenes,
0.60 exact maps against 0.63 with points, and 0.15 without alignment.

The prior and the search window follow the odometry's own error per move
(:meth:`PointAlignmentConfig.for_odometry`: the defaults are for 1 cm / 2 deg, and scale
with the robot's odometry spec), wider than it, and widen with the moves made since the
pose was last corrected (``moves``). The prior is centred on the previous *estimate*
composed with the commanded motion, so its error is that estimate's error plus the random
walk of every move since (std growing as the square root of the moves). A fixed prior is
too narrow for noisy odometry and too wide for good odometry, where a wide search pairs a
reading with the wrong pole of a cluster. Against the fixed prior it replaced (1.5 cm /
3 deg a move, a window of 2 cm / 8 deg), the shipped PPO's exact maps on the cluster test
split, whose odometry noise is drawn per episode, went from 0.700 to 0.737 (300 episodes,
seed 4242). At 1 cm / 2 deg it is no better: 0.752 of shadowed poles resolved, against
0.761 for the fixed prior run live and 0.735 replayed on the same actions
(``examples/pose_noise_ceiling.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from sonar_env._jit import jit
from sonar_env.geometry import Pose, wrap_angle


@dataclass(frozen=True)
class PointAlignmentConfig:
    """The matching gate, the prior and the iterations of :func:`align_points`.

    Attributes:
        search_xy: Half-width of the coarse translation search, metres.
        search_heading: Half-width of the coarse heading search, radians.
        search_sigma: Std of the Gaussian kernel the coarse search scores a pairing with, m.
        gate: A detection is paired with the nearest earlier point within this distance, m.
        sigma_point: Std of a detection's position error, metres (weighs the data).
        sigma_xy: Prior std of the odometry's translation error per move, metres.
        sigma_heading: Prior std of its heading error per move, radians.
        iterations: Gauss-Newton steps (pairs are re-found after each).
        min_pairs: Readings with fewer paired detections keep the odometry pose.
        max_search_xy: The translation search's half-width once widened for several moves
            since the last correction, at most, metres.
        max_search_heading: The heading search's half-width so widened, at most, radians.
        odometry_xy: The odometry translation error per move (std, metres) the fields
            above are for: :meth:`for_odometry` scales them to another.
        odometry_heading: The odometry heading error per move (std, radians) they are for.
        min_scale: :meth:`for_odometry` scales by no less than this (near-exact odometry
            still gets a window of a few millimetres and tenths of a degree).
    """

    search_xy: float = 0.03
    search_heading: float = math.radians(12.0)
    search_sigma: float = 0.02
    gate: float = 0.03
    sigma_point: float = 0.008
    sigma_xy: float = 0.02
    sigma_heading: float = math.radians(5.0)
    iterations: int = 6
    min_pairs: int = 1
    max_search_xy: float = 0.05
    max_search_heading: float = math.radians(20.0)
    odometry_xy: float = 0.01
    odometry_heading: float = math.radians(2.0)
    min_scale: float = 0.2

    def __post_init__(self) -> None:
        for name in (
            "search_xy",
            "search_heading",
            "search_sigma",
            "gate",
            "sigma_point",
            "sigma_xy",
            "sigma_heading",
            "max_search_xy",
            "max_search_heading",
            "odometry_xy",
            "odometry_heading",
            "min_scale",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(
                    f"PointAlignmentConfig.{name} must be positive, got {getattr(self, name)}"
                )
        if self.iterations < 1 or self.min_pairs < 1:
            raise ValueError("PointAlignmentConfig.iterations and min_pairs must be >= 1")

    def for_odometry(self, sigma_xy: float, sigma_heading: float) -> PointAlignmentConfig:
        """The config for odometry with these errors per move.

        The translation prior, window and cap scale by ``sigma_xy / odometry_xy``, the
        heading ones by ``sigma_heading / odometry_heading``, each by at least
        ``min_scale``. Call it on a base config: the result's ``odometry_*`` are the
        floored errors, so a second call floors again.

        Args:
            sigma_xy: Translation error per move (std), metres.
            sigma_heading: Heading error per move (std), radians.

        Returns:
            The scaled config; ``self`` when the errors are its own ``odometry_*``.

        Raises:
            ValueError: If an error is negative.
        """
        if sigma_xy < 0 or sigma_heading < 0:
            raise ValueError(
                f"odometry errors must be >= 0, got {sigma_xy} m and {sigma_heading} rad"
            )
        fx = max(sigma_xy / self.odometry_xy, self.min_scale)
        fh = max(sigma_heading / self.odometry_heading, self.min_scale)
        if fx == 1.0 and fh == 1.0:
            return self
        return replace(
            self,
            search_xy=self.search_xy * fx,
            sigma_xy=self.sigma_xy * fx,
            max_search_xy=self.max_search_xy * fx,
            search_heading=self.search_heading * fh,
            sigma_heading=self.sigma_heading * fh,
            max_search_heading=self.max_search_heading * fh,
            odometry_xy=self.odometry_xy * fx,
            odometry_heading=self.odometry_heading * fh,
        )

    def widened(self, moves: int) -> PointAlignmentConfig:
        """The config for a reading ``moves`` moves after the pose was last corrected.

        The prior's stds grow as ``sqrt(moves)`` (a random walk), and the search window
        with them up to ``max_search_xy`` and ``max_search_heading``.

        Args:
            moves: Moves since the last correction (0 for a reading with no move since).

        Returns:
            The widened config; ``self`` for one move or fewer.
        """
        if moves <= 1:
            return self
        f = math.sqrt(moves)
        return replace(
            self,
            sigma_xy=self.sigma_xy * f,
            sigma_heading=self.sigma_heading * f,
            search_xy=max(self.search_xy, min(self.search_xy * f, self.max_search_xy)),
            search_heading=max(
                self.search_heading, min(self.search_heading * f, self.max_search_heading)
            ),
        )


_DEFAULT = PointAlignmentConfig()


@lru_cache(maxsize=512)
def _widened(config: PointAlignmentConfig, moves: int) -> PointAlignmentConfig:
    # A frozen config and a move count give one widened config: built once, not per
    # reading (a dataclass replace per sub-env and step, issue 25).
    return config.widened(moves)


def align_points(
    pose: Pose,
    detections: NDArray[np.float64],
    points: NDArray[np.float64],
    config: PointAlignmentConfig | None = None,
    moves: int = 1,
) -> Pose:
    """The pose that best lays ``detections`` over earlier detections ``points``.

    Args:
        pose: The odometry (believed) pose of the reading.
        detections: The reading's detections in the bar frame, shape (k, 2).
        points: World positions of earlier detections, shape (m, 2).
        config: Gate, prior and iterations (None: the defaults, for 1 cm / 2 deg a move).
        moves: Moves since the pose was last corrected (``PointAlignmentConfig.widened``).

    Returns:
        The corrected pose; ``pose`` itself (the same object) when too few detections pair
        with a point.
    """
    c = _widened(config or _DEFAULT, moves)
    d = np.ascontiguousarray(detections, dtype=np.float64).reshape(-1, 2)
    q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    if len(d) == 0 or len(q) == 0:
        return pose
    x, y, h = _coarse(
        pose.x,
        pose.y,
        pose.heading,
        d,
        q,
        c.search_xy,
        c.search_heading,
        c.search_sigma,
        c.sigma_xy,
        c.sigma_heading,
    )
    out = _icp(
        x,
        y,
        h,
        pose.x,
        pose.y,
        pose.heading,
        d,
        q,
        c.gate,
        c.sigma_point,
        c.sigma_xy,
        c.sigma_heading,
        c.iterations,
        c.min_pairs,
    )
    if out[3] == 0.0:
        return pose
    return Pose(float(out[0]), float(out[1]), wrap_angle(float(out[2])))


@jit
def _coarse(
    px: float,
    py: float,
    ph: float,
    det: NDArray[np.float64],
    pts: NDArray[np.float64],
    wxy: float,
    wh: float,
    sigma: float,
    sigma_xy: float,
    sigma_h: float,
) -> tuple[float, float, float]:  # pragma: no cover (compiled)
    """The best pose of a grid over the window: kernel-scored pairings minus the prior."""
    nt = 2
    sxy = wxy / nt
    sh = math.radians(0.5)
    nh = round(wh / sh)
    inv = 1.0 / (2.0 * sigma * sigma)
    bx, by, bh = px, py, ph
    best = -1e300
    m = pts.shape[0]
    side = 2 * nt + 1
    scores = np.empty(side * side)
    cand = np.empty(m, dtype=np.int64)
    # Every translated position is within sqrt(2) wxy of the untranslated one: a point
    # farther from that than the nearest one is by twice this (and a margin far above
    # rounding) is nearest to none of them, and is left out of their scans (issue 25).
    reach = 2.0 * math.sqrt(2.0) * wxy + 1e-9
    for ih in range(-nh, nh + 1):
        dh = ih * sh
        c = math.cos(ph + dh)
        s = math.sin(ph + dh)
        scores[:] = 0.0
        for k in range(det.shape[0]):
            if m == 0:
                break
            cx = px + c * det[k, 0] - s * det[k, 1]
            cy = py + s * det[k, 0] + c * det[k, 1]
            near = math.inf
            for j in range(m):
                near = min(near, math.sqrt((pts[j, 0] - cx) ** 2 + (pts[j, 1] - cy) ** 2))
            n_cand = 0
            for j in range(m):
                if math.sqrt((pts[j, 0] - cx) ** 2 + (pts[j, 1] - cy) ** 2) <= near + reach:
                    cand[n_cand] = j
                    n_cand += 1
            t = 0
            for ix in range(-nt, nt + 1):
                for iy in range(-nt, nt + 1):
                    dx = ix * sxy
                    dy = iy * sxy
                    wx = px + dx + c * det[k, 0] - s * det[k, 1]
                    wy = py + dy + s * det[k, 0] + c * det[k, 1]
                    # The best kernel value is the nearest point's: exp is monotone, so
                    # one exp of the least squared distance, not one per point.
                    nearest = math.inf
                    for q in range(n_cand):
                        j = cand[q]
                        nearest = min(nearest, (pts[j, 0] - wx) ** 2 + (pts[j, 1] - wy) ** 2)
                    # Summed over the detections in their order, as a score per pose.
                    scores[t] += max(0.0, math.exp(-nearest * inv))
                    t += 1
        t = 0
        for ix in range(-nt, nt + 1):
            for iy in range(-nt, nt + 1):
                dx = ix * sxy
                dy = iy * sxy
                # Unit weight per detection against the prior's log-density.
                score = scores[t] - 0.5 * (
                    (dx * dx + dy * dy) / (sigma_xy * sigma_xy) + dh * dh / (sigma_h * sigma_h)
                )
                t += 1
                if score > best:
                    best = score
                    bx, by, bh = px + dx, py + dy, ph + dh
    return bx, by, bh


@jit
def _icp(
    x0: float,
    y0: float,
    h0: float,
    px: float,
    py: float,
    ph: float,
    det: NDArray[np.float64],
    pts: NDArray[np.float64],
    gate: float,
    sigma_point: float,
    sigma_xy: float,
    sigma_h: float,
    iterations: int,
    min_pairs: int,
) -> NDArray[np.float64]:  # pragma: no cover (compiled)
    """Damped Gauss-Newton ICP in (x, y, heading); returns (x, y, heading, converged).

    It starts from (x0, y0, h0); the prior is centred on the odometry (px, py, ph).
    """
    x, y, h = x0, y0, h0
    wd = 1.0 / (sigma_point * sigma_point)
    g2 = gate * gate
    ok = 0.0
    for _ in range(iterations):
        c = math.cos(h)
        s = math.sin(h)
        # Normal equations of the data term plus the prior on (x, y, h) - odometry.
        A = np.zeros((3, 3))
        b = np.zeros(3)
        A[0, 0] = 1.0 / (sigma_xy * sigma_xy)
        A[1, 1] = A[0, 0]
        A[2, 2] = 1.0 / (sigma_h * sigma_h)
        b[0] = -A[0, 0] * (x - px)
        b[1] = -A[1, 1] * (y - py)
        b[2] = -A[2, 2] * (h - ph)
        pairs = 0
        for k in range(det.shape[0]):
            rx = c * det[k, 0] - s * det[k, 1]
            ry = s * det[k, 0] + c * det[k, 1]
            wx = x + rx
            wy = y + ry
            best = g2
            bi = -1
            for j in range(pts.shape[0]):
                dd = (pts[j, 0] - wx) ** 2 + (pts[j, 1] - wy) ** 2
                if dd < best:
                    best = dd
                    bi = j
            if bi < 0:
                continue
            pairs += 1
            ex = pts[bi, 0] - wx
            ey = pts[bi, 1] - wy
            # d(world point)/d(x, y, h) = (1, 0, -ry), (0, 1, rx).
            A[0, 0] += wd
            A[1, 1] += wd
            A[0, 2] += -wd * ry
            A[1, 2] += wd * rx
            A[2, 2] += wd * (ry * ry + rx * rx)
            b[0] += wd * ex
            b[1] += wd * ey
            b[2] += wd * (-ry * ex + rx * ey)
        if pairs < min_pairs:
            break
        A[2, 0] = A[0, 2]
        A[2, 1] = A[1, 2]
        step = np.linalg.solve(A, b)
        x += step[0]
        y += step[1]
        h += step[2]
        ok = 1.0
    out = np.empty(4)
    out[0] = x
    out[1] = y
    out[2] = h
    out[3] = ok
    return out
