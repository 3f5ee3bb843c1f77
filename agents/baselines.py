"""Baselines of SonarMapping-v1, each with stable-baselines3's ``predict`` interface.

Every baseline sees only the observation (the egocentric map and the pose estimate), so it
runs unchanged on the board:

* ``static``: the paper's method, one reading then STOP;
* ``random``: uniformly random actions (never STOP) for a few steps, then STOP;
* ``heuristic``: look behind what you found: search for a blob, face it, orbit about the
  pivot nearest its range until the region behind every blob has been observed, STOP;
* ``nbv``: next-best-view: the action (repeated up to a horizon) whose footprint would
  observe most of the unknown cells near blobs, net of path cost; STOP below a threshold;
* ``openloop``: a fixed action sequence, the best found by search on the train split
  (:mod:`agents.openloop`).

``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)`` as
SB3's: a batch of observations gives a batch of actions. The stateful baselines keep one
record per batch row; a caller that passes no ``episode_start`` gets a new episode
detected from the observation itself (:meth:`agents.egomap.EgoMap.fresh`).
"""

from __future__ import annotations

import abc
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.egomap import (
    MOVES_V1,
    Blob,
    EgoMap,
    behind_mask,
    footprints,
    near_mask,
    reachable,
    visible,
)
from sonar_env.deprecation import deprecated_aliases
from sonar_env.robot import V1_PIVOTS, Command

Obs = dict[str, NDArray[Any]]


class Policy(abc.ABC):
    """A v1 policy over one env's observation, batched by :meth:`predict`.

    Args:
        seed: Seed of the policy's own generator (only ``random`` draws from it).
    """

    name = "policy"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed
        self._rows: list[dict[str, Any]] = []

    def predict(
        self,
        observation: Obs,
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.int64], Any]:
        """SB3's predict: the actions for one observation or a batch of them.

        Args:
            observation: One observation, or a batch (a leading axis on every key).
            state: Ignored (kept per row inside the policy); returned as None.
            episode_start: Per row, whether this observation starts an episode (None: told
                from the observation).
            deterministic: Ignored by the deterministic baselines; ``random`` always draws.

        Returns:
            ``(action, None)``: an int64 scalar array for one observation, else shape (n,).
        """
        occ = np.asarray(observation["occupancy"])
        single = occ.ndim == 3
        batch = (
            [observation]
            if single
            else [{k: v[i] for k, v in observation.items()} for i in range(occ.shape[0])]
        )
        while len(self._rows) < len(batch):
            self._rows.append({})
        actions = np.empty(len(batch), dtype=np.int64)
        for i, obs in enumerate(batch):
            ego = EgoMap.from_obs(obs)
            start = bool(episode_start[i]) if episode_start is not None else ego.fresh()
            if start or not self._rows[i]:
                self._rows[i] = self.begin(i)
            row = self._rows[i]
            actions[i] = int(self.act(ego, obs, row))
            row["t"] = row.get("t", 0) + 1
        return (actions[0] if single else actions), None

    def begin(self, row: int) -> dict[str, Any]:
        """A new episode's record for batch row ``row``."""
        rng = np.random.default_rng([self.seed, row, self._episodes(row)])
        return {"t": 0, "rng": rng}

    def _episodes(self, row: int) -> int:
        # Each new episode of a row gets a fresh stream: seeds (seed, row, count).
        counts = self.__dict__.setdefault("_counts", {})
        counts[row] = counts.get(row, 0) + 1
        return counts[row]

    @abc.abstractmethod
    def act(self, ego: EgoMap, obs: Obs, row: dict[str, Any]) -> int:
        """The action for one observation; ``row["t"]`` counts the episode's steps so far."""


class StaticPolicy(Policy):
    """The paper's method: the reading taken at reset, then STOP."""

    name = "static"

    def act(self, ego: EgoMap, obs: Obs, row: dict[str, Any]) -> int:
        """STOP."""
        return int(Command.STOP)


class RandomPolicy(Policy):
    """Uniformly random actions other than STOP for ``budget`` steps, then STOP.

    Args:
        budget: Steps before STOP.
        seed: Seed of the draws.
    """

    name = "random"

    def __init__(self, budget: int = 6, seed: int = 0) -> None:
        super().__init__(seed)
        self.budget = budget

    def act(self, ego: EgoMap, obs: Obs, row: dict[str, Any]) -> int:
        """A random non-STOP action, or STOP once the budget is spent."""
        if row["t"] >= self.budget:
            return int(Command.STOP)
        return int(row["rng"].integers(1, len(Command)))


