"""Baseline policies: static (the paper), random, a look-behind heuristic, next-best-view.

Every policy sees only what the env observes (maps and pose), never ground truth, so each
runs unchanged on the real board. A policy is called once per step::

    policy.reset(env, rng)            # at the start of an episode
    action = policy(obs)              # then every step
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.envs.v0.sonar_mapping import SonarMappingEnv
from sonar_env.geometry import Pose
from sonar_env.robot import MOVES, Action
from sonar_env.scene import Scene


class Policy(abc.ABC):
    """A policy over the discrete actions of :class:`SonarMappingEnv`."""

    name: str = "policy"

    def reset(self, env: SonarMappingEnv, rng: np.random.Generator) -> None:
        """Start an episode; ``env`` gives the geometry (world grid, ROI, motion steps)."""
        self.env, self.rng, self.t = env, rng, 0

    def __call__(self, obs: dict[str, NDArray[Any]]) -> int:
        """The action for this observation."""
        self.t += 1
        return int(self.act(obs))

    @abc.abstractmethod
    def act(self, obs: dict[str, NDArray[Any]]) -> int:
        """Choose an action (``self.t`` counts calls in this episode, from 1)."""


class StaticPolicy(Policy):
    """The paper's method: the one reading taken at reset, then STOP."""

    name = "static"

    def act(self, obs: dict[str, NDArray[Any]]) -> int:
        """STOP: the reading at reset is all the paper's method takes."""
        return Action.STOP


class RandomPolicy(Policy):
    """Random moves, then STOP after ``budget`` steps."""

    name = "random"

    def __init__(self, budget: int = 6) -> None:
        self.budget = budget

    def act(self, obs: dict[str, NDArray[Any]]) -> int:
        """A uniformly random move, or STOP once the budget is spent."""
        if self.t > self.budget:
            return Action.STOP
        return int(self.rng.choice(sorted(MOVES)))


