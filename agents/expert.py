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
        if not env.allowed(q, env.scene, env.bounds, env.boxes):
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


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(__name__, {"PrivilegedExpertV1": "PrivilegedExpert"})