def _cluster(blobs: list[Blob], radius: float) -> list[Blob]:
    """The nearest blob and the blobs within ``radius`` of it."""
    first = blobs[0]
    return [b for b in blobs if math.hypot(b.x - first.x, b.y - first.y) <= radius]


def nearest_pivot(rng: float) -> int:
    """Index of the orbit pivot (0.45, 0.60, 0.75 m) nearest to ``rng``."""
    return int(np.argmin([abs(p - rng) for p in V1_PIVOTS]))


def orbit_action(pivot: int, left: bool) -> int:
    """The ORBIT action about pivot ``pivot`` (0 near, 1 mid, 2 far), to the left or right."""
    return int(Command.ORBIT_LEFT_NEAR) + 2 * pivot + (0 if left else 1)


class HeuristicPolicy(Policy):
    """Look behind what you found, with no prior on where the obstacles are.

    1. No blob on the map: scan by turning (left ``scan`` steps, then right twice as many);
       nothing found: STOP.
    2. Face the nearest cluster of blobs (turn while its bearing exceeds ``face_deg``).
    3. Orbit about the pivot nearest to the cluster's range, ``sweep`` steps one way, then
       back and as many the other way, while never-observed cells remain in the region
       up to ``depth`` behind a blob (as seen from the bar now) or within ``near`` of
       one; STOP once fewer than ``min_hidden`` remain or the sweep is done.

    Args:
        scan: Turns to each side while searching.
        face_deg: Bearing beyond which the bar turns to face the cluster, degrees.
        sweep: Orbit steps to each side.
        depth: Depth of the region behind a blob, metres.
        near: Radius around a blob whose unknown cells count as hidden, metres.
        min_hidden: Hidden cells below which the map counts as complete.
        cluster_radius: Blobs this close to the nearest one form its cluster, metres.
    """

    name = "heuristic"

    def __init__(
        self,
        scan: int = 2,
        face_deg: float = 9.0,
        sweep: int = 3,
        depth: float = 0.12,
        near: float = 0.06,
        min_hidden: int = 3,
        cluster_radius: float = 0.25,
        seed: int = 0,
    ) -> None:
        super().__init__(seed)
        self.scan, self.face = scan, math.radians(face_deg)
        self.sweep, self.depth, self.near = sweep, depth, near
        self.min_hidden, self.cluster_radius = min_hidden, cluster_radius

    def begin(self, row: int) -> dict[str, Any]:
        """A new episode: searching, no orbit yet."""
        rec = super().begin(row)
        rec.update(scanned=0, orbits=0, turns=0)
        return rec

    def act(self, ego: EgoMap, obs: Obs, row: dict[str, Any]) -> int:
        """Search, face, orbit or STOP (see the class)."""
        blobs = ego.blobs()
        if not blobs:
            return self._search(row)
        group = _cluster(blobs, self.cluster_radius)
        cx = float(np.mean([b.x for b in group]))
        cy = float(np.mean([b.y for b in group]))
        bearing = math.atan2(cy, cx)
        hidden = ego.unknown & (near_mask(group, self.near) | behind_mask(group, self.depth))
        if int(hidden.sum()) < self.min_hidden and row["orbits"] > 0:
            return int(Command.STOP)
        if abs(bearing) > self.face and row["turns"] < 6:
            row["turns"] += 1
            return int(Command.TURN_LEFT if bearing > 0 else Command.TURN_RIGHT)
        if row["orbits"] >= 3 * self.sweep:
            return int(Command.STOP)
        k = row["orbits"]
        row["orbits"] += 1
        pivot = nearest_pivot(math.hypot(cx, cy))
        # Out and back: sweep to the left, return past the start to the right.
        left = k < self.sweep
        return orbit_action(pivot, left)

    def _search(self, row: dict[str, Any]) -> int:
        k = row["scanned"]
        row["scanned"] += 1
        if k < self.scan:
            return int(Command.TURN_LEFT)
        if k < 3 * self.scan:
            return int(Command.TURN_RIGHT)
        return int(Command.STOP)


