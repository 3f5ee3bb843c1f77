"""A privileged teacher for SonarMapping-v1: it reads the simulator's ground truth.

The expert is not a baseline and never runs on a board: it knows where every pole is and
which of them the map has not resolved yet, and it plans its next view from that. It
measures a task's ceiling: what a policy that looked exactly where the shadowed poles hide
would score with this sensor, this fusion and this odometry (`sonar-env evaluate --env v1
--policy expert`). A learned policy far below it has more to learn; a task where it fails
too is limited by the sensing, not by the policy. It was also tried as a teacher for
behaviour cloning and DAgger ("learning by cheating", Chen et al., CoRL 2019): see
docs/agents.md for why the student fell short.

What it knows is limited to what a student could infer, as far as that goes ("the
imitation gap"): it is privileged only about poles near what the map has already found
(within :data:`FOUND_RADIUS` of a blob), which is where a shadowed pole hides. Anywhere
else it explores as an observer would, towards the unobserved cells of the map. The plan,
at every step, over the 13 moves of :class:`~sonar_env.robot.Command`:

1. STOP once every pole is resolved, or when nothing is left to find nearby and no move
   observes anything new.
2. With an unresolved pole near a blob: the move whose pose sees the most such poles, a
   pole counting when its centre lies in the field of view and the occlusion labeller
   does not call it shadowed from there; among equals, the one whose viewing directions
   of those poles are newest (a pole missed from one direction is looked at from
   another), then the shortest. When no single move sees one, the first move of the best
   two-move sequence; when no two moves do, the move that best faces the nearest one.
3. Otherwise (poles remain, none near a blob): the move whose field of view covers the
   most map cells no reading has covered; while the map holds no blob at all, counting
   first those in the sector where the task draws its first cluster (an observer knows
   the task; a policy learns it).

Every pose is planned from the true pose with the commanded relative motion, the way the
env executes it (odometry noise aside).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.deprecation import deprecated_aliases
from sonar_env.geometry import Pose
from sonar_env.robot import V1_PIVOTS, Command, target_pose

#: The moves (every action but STOP and ACQUIRE).
MOVES = tuple(int(a) for a in Command if a > Command.ACQUIRE)
#: Viewing directions closer than this to one already used add nothing new, radians.
NEW_DIRECTION = math.radians(20.0)
#: A pole within this distance of a blob of the map counts as found, metres: the cluster
#: radius of the tasks (0.13 m) twice, the planted shadow depth (<= 0.14 m) with margin.
FOUND_RADIUS = 0.30
#: Exploration stops when no move would cover this many unobserved map cells.
MIN_NEW_CELLS = 8


class PrivilegedExpert:
    """Plans each action of a v1 env from its ground truth (see the module docstring).

    Args:
        margin: Distance inside the field of view's edges a pole's centre must be, metres.
    """

    name = "expert"

    def __init__(self, margin: float = 0.01) -> None:
        self.margin = margin
        self._views: list[list[float]] = []
        self._last: Pose | None = None
        self._prior_cells: NDArray[np.bool_] | None = None
        self._episode: object = None  # the layout of the episode the state above is for
        self._step = 0

    def act(self, env: Any) -> int:
        """The next action for ``env`` (the unwrapped single env, mid-episode)."""
        # A new episode: forget the directions used and the sector. Keyed on the layout
        # and on the step count going back, not on step 0: the first call of an episode
        # may come after its first step (a student drove, or one expert serves several envs).
        if env.layout is not self._episode or env.steps < self._step:
            self._episode = env.layout
            self._views = [[] for _ in env.scene.cylinders]
            self._last = None
            self._prior_cells = None
        self._step = env.steps
        score = env.score()
        todo = np.flatnonzero(~score.resolved)
        centers = env.scene.centers
        if self._last != env.true_pose:
            # Where the last reading was taken: the directions it looked at its poles from
            # (whoever chose the move, the expert or a student being corrected).
            self._last = q = env.true_pose
            for k in self._seen(env, q, np.arange(len(centers)), centers):
                self._views[k].append(math.atan2(q.y - centers[k, 1], q.x - centers[k, 0]))
        if len(todo) == 0:
            return int(Command.STOP)
        found = score.blobs
        if len(found):
            near = np.min(
                np.hypot(
                    centers[todo, 0, None] - found[None, :, 0],
                    centers[todo, 1, None] - found[None, :, 1],
                ),
                axis=1,
            )
            todo = todo[near <= FOUND_RADIUS]
        else:
            todo = todo[:0]
        if len(todo) == 0:
            return self._explore(env, first=not len(found))
        best: tuple[float, ...] | None = None
        best_action = -1
        poses: dict[int, Pose] = {}
        for a in MOVES:
            q = self._reached(env, env.pose, env.true_pose, a)
            if q is None:
                continue
            poses[a] = q
            seen = self._seen(env, q, todo, centers)
            if not len(seen):
                continue
            novelty = sum(self._novelty(k, q, centers) for k in seen)
            if novelty == 0.0:
                continue  # seen from there already, and still unresolved: look elsewhere
            key = (len(seen), novelty, -_cost(a))
            if best is None or key > best:
                best, best_action = key, a
        if best_action >= 0:
            return best_action
        # Two moves ahead: the first move of the sequence that sees the most.
        best2 = (0, 0.0)
        for a, q in poses.items():
            believed = target_pose(env.pose, a)
            for b in MOVES:
                q2 = self._reached(env, believed, q, b)
                if q2 is None:
                    continue
                seen = self._seen(env, q2, todo, centers)
                if not seen or sum(self._novelty(k, q2, centers) for k in seen) == 0.0:
                    continue
                key2 = (len(seen), -_cost(a) - _cost(b))
                if key2 > best2:
                    best2, best_action = key2, a
        if best_action >= 0:
            return best_action
        if not poses:
            return int(Command.STOP)
        return self._approach(poses, todo, centers)

    def _explore(self, env: Any, first: bool = False) -> int:
        """The move covering the most unobserved map cells (STOP when none covers enough).

        ``first`` (nothing found yet): cells where the task draws its first cluster
        (:meth:`_prior`) count first. With no such preference both turns uncover as much,
        and turning one way round until the step limit misses a cluster on the other side
        of the start heading. Once something is found the sector has served: chasing its
        last unseen cells would cost the rest of a multi-cluster episode.
        """
        views = env.map.views.reshape(-1)
        prior = self._prior(env) if first else None
        best: tuple[float, ...] | None = None
        best_action = int(Command.STOP)
        for a in MOVES:
            q = self._reached(env, env.pose, env.true_pose, a)
            if q is None:
                continue
            cells = np.unique(env.map.footprint(target_pose(env.pose, a))[0])
            unseen = cells[views[cells] == 0]
            if len(unseen) < MIN_NEW_CELLS:
                continue
            in_sector = 0 if prior is None else int(np.count_nonzero(prior[unseen]))
            key = (in_sector, len(unseen), -_cost(a))
            if best is None or key > best:
                best, best_action = key, a
        return best_action

    def _prior(self, env: Any) -> NDArray[np.bool_]:
        """Per map cell, whether it lies where the task draws its first cluster's centre.

        The sector of ``LayoutConfig.cluster_range`` and ``cluster_bearing_deg`` about the
        start pose, widened by the cluster radius: an observer knows it from the task, as a
        policy learns it. It holds the planted occluder; the pole it hides may lie up to a
        shadow depth beyond. It is not clipped to a room's walls, and with a start pose or
        scene given by ``reset(options=...)`` it is laid about that start all the same.
        """
        if self._prior_cells is None:
            lay, start = env.config.layout, env.layout.start
            centers = env.world.centers  # (ny, nx, 2), the map's cell order
            dx, dy = centers[..., 0] - start.x, centers[..., 1] - start.y
            r = np.hypot(dx, dy)
            off = np.abs(
                np.remainder(np.arctan2(dy, dx) - start.heading + np.pi, 2 * np.pi) - np.pi
            )
            lo, hi = lay.cluster_range
            reach = lay.cluster_radius
            wide = math.radians(lay.cluster_bearing_deg) + np.arcsin(
                np.minimum(reach / np.maximum(r, reach), 1.0)
            )
            self._prior_cells = ((r >= lo - reach) & (r <= hi + reach) & (off <= wide)).reshape(-1)
        return self._prior_cells

    def _novelty(self, k: int, q: Pose, centers: NDArray[np.float64]) -> float:
        bearing = math.atan2(q.y - centers[k, 1], q.x - centers[k, 0])
        used = self._views[k]
        if not used:
            return 1.0
        gap = min(abs(math.remainder(bearing - u, math.tau)) for u in used)
        return min(gap / NEW_DIRECTION, 1.0)

    @staticmethod
    def _reached(env: Any, believed: Pose, true: Pose, action: int) -> Pose | None:
        target = target_pose(believed, action)
        q = true.compose(*believed.relative(target))
        if not env.allowed(q):
            return None
        return q

    def _seen(
        self, env: Any, q: Pose, todo: NDArray[np.int64], centers: NDArray[np.float64]
    ) -> list[int]:
        roi = env.roi
        half = roi.cols * roi.pitch / 2 - self.margin
        depth = roi.rows * roi.pitch / 2 - self.margin
        cx, cy = roi.center
        c, s = math.cos(q.heading), math.sin(q.heading)
        inside = []
        for k in todo:
            dx, dy = centers[k, 0] - q.x, centers[k, 1] - q.y
            bx, by = c * dx + s * dy, -s * dx + c * dy
            if abs(bx - cx) <= depth and abs(by - cy) <= half:
                inside.append(int(k))
        if not inside:
            return []
        shadowed = env.labeller.shadowed(env.scene, q)
        return [k for k in inside if not shadowed[k]]

    @staticmethod
    def _approach(
        poses: dict[int, Pose], todo: NDArray[np.int64], centers: NDArray[np.float64]
    ) -> int:
        def miss(q: Pose) -> float:
            d = np.hypot(centers[todo, 0] - q.x, centers[todo, 1] - q.y)
            k = int(todo[int(np.argmin(d))])
            dx, dy = centers[k, 0] - q.x, centers[k, 1] - q.y
            off = abs(math.remainder(math.atan2(dy, dx) - q.heading, math.tau))
            return off + abs(math.hypot(dx, dy) - V1_PIVOTS[1])

        return min(poses, key=lambda a: (miss(poses[a]), _cost(a)))


def _cost(action: int) -> float:
    """A move's length on the floor, metres (a turn counts 2 cm): ties go to short moves."""
    a = Command(action)
    if a.name.startswith("ORBIT"):
        k = (a - Command.ORBIT_LEFT_NEAR) // 2
        return V1_PIVOTS[k] * math.radians(15.0)
    if a.name.startswith("TURN"):
        return 0.02
    return 0.10