def _maps(
    env: SonarMappingEnv, obs: dict[str, NDArray[Any]]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Occupancy probability and observed mask from an observation, shape (ny, nx)."""
    shape = env.world.shape
    occ = np.asarray(obs["occupancy"], dtype=float).reshape(shape)
    seen = np.asarray(obs["observed"], dtype=float).reshape(shape) > 0
    if env.as_image:
        occ = occ / 255.0
    return occ, seen


def _occupied(env: SonarMappingEnv, occ: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Cells the map calls occupied, from the observed probabilities.

    The map's test is log-odds > threshold, strictly; log-odds move in steps of the fusion
    increments, so a cell exactly at the threshold is common. The observation quantises p
    (to 1/255 for images, float32 otherwise): compare in that same quantisation, or such a
    cell would count as occupied here and not in the map.
    """
    p = 1.0 / (1.0 + np.exp(-env.map.config.occupied))
    if env.as_image:
        return np.rint(occ * 255.0) > np.rint(p * 255.0)
    return occ.astype(np.float32) > np.float32(p)


def hidden_cells(
    env: SonarMappingEnv, obs: dict[str, NDArray[Any]], depth: float = 0.12
) -> NDArray[np.float64]:
    """World centres of never-observed cells within ``depth`` behind a detected obstacle.

    These are where a shadowed obstacle can hide: what the paper's "move and look again"
    is for.
    """
    occ, seen = _maps(env, obs)
    centres = env.world.centers
    det = centres[_occupied(env, occ)]
    unknown = centres[~seen]
    if len(det) == 0 or len(unknown) == 0:
        return np.zeros((0, 2))
    d = np.linalg.norm(unknown[:, None] - det[None], axis=-1)
    return unknown[(d <= depth).any(axis=1)]


class HeuristicPolicy(Policy):
    """Look behind what was found: orbit one way, then the other, STOP when nothing hides.

    After each reading, the cells just behind the detected obstacles that have never been
    observed are the candidates for a shadowed obstacle. While any remain, the bar orbits
    the point it looks at: ``sweep`` steps to the left, then back and as many to the right.
    """

    name = "heuristic"

    def __init__(self, sweep: int = 2, min_hidden: int = 1) -> None:
        self.sweep, self.min_hidden = sweep, min_hidden

    def act(self, obs: dict[str, NDArray[Any]]) -> int:
        """The next orbit of the sweep, or STOP when no hidden cell is left."""
        if len(hidden_cells(self.env, obs)) < self.min_hidden:
            return Action.STOP
        plan = [Action.ORBIT_LEFT] * self.sweep + [Action.ORBIT_RIGHT] * (2 * self.sweep)
        return plan[self.t - 1] if self.t <= len(plan) else Action.STOP


class NextBestViewPolicy(Policy):
    """Next-best-view planner: the move sequence whose predicted information gain is largest.

    Candidates are each move repeated 1 to ``horizon`` times. For every pose along a
    candidate, the map's own inverse sensor model (the one the fusion uses) predicts the
    cells a reading would observe: those in the ROI footprint and not in the acoustic
    shadow of an obstacle already on the map. The gain is the number of never-observed
    cells near detected obstacles (where something can still hide) that the candidate
    uncovers; the path length, at ``cost_per_metre``, is subtracted. The first move of the
    best candidate is taken; STOP when no candidate gains ``min_gain`` cells.
    """

    name = "nbv"

    def __init__(
        self,
        min_gain: float = 3.0,
        cost_per_metre: float = 5.0,
        near: float = 0.12,
        horizon: int = 3,
    ) -> None:
        self.min_gain, self.cost_per_metre, self.near, self.horizon = (
            min_gain,
            cost_per_metre,
            near,
            horizon,
        )

    def act(self, obs: dict[str, NDArray[Any]]) -> int:
        """The first move of the best candidate sequence, or STOP."""
        env = self.env
        occ, seen = _maps(env, obs)
        centres = env.world.centers.reshape(-1, 2)
        det = centres[_occupied(env, occ).reshape(-1)]
        if len(det) == 0:
            return Action.ACQUIRE if self.t == 1 else Action.STOP
        # A cell seen once is decided, whatever its probability: only never-observed cells
        # near what was found can still hide an obstacle.
        near = (np.linalg.norm(centres[:, None] - det[None], axis=-1) <= self.near).any(axis=1)
        hidden = near & ~seen.reshape(-1)
        start = _pose(obs, env)
        best, best_value = int(Action.STOP), self.min_gain
        for a in sorted(MOVES):
            pose, uncovered, length = start, np.zeros_like(hidden), 0.0
            for _ in range(self.horizon):
                nxt = env.robot.target(pose, a)
                if not self._reachable(nxt, det):
                    break
                length += float(np.hypot(nxt.x - pose.x, nxt.y - pose.y))
                pose = nxt
                uncovered[self._observed_from(pose, det)] = True
                value = float((uncovered & hidden).sum()) - self.cost_per_metre * length
                if value > best_value:
                    best, best_value = int(a), value
        return best

    def _reachable(self, pose: Pose, detections: NDArray[np.float64]) -> bool:
        # The robot's own limits, with the mapped obstacles standing in for the true ones.
        env = self.env
        return env.robot.allowed(pose, Scene([tuple(d) for d in detections]), env.world)

    def _observed_from(self, pose: Pose, detections: NDArray[np.float64]) -> NDArray[np.int64]:
        cells, _, bar = self.env.map.footprint(pose)
        return cells[~self.env.map.in_shadow(bar, pose.to_bar(detections))]


def _pose(obs: dict[str, NDArray[Any]], env: SonarMappingEnv) -> Pose:
    """The believed pose back from the observation's scaled pose vector."""
    x, y, c, s = (float(v) for v in obs["pose"])
    x0, y0 = env.world.origin
    return Pose(
        x0 + (x + 1) / 2 * env.world.width,
        y0 + (y + 1) / 2 * env.world.height,
        float(np.arctan2(s, c)),
    )


BASELINES: dict[str, type[Policy]] = {
    "static": StaticPolicy,
    "random": RandomPolicy,
    "heuristic": HeuristicPolicy,
    "nbv": NextBestViewPolicy,
}