class NextBestViewPolicy(Policy):
    """Next-best-view over the v1 actions, from the observation's map alone.

    For every action repeated 1 to ``horizon`` times, the ROI footprint at the commanded
    pose (in the current bar frame) is laid on the window. Its gain is the number of
    never-observed cells near blobs (within ``near``, or up to ``depth`` behind them as
    seen now) that it covers and that no blob hides from that pose, plus
    ``explore_weight`` per other never-observed cell on the floor, minus
    ``cost_per_metre`` per metre of path and ``cost_per_step`` per step. The first step of
    the best candidate is taken; STOP when no candidate gains ``min_gain``. A pose the map
    says the bar cannot take (off the floor, near a wall or a blob) ends a candidate.

    Args:
        min_gain: Net gain below which the map counts as done.
        near: Radius around a blob whose unknown cells may hide a pole, metres.
        depth: Depth behind a blob whose unknown cells may hide a pole, metres.
        explore_weight: Gain per unknown cell elsewhere (finding what is not yet seen).
        cost_per_metre: Cost of a metre of path, in cells.
        cost_per_step: Cost of one step, in cells.
        horizon: Largest number of repeats of one action looked ahead.
    """

    name = "nbv"

    def __init__(
        self,
        min_gain: float = 4.0,
        near: float = 0.06,
        depth: float = 0.12,
        explore_weight: float = 0.05,
        cost_per_metre: float = 10.0,
        cost_per_step: float = 1.0,
        horizon: int = 3,
        seed: int = 0,
    ) -> None:
        super().__init__(seed)
        self.min_gain, self.near, self.depth = min_gain, near, depth
        self.explore_weight, self.cost_per_metre = explore_weight, cost_per_metre
        self.cost_per_step, self.horizon = cost_per_step, horizon

    def gains(self, ego: EgoMap) -> dict[int, float]:
        """Net gain of each action (the best over its repeats), STOP excluded."""
        blobs = ego.blobs()
        unknown = ego.unknown.reshape(-1)
        hidden = (
            (near_mask(blobs, self.near) | behind_mask(blobs, self.depth)).reshape(-1) & unknown
            if blobs
            else np.zeros_like(unknown)
        )
        explore = unknown & ~hidden
        out: dict[int, float] = {}
        for a in MOVES_V1:
            best = -math.inf
            seen = np.zeros_like(unknown)
            for k, fp in enumerate(footprints(a, self.horizon), start=1):
                if not reachable(fp.pose, ego, blobs):
                    break
                seen[fp.cells[visible(fp, blobs)]] = True
                value = (
                    float((seen & hidden).sum())
                    + self.explore_weight * float((seen & explore).sum())
                    - self.cost_per_metre * fp.length
                    - self.cost_per_step * k
                )
                best = max(best, value / k**0.5)
            out[a] = best
        return out

    def act(self, ego: EgoMap, obs: Obs, row: dict[str, Any]) -> int:
        """The first step of the best candidate, or STOP."""
        gains = self.gains(ego)
        action = max(gains, key=gains.__getitem__)
        return action if gains[action] >= self.min_gain else int(Command.STOP)


class OpenLoopPolicy(Policy):
    """A fixed action sequence, then STOP: what a policy that never senses can do.

    Args:
        plan: The actions before STOP.
    """

    name = "openloop"

    def __init__(self, plan: list[int], seed: int = 0) -> None:
        super().__init__(seed)
        bad = [a for a in plan if not 0 <= int(a) < len(Command)]
        if bad:
            raise ValueError(f"an open-loop plan holds v1 actions 0-{len(Command) - 1}, got {bad}")
        self.plan = [int(a) for a in plan]

    def act(self, ego: EgoMap, obs: Obs, row: dict[str, Any]) -> int:
        """The plan's next action, STOP after it."""
        t = row["t"]
        return self.plan[t] if t < len(self.plan) else int(Command.STOP)


BASELINES_V1: dict[str, type[Policy]] = {
    "static": StaticPolicy,
    "random": RandomPolicy,
    "heuristic": HeuristicPolicy,
    "nbv": NextBestViewPolicy,
}


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(
    __name__,
    {
        "PolicyV1": "Policy",
        "StaticV1": "StaticPolicy",
        "RandomV1": "RandomPolicy",
        "HeuristicV1": "HeuristicPolicy",
        "NextBestViewV1": "NextBestViewPolicy",
        "OpenLoopV1": "OpenLoopPolicy",
    },
)