# ---------------------------------------------------------------------- v2: a planner
#: A false positive within this distance of one looked at before is the same ghost, metres.
GHOST_SAME = 0.05
#: Readings from distinct directions after which a ghost that stays is given up.
GHOST_VIEWS = 3
#: Every move as a rigid motion in the bar's frame (dx, dy, dheading): ``target_pose`` of
#: the origin, so a batch of poses composes with it at once.
_RELATIVE = {a: target_pose(Pose(), a) for a in MOVES}


class PlannerExpert:
    """The privileged planner of SonarMapping-v2 (issue 22): a ceiling that is the sensor's.

    It knows every pole and reads the simulator through the env's public methods
    (``score``, ``in_view``, ``shadowed_from``, ``allowed_positions``). At every step, from
    its *estimated* pose (``env.pose``, what the robot believes; it re-plans each step, so
    odometry drift is corrected as far as the estimate is):

    1. A pole is done when the map resolves it, when it has been seen unshadowed inside
       the field of view from ``views_needed`` readings whose viewing directions differ by
       at least :data:`NEW_DIRECTION`, or when ``patience`` steps passed without any pole
       getting done while it was the nearest one left (it cannot be seen from the floor
       the bar may stand on). STOP when every pole is done: the plan is complete.
    2. A breadth-first search over the 12 moves, up to ``depth`` moves, for the nearest
       viewpoint (fewest moves, then the shortest path) from which a pole not yet done is
       seen unshadowed inside the field of view from a new direction; among the
       viewpoints at that depth, the one that sees the most such poles. The first move of
       that sequence is taken. Going to the nearest viewpoint first and re-planning is the
       greedy nearest-neighbour order of the viewpoints, which keeps the tour short.
    3. No viewpoint within ``depth`` moves: the move that leads (within ``depth``) to the
       pose closest to facing a remaining pole at the middle pivot's range, counted in
       moves (15 deg per turn, 10 cm per step).
    4. The map's false positives (``MatchScore.false_positive_blobs``) are targets too: each
       is looked at again from up to :data:`GHOST_VIEWS` directions, since a ghost read
       again is usually observed free. On v2's multi without odometry noise, 40 test
       episodes each: without this every miss was a false positive (the 6 of
       ``episode_seeds(123, 40)``), and it takes reset seeds 100-139 from 0.95 to 1.00
       exact maps.

    Args:
        margin: Distance inside the field of view's edges a pole's centre must be, metres.
        depth: Moves searched ahead.
        views_needed: Unshadowed readings from distinct directions after which an
            unresolved pole is given up.
        patience: Steps without progress after which the nearest remaining pole is dropped.
    """

    name = "expert"

    def __init__(
        self, margin: float = 0.02, depth: int = 3, views_needed: int = 6, patience: int = 10
    ) -> None:
        if depth < 1 or views_needed < 1 or patience < 1 or margin < 0:
            raise ValueError("PlannerExpert: depth, views_needed, patience >= 1, margin >= 0")
        self.margin = margin
        self.depth = depth
        self.views_needed = views_needed
        self.patience = patience
        self._episode: object = None
        self._step = 0
        self._views: list[list[float]] = []
        self._dropped: set[int] = set()
        self._last: Pose | None = None
        self._progress_at = 0
        self._done_count = 0
        self._ghosts: list[list[Any]] = []
        self._ghost_count = 0

    # ------------------------------------------------------------------ the policy
    def act(self, env: Any) -> int:
        """The next action for ``env`` (the unwrapped single env, mid-episode)."""
        if env.layout is not self._episode or env.steps < self._step:
            self._episode = env.layout
            self._views = [[] for _ in env.scene.cylinders]
            self._ghosts = []
            self._dropped = set()
            self._last = None
            self._progress_at = env.steps
            self._done_count = 0
        self._step = env.steps
        centers = env.scene.centers
        ghosts = self._ghost_targets(env)
        if self._last != env.true_pose:
            # The reading just taken, from where the bar really stood: what it saw.
            self._last = q = env.true_pose
            for k in self.seen_from(env, q):
                self._views[k].append(math.atan2(q.y - centers[k, 1], q.x - centers[k, 0]))
            if len(ghosts):
                for j in np.flatnonzero(_in_fov(env.roi, q, ghosts, self.margin)):
                    g = self._ghost(ghosts[j])
                    g[2].append(math.atan2(q.y - g[1], q.x - g[0]))
        todo = self._todo(env)
        live = [j for j in range(len(ghosts)) if self._ghost_left(ghosts[j])]
        points = np.concatenate([centers[todo], ghosts[live]]) if live else centers[todo]
        if not len(points):
            return int(Command.STOP)
        if env.steps - self._progress_at >= self.patience:
            # No target done for a while: give up the nearest (unreachable from this floor).
            p = env.pose
            near = int(np.argmin(np.hypot(points[:, 0] - p.x, points[:, 1] - p.y)))
            if near < len(todo):
                self._dropped.add(int(todo[near]))
            else:
                self._ghost(ghosts[live[near - len(todo)]])[3] = True
            self._progress_at = env.steps
            return self.act(env) if len(points) > 1 else int(Command.STOP)
        return self._plan(env, todo, centers, ghosts[live])

    def seen_from(self, env: Any, q: Pose) -> list[int]:
        """The poles seen unshadowed inside the field of view from the true pose ``q``."""
        inside = env.in_view(q, self.margin)
        if not inside.any():
            return []
        return [int(k) for k in np.flatnonzero(inside & ~env.shadowed_from(q))]

    def _ghost_targets(self, env: Any) -> NDArray[np.float64]:
        """The map's false positives: looked at again, a ghost is usually observed free."""
        fps = np.asarray(env.score().false_positive_blobs, dtype=float).reshape(-1, 2)
        if len(fps) != self._ghost_count:
            if len(fps) < self._ghost_count:
                self._progress_at = env.steps  # a ghost cleared: progress
            self._ghost_count = len(fps)
        return fps

    def _ghost(self, xy: NDArray[np.float64]) -> list[Any]:
        """The record [x, y, viewing directions, given up] of the ghost at ``xy``."""
        for g in self._ghosts:
            if math.hypot(g[0] - xy[0], g[1] - xy[1]) <= GHOST_SAME:
                return g
        g = [float(xy[0]), float(xy[1]), [], False]
        self._ghosts.append(g)
        return g

    def _ghost_left(self, xy: NDArray[np.float64]) -> bool:
        g = self._ghost(xy)
        return not g[3] and _distinct(g[2]) < GHOST_VIEWS

    def _todo(self, env: Any) -> NDArray[np.int64]:
        resolved = env.score().resolved
        done = np.array(
            [
                bool(resolved[k])
                or k in self._dropped
                or _distinct(self._views[k]) >= self.views_needed
                for k in range(len(self._views))
            ],
            dtype=bool,
        )
        if int(done.sum()) > self._done_count:
            self._done_count, self._progress_at = int(done.sum()), env.steps
        return np.flatnonzero(~done)

    def _plan(
        self,
        env: Any,
        todo: NDArray[np.int64],
        centers: NDArray[np.float64],
        ghosts: NDArray[np.float64],
    ) -> int:
        points = np.concatenate([centers[todo], ghosts]) if len(ghosts) else centers[todo]
        n_poles = len(todo)
        p = env.pose
        xs, ys, hs = np.array([p.x]), np.array([p.y]), np.array([p.heading])
        first = np.array([-1])
        cost = np.zeros(1)
        explored: list[tuple[NDArray[Any], ...]] = []
        seen_keys: set[tuple[int, int, int]] = {_key(p.x, p.y, p.heading)}
        roi = env.roi
        for _ in range(self.depth):
            nx, ny, nh, nf, nc = [], [], [], [], []
            for a, t in _RELATIVE.items():
                c, s = np.cos(hs), np.sin(hs)
                nx.append(xs + c * t.x - s * t.y)
                ny.append(ys + s * t.x + c * t.y)
                nh.append(np.remainder(hs + t.heading + np.pi, 2 * np.pi) - np.pi)
                nf.append(np.where(first < 0, a, first))
                nc.append(cost + _cost(a))
            xs, ys, hs = np.concatenate(nx), np.concatenate(ny), np.concatenate(nh)
            first, cost = np.concatenate(nf), np.concatenate(nc)
            ok = env.allowed_positions(xs, ys)
            keys = np.stack(
                [np.round(xs / 0.02), np.round(ys / 0.02), np.round(hs / math.radians(5.0))],
                axis=1,
            ).astype(np.int64)
            # Keep the cheapest path to each new pose.
            keep = []
            for i in np.argsort(cost, kind="stable").tolist():
                if not ok[i]:
                    continue
                kk = (int(keys[i, 0]), int(keys[i, 1]), int(keys[i, 2]))
                if kk in seen_keys:
                    continue
                seen_keys.add(kk)
                keep.append(i)
            if not keep:
                break
            idx = np.array(keep)
            xs, ys, hs, first, cost = xs[idx], ys[idx], hs[idx], first[idx], cost[idx]
            explored.append((xs, ys, hs, first, cost))
            hits = self._fov_hits(roi, xs, ys, hs, points)
            count = hits.sum(axis=1)
            cand = np.flatnonzero(count > 0)
            if not len(cand):
                continue
            # The most targets in view first, then the cheapest; the labeller decides.
            cand = cand[np.lexsort((cost[cand], -count[cand]))][:40]
            best: tuple[int, float] | None = None
            best_action = -1
            for i in cand.tolist():
                if best is not None and count[i] < best[0]:
                    break
                q = Pose(float(xs[i]), float(ys[i]), float(hs[i]))
                shadowed = env.shadowed_from(q) if hits[i, :n_poles].any() else None
                n = 0
                for j in np.flatnonzero(hits[i]).tolist():
                    px, py = points[j]
                    bearing = math.atan2(q.y - py, q.x - px)
                    if j < n_poles:
                        k = int(todo[j])
                        n += bool(not shadowed[k] and _novel(self._views[k], bearing))  # type: ignore[index]
                    else:
                        n += bool(_novel(self._ghost(points[j])[2], bearing))
                key = (n, -float(cost[i]))
                if n and (best is None or key > best):
                    best, best_action = key, int(first[i])
            if best_action >= 0:
                return best_action
        return self._approach(explored, points)

    def _fov_hits(
        self,
        roi: Any,
        xs: NDArray[np.float64],
        ys: NDArray[np.float64],
        hs: NDArray[np.float64],
        points: NDArray[np.float64],
    ) -> NDArray[np.bool_]:
        half = roi.cols * roi.pitch / 2 - self.margin
        depth = roi.rows * roi.pitch / 2 - self.margin
        cx, cy = roi.center
        c, s = np.cos(hs)[:, None], np.sin(hs)[:, None]
        dx, dy = points[None, :, 0] - xs[:, None], points[None, :, 1] - ys[:, None]
        bx, by = c * dx + s * dy, -s * dx + c * dy
        return (np.abs(bx - cx) <= depth) & (np.abs(by - cy) <= half)

    @staticmethod
    def _approach(explored: list[tuple[NDArray[Any], ...]], points: NDArray[np.float64]) -> int:
        """The first move towards the pose nearest (in moves) to facing a remaining target."""
        best, best_action = math.inf, int(Command.STOP)
        for d, (xs, ys, hs, first, cost) in enumerate(explored, start=1):
            dx = points[None, :, 0] - xs[:, None]
            dy = points[None, :, 1] - ys[:, None]
            off = np.abs(np.remainder(np.arctan2(dy, dx) - hs[:, None] + np.pi, 2 * np.pi) - np.pi)
            togo = off / math.radians(15.0) + np.abs(np.hypot(dx, dy) - V1_PIVOTS[1]) / 0.10
            total = togo.min(axis=1) + d + 0.01 * cost
            i = int(np.argmin(total))
            if total[i] < best:
                best, best_action = float(total[i]), int(first[i])
        return best_action


def _distinct(bearings: list[float]) -> int:
    """How many of ``bearings`` differ pairwise by at least :data:`NEW_DIRECTION`, greedily."""
    kept: list[float] = []
    for u in bearings:
        if all(abs(math.remainder(u - v, math.tau)) >= NEW_DIRECTION for v in kept):
            kept.append(u)
    return len(kept)


def _novel(used: list[float], bearing: float) -> bool:
    return all(abs(math.remainder(bearing - u, math.tau)) >= NEW_DIRECTION for u in used)


def _in_fov(roi: Any, q: Pose, points: NDArray[np.float64], margin: float) -> NDArray[np.bool_]:
    from sonar_env.envs.active_mapping import in_field_of_view

    return in_field_of_view(roi, q, points, margin)


def _key(x: float, y: float, heading: float) -> tuple[int, int, int]:
    return (round(x / 0.02), round(y / 0.02), round(heading / math.radians(5.0)))


def make_expert(version: str = "v1") -> PrivilegedExpert | PlannerExpert:
    """The ``expert`` policy of env ``version``: v1's published one, or v2's planner."""
    return PrivilegedExpert() if version == "v1" else PlannerExpert()


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(__name__, {"PrivilegedExpert": "PrivilegedExpert"})
