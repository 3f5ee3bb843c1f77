"""SonarMapping-v1 as a natively batched vector env: one acquisition, solve and fusion a step."""

from __future__ import annotations

import os
from typing import Any, Literal, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from sonar_env.acoustics import EchoSimulator
from sonar_env.acoustics.simulator import NoiseSource, noise_key
from sonar_env.deprecation import deprecated_aliases
from sonar_env.envs.active_mapping import (
    EGO_CELLS,
    ActiveMappingEnv,
    EpisodeDraw,
    RewardConfig,
    egocentric_batch,
    infogain_values,
)
from sonar_env.envs.vector import VectorStep, check_batch_arguments, reset_arguments
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import fuse_batch
from sonar_env.perception.matching import score_batch
from sonar_env.robot import Command, motion_cost
from sonar_env.scene import Scene


class _Capture(NamedTuple):
    """One capture of a batched acquisition: simulator, scene, true pose, noise source."""

    simulator: EchoSimulator
    scene: Scene
    pose: Pose
    noise: NoiseSource


#: The fewest sub-envs a shard of ``workers="auto"`` holds: with shards of 32, two
#: processes ran 0.88x one batched env of 64 even on a nearly idle machine (issue 25).
MIN_SHARD = 64


def auto_workers(num_envs: int) -> int:
    """The shards ``make_batched(workers="auto")`` makes: one per core left idle, or 1.

    Measured on the shared 2-core machine (issue 25, docs/benchmarks.md): with other jobs
    on the cores, two processes ran 0.79x one batched env of 64 and two threads 0.91x;
    nearly idle, 0.88x and 0.94x at 64 sub-envs and 1.02x and 0.97x at 128 (earlier idle
    hours: 1.4x to 1.8x at 128). So the batch is sharded over processes only onto cores
    the load average leaves free, in shards of ``MIN_SHARD`` sub-envs at least. Results
    are the same in every form, bit for bit.
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    free = (cores or 1) - os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    workers = min(round(free), int(num_envs) // MIN_SHARD)
    return workers if workers >= 2 else 1


def make_batched(
    num_envs: int,
    *,
    workers: int | Literal["auto"] = "auto",
    shards: Literal["process", "thread"] = "process",
    context: str | None = None,
    **kwargs: Any,
) -> VectorEnv:
    """The registered ``vector_entry_point`` of v1: the batched env, in-process or sharded.

    Args:
        num_envs: Number of sub-envs.
        workers: Shards, this process's included (1: the in-process batched env);
            ``"auto"`` (default): :func:`auto_workers`, the faster form on this machine now.
        shards: Where the shards run: worker processes
            (:class:`~sonar_env.envs.sharded.ShardedVectorEnv`) or threads of this one
            (:class:`~sonar_env.envs.threaded.ThreadedVectorEnv`, the GIL released in the
            compiled kernels).
        context: The multiprocessing start method of the workers (None: the platform's).
        **kwargs: Keywords of :class:`BatchedActiveMappingEnv`.
    """
    from sonar_env.envs.sharded import ShardedVectorEnv
    from sonar_env.envs.threaded import ThreadedVectorEnv

    if workers == "auto":
        workers = auto_workers(num_envs)
    if isinstance(workers, str) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer or 'auto', got {workers!r}")
    if shards not in ("process", "thread"):
        raise ValueError(f"shards must be 'process' or 'thread', got {shards!r}")
    if workers == 1:
        return BatchedActiveMappingEnv(num_envs, **kwargs)
    if shards == "thread":
        return ThreadedVectorEnv(
            num_envs, workers=int(workers), batched=BatchedActiveMappingEnv, **kwargs
        )
    return ShardedVectorEnv(
        num_envs, workers=int(workers), context=context, batched=BatchedActiveMappingEnv, **kwargs
    )


class BatchedActiveMappingEnv(VectorEnv[dict[str, NDArray[Any]], NDArray[Any], NDArray[Any]]):
    """``num_envs`` SonarMapping-v1 envs stepped as one batch.

    ## Description

    ``num_envs`` copies of :class:`~sonar_env.envs.active_mapping.ActiveMappingEnv`
    stepped together: one batched acquisition per simulator (all sub-envs share the nominal
    one unless domain randomisation gives each its own), one baseband transform of the
    range-gated samples, one batched OMP solve, one compiled fusion, one compiled score
    and one compiled egocentric observation for the whole batch. Layouts, motion and every
    random number stay per sub-env, from its own ``np_random``: seeded with ``s``, sub-env
    ``i`` is seeded ``s + i`` as in :class:`gymnasium.vector.SyncVectorEnv`, and the
    episodes are those of a ``SyncVectorEnv`` of ``gym.make`` envs, as long as the batched
    single-precision OMP picks the atoms the one-signal solve picks.

    ## Spaces, rewards, episode end

    ``batch_space`` of the single env's. Terminated on STOP, truncated at the task's
    ``max_steps`` (or ``max_episode_steps``, whichever is shorter). Autoreset is
    ``NEXT_STEP`` by default: the step after an episode ends resets that sub-env, returns
    its first observation with reward 0, and ignores its action.
    ``autoreset_mode=AutoresetMode.SAME_STEP`` resets it inside the step that ended it, the
    last observation and info going to ``info["final_obs"]`` and ``info["final_info"]``:
    what SB3's auto-reset wants, in one batched step per SB3 step.

    ## Arguments

    ```python
    gymnasium.make_vec("sonar_env/SonarMapping-v1", num_envs=64,
                       vectorization_mode="vector_entry_point", workers=1, task="cluster")
    ```

    Every keyword of :class:`ActiveMappingEnv` except ``render_mode`` and ``backend``
    (the batch is simulated); ``workers`` through ``make_vec`` shards the batch over
    processes (:class:`~sonar_env.envs.sharded.ShardedVectorEnv`).

    ## Version History

    * v1: initial version.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012  (VectorEnv declares it so)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int,
        *,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        check_batch_arguments("BatchedActiveMappingEnv", num_envs, max_episode_steps, kwargs)
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        mode = AutoresetMode(autoreset_mode)
        if mode not in modes:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in modes]}, got {mode}"
            )
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        kwargs.pop("render_mode", None)
        self.num_envs = int(num_envs)
        self.envs = [ActiveMappingEnv(**kwargs) for _ in range(self.num_envs)]
        first = self.envs[0]
        # One nominal simulator for the batch, so that its captures are one acquire_batch
        # (a randomised episode still gets a simulator of its own).
        for env in self.envs[1:]:
            env.nominal_simulator = first.nominal_simulator
        limit = (
            first.max_steps
            if max_episode_steps is None
            else min(first.max_steps, int(max_episode_steps))
        )
        self._limit = limit
        self.render_mode = None
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.world, self.roi = first.world, first.roi
        self.rewards: RewardConfig = first.rewards
        self._infogain = first.reward_name == "infogain"
        self._solve = first.sensor.solve
        self._measure = first.sensor.measurement
        self._samples = first.sensor.samples
        self._roi_centers = self.roi.centers
        self._fusion = first.map.config
        self._obstacle_radius = first.map.obstacle_radius
        self._tolerance = first.config.tolerance
        n, cells = self.num_envs, first.world.shape[0] * first.world.shape[1]
        self.log_odds = np.zeros((n, cells))
        self.views = np.zeros((n, cells), dtype=np.int32)
        self.hits = np.zeros((n, cells), dtype=np.int32)
        self._K, self._W = 0, 0
        self._grow(1, 1)
        self._potential = np.zeros(n)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._fps = np.zeros(n, dtype=np.int64)
        self._nblobs = np.zeros(n, dtype=np.int64)

    def check_actions(self, actions: Any, num_envs: int) -> NDArray[Any]:
        """``actions`` as an array, checked before anything is stepped (the sharded env asks it).

        Raises:
            ValueError: If there is not one integer action in range per sub-env.
        """
        a = np.asarray(actions)
        if a.shape != (num_envs,):
            raise ValueError(f"actions must have shape (num_envs,) = ({num_envs},), got {a.shape}")
        if not np.all((a >= 0) & (a < len(Command)) & (a == np.rint(a))):
            raise ValueError(
                f"actions must be integers in [0, {len(Command) - 1}], got {actions!r}"
            )
        return a.astype(np.int64)

    def _grow(self, k: int, w: int) -> None:
        """Pole and wall arrays padded to ``k`` poles and ``w`` walls (grown when needed)."""
        if k <= self._K and w <= self._W:
            return
        n = self.num_envs
        self._K, self._W = max(k, self._K), max(w, self._W)
        self._poles = np.zeros((n, self._K, 2))
        self._shadowed = np.zeros((n, self._K), dtype=bool)
        self._valid = np.zeros((n, self._K), dtype=bool)
        self._counts = np.zeros(n, dtype=np.int64)
        self._walls = np.zeros((n, self._W, 4))
        self._wall_counts = np.zeros(n, dtype=np.int64)
        # The scores stay (a step may score only the sub-envs that started an episode);
        # the new padding columns are False, as score_batch leaves padding.
        resolved = np.zeros((n, self._K), dtype=bool)
        old = getattr(self, "_resolved", None)
        if old is not None:
            resolved[:, : old.shape[1]] = old
        self._resolved = resolved
        for i in range(n):
            if not self.envs[i].done:
                self._load_truth(i)

    def _load_truth(self, i: int) -> None:
        env = self.envs[i]
        k, w = len(env.scene), len(env.walls)
        self._poles[i] = 0.0
        self._poles[i, :k] = env.scene.centers
        self._valid[i] = False
        self._valid[i, :k] = True
        self._shadowed[i] = False
        self._shadowed[i, :k] = env.shadowed_at_start
        self._counts[i] = k
        self._walls[i] = 0.0
        self._walls[i, :w] = env.walls
        self._wall_counts[i] = w

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``) and acquire once each."""
        seeds, mask, options = reset_arguments(seed, options, self.num_envs)
        idx = np.flatnonzero(mask)
        for i in idx:
            gym.Env.reset(self.envs[i], seed=seeds[i])
            self._begin(int(i), options)
        self._acquire_and_fuse(idx)
        self._score()
        self._potential[idx] = self._values(initial=True)[idx]
        self._autoreset[idx] = False
        return self._observation(), self._info()

    def step(self, actions: NDArray[Any]) -> VectorStep:
        """Step every sub-env; those whose episode ended last step are reset instead."""
        actions = self.check_actions(actions, self.num_envs)
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            return self._step_same(actions)
        n = self.num_envs
        resetting = self._autoreset.copy()
        stop = (actions == Command.STOP) & ~resetting
        cost = np.zeros(n)
        blocked = np.zeros(n, dtype=bool)
        for i in range(n):
            env = self.envs[i]
            if resetting[i]:
                self._begin(i, {})
            elif not stop[i]:
                before = env.pose
                env.move(int(actions[i]))
                blocked[i] = env.blocked
                cost[i] = motion_cost(before, env.pose)
        acquiring = np.flatnonzero(~stop)
        self._acquire_and_fuse(acquiring)
        self._score()
        stepped = ~resetting
        value = self._values()
        reward = value - self._potential
        reward -= np.where(
            stop,
            0.0,
            self.rewards.step + self.rewards.motion * cost + self.rewards.blocked * blocked,
        )
        reward[resetting] = 0.0
        self._potential = value
        if resetting.any():  # a new episode's unresolved poles are not charged yet
            self._potential = np.where(resetting, self._values(initial=True), value)
        self._elapsed += stepped
        truncated = stepped & ~stop & (self._elapsed >= self._limit)
        terminated = stop.copy()
        self._autoreset = terminated | truncated
        return self._observation(), reward, terminated, truncated, self._info()

    def _step_same(self, actions: NDArray[np.int64]) -> VectorStep:
        """A SAME_STEP step: the episodes that end start their next one within it.

        One batched acquisition, solve and fusion per step, whatever ends. A STOP acquires
        nothing, so the next episode's first capture takes its place in the batch. An
        episode the step limit cuts acquires in this step; the cut is known before the
        acquisition (it depends on the step count alone), so its sub-env draws, from its
        own generator and in the single env's order, its last capture's noise key, the
        next episode's layout and physics, and that episode's first capture's key; both
        captures join the batch. The last one is fused and scored first (the final
        observation and info), then the next episode starts and its first reading is fused.
        """
        n = self.num_envs
        stop = actions == Command.STOP
        go = ~stop
        stops = np.flatnonzero(stop)
        reward = np.zeros(n)
        if stops.size:
            # Their last state is the one already scored: the map did not change since.
            reward[stops] = (self._values() - self._potential)[stops]
            stop_obs, stop_info = self._observation(stops), self._info(stops)
            for i in stops.tolist():
                self._begin(i, {})
        cost = np.zeros(n)
        blocked = np.zeros(n, dtype=bool)
        for i in np.flatnonzero(go).tolist():
            env = self.envs[i]
            before = env.pose
            env.move(int(actions[i]))
            blocked[i] = env.blocked
            cost[i] = motion_cost(before, env.pose)
        cut = np.flatnonzero(go & (self._elapsed + 1 >= self._limit)).tolist()
        captures = [self._capture(env) for env in self.envs]
        draws: list[EpisodeDraw] = []
        for i in cut:
            env = self.envs[i]
            c = captures[i]
            captures[i] = _Capture(c.simulator, c.scene, c.pose, noise_key(env.np_random))
            draw = env.draw_episode({})
            draws.append(draw)
            sim = captures[i].simulator if draw.simulator is None else draw.simulator
            start = draw.layout
            captures.append(_Capture(sim, start.scene, start.start, noise_key(env.np_random)))
        detections = self._detect(captures)
        self._fuse(np.arange(n), detections[:n])
        self._score()
        value = self._values()
        paid = self.rewards.step + self.rewards.motion * cost + self.rewards.blocked * blocked
        reward[go] = (value - self._potential - paid)[go]
        self._potential[go] = value[go]
        self._elapsed[go] += 1
        truncated = go & (self._elapsed >= self._limit)
        terminated = stop.copy()
        obs, info = self._observation(), self._info()
        if not (stops.size or cut):
            return obs, reward, terminated, truncated, info
        ended = terminated | truncated
        # Gymnasium's SAME_STEP layout: the ended rows' last observation and info in
        # final_obs and final_info (masked by _final_obs/_final_info; the other rows of
        # final_obs are zeros), the new episodes' first in obs and info.
        final_obs = {k: np.zeros_like(v) for k, v in obs.items()}
        final_info = {k: np.copy(v) for k, v in info.items()}
        if stops.size:
            for key, value_ in stop_obs.items():
                final_obs[key][stops] = value_
            for key, value_ in stop_info.items():
                final_info[key][stops] = value_
        if cut:
            rows = np.array(cut, dtype=np.int64)
            for key, value_ in obs.items():
                final_obs[key][rows] = value_[rows]
            for i, draw in zip(cut, draws, strict=True):
                self._begin(i, draw)
            self._fuse(rows, detections[n:])
            self._score(rows)
            for key, value_ in self._observation(rows).items():
                obs[key][rows] = value_
            for key, value_ in self._info(rows).items():
                info[key][rows] = value_
        starting = np.flatnonzero(ended)
        self._potential[starting] = self._values(initial=True)[starting]
        self._autoreset[:] = False
        info["final_obs"], info["_final_obs"] = final_obs, ended
        info["final_info"], info["_final_info"] = final_info, ended.copy()
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        """Close the sub-envs."""
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ per sub-env
    def _begin(self, i: int, options: dict[str, Any] | EpisodeDraw) -> None:
        """Start sub-env ``i``'s episode: drawn with ``options``, or the one already drawn."""
        env = self.envs[i]
        if isinstance(options, EpisodeDraw):
            env.start_episode(options)
        else:
            env.begin_episode(options)
        self._grow(len(env.scene), len(env.walls))
        self._load_truth(i)
        self.log_odds[i] = 0.0
        self.views[i] = 0
        self.hits[i] = 0
        self._elapsed[i] = 0

    # ------------------------------------------------------------------ batched hot path
    def _acquire_and_fuse(self, idx: NDArray[np.int64]) -> None:
        if idx.size == 0:
            return
        self._fuse(idx, self._detect([self._capture(self.envs[i]) for i in idx.tolist()]))

    @staticmethod
    def _capture(env: ActiveMappingEnv) -> _Capture:
        """Sub-env ``env``'s next capture: at its true pose, noise from its generator."""
        return _Capture(env.backend.simulator, env.scene, env.true_pose, env.np_random)  # type: ignore[attr-defined]

    def _detect(self, captures: list[_Capture]) -> list[NDArray[np.float64]]:
        """Simulate, solve and locate the captures: each one's detections (bar frame)."""
        # One acquire_batch: every sub-env shares the nominal simulator unless it draws its
        # own rig and air (domain randomisation).
        groups: dict[int, list[int]] = {}
        for j, c in enumerate(captures):
            groups.setdefault(id(c.simulator), []).append(j)
        x: NDArray[np.float64]
        if len(groups) == 1:
            x = captures[0].simulator.acquire_batch(
                [c.scene for c in captures],
                [c.pose for c in captures],
                [c.noise for c in captures],
                self._samples,
            )
        else:
            # Domain randomisation: a simulator per sub-env, its captures mixed in one
            # compiled call by the batch's nominal simulator (whose pool of backgrounds
            # outlives the episodes).
            lead = self.envs[0].nominal_simulator or captures[0].simulator
            x = lead.acquire_each(
                [c.simulator for c in captures],
                [c.scene for c in captures],
                [c.pose for c in captures],
                [c.noise for c in captures],
                self._samples,
            )
        rec = self._solve(self._measure.from_samples(x).T)
        supports = rec.support if isinstance(rec.support, list) else [rec.support]
        return [self._roi_centers[np.sort(np.asarray(sp, dtype=np.int64))] for sp in supports]

    def _fuse(self, idx: NDArray[np.int64], detections: list[NDArray[np.float64]]) -> None:
        """Fuse each sub-env of ``idx``'s reading into its map."""
        envs = [self.envs[i] for i in idx.tolist()]
        # As ActiveMappingEnv._fuse: align with earlier readings first, with noisy odometry.
        for env, det in zip(envs, detections, strict=True):
            env.pose = env.aligned(env.pose, det)
        fuse_batch(
            self.log_odds,
            self.views,
            self.hits,
            idx,
            [env.pose for env in envs],
            detections,
            self.world,
            self.roi,
            self._fusion,
            self._obstacle_radius,
        )

    def _score(self, rows: NDArray[np.int64] | None = None) -> None:
        """Score every map, or those of ``rows`` (each map's score is its own)."""
        sel = slice(None) if rows is None else rows
        resolved, fps, nblobs = score_batch(
            self.log_odds[sel],
            self.world,
            self._fusion.occupied,
            self._poles[sel],
            self._counts[sel],
            self._walls[sel],
            self._wall_counts[sel],
            self._tolerance,
        )
        self._resolved[sel], self._fps[sel], self._nblobs[sel] = resolved, fps, nblobs

    def _values(self, initial: bool = False) -> NDArray[np.float64]:
        cfg = self.rewards
        if self._infogain:
            return infogain_values(
                self.log_odds, self.views, self.world, self._fusion.occupied, cfg
            )
        res = self._resolved & self._valid
        n_res = res.sum(axis=1)
        exact = (n_res == self._counts) & (self._fps == 0)
        value = (
            cfg.resolve * n_res
            + cfg.shadowed_bonus * (res & self._shadowed).sum(axis=1)
            - cfg.false_positive * self._fps
            + cfg.exact * exact
        )
        if not initial:
            value = value - cfg.unresolved * (self._counts - n_res)
        return value.astype(np.float64)

    # ------------------------------------------------------------------ observation, info
    def _observation(self, rows: NDArray[np.int64] | None = None) -> dict[str, NDArray[Any]]:
        """The batched observation, of every sub-env or of ``rows`` only."""
        envs = self.envs if rows is None else [self.envs[i] for i in rows.tolist()]
        log_odds = self.log_odds if rows is None else self.log_odds[rows]
        views = self.views if rows is None else self.views[rows]
        n = len(envs)
        occupancy = np.empty((n, 1, EGO_CELLS, EGO_CELLS), np.uint8)
        observed = np.empty((n, 1, EGO_CELLS, EGO_CELLS), np.uint8)
        poses = np.array([[e.pose.x, e.pose.y, e.pose.heading] for e in envs]).reshape(n, 3)
        egocentric_batch(log_odds, views, poses, self.envs[0].ego_grid, occupancy, observed)
        x0, y0 = self.world.origin
        w, h = self.world.width, self.world.height
        pose = np.stack(
            [
                np.clip(2.0 * (poses[:, 0] - x0) / w - 1.0, -1.0, 1.0),
                np.clip(2.0 * (poses[:, 1] - y0) / h - 1.0, -1.0, 1.0),
                np.cos(poses[:, 2]),
                np.sin(poses[:, 2]),
            ],
            axis=1,
        ).astype(np.float32)
        return {"occupancy": occupancy, "observed": observed, "pose": pose}

    def _info(self, rows: NDArray[np.int64] | None = None) -> dict[str, Any]:
        """The single env's info, batched as SyncVectorEnv batches it (``_key`` masks).

        ``rows``: of those sub-envs only, in that order.
        """
        envs = self.envs if rows is None else [self.envs[i] for i in rows.tolist()]
        sel = slice(None) if rows is None else rows
        resolved, valid, shadowed = self._resolved[sel], self._valid[sel], self._shadowed[sel]
        # Copies: the info outlives this step's scores.
        nblobs, counts, fps = (a[sel].copy() for a in (self._nblobs, self._counts, self._fps))
        n = len(envs)
        res = resolved & valid
        n_res = res.sum(axis=1)
        # Pose.as_array of each sub-env, stacked: the same float64 (x, y, heading) rows.
        pose = np.array([(e.pose.x, e.pose.y, e.pose.heading) for e in envs]).reshape(n, 3)
        true_pose = np.array(
            [(e.true_pose.x, e.true_pose.y, e.true_pose.heading) for e in envs]
        ).reshape(n, 3)
        info: dict[str, Any] = {
            "moves": np.array([e.moves for e in envs], dtype=np.int64),
            "path_length": np.array([e.path_length for e in envs], dtype=np.float64),
            "blocked": np.array([e.blocked for e in envs], dtype=bool),
            "pose": pose,
            "blobs": nblobs,
            "n_poles": counts,
            "poles_resolved": n_res,
            "shadowed_at_start": shadowed.sum(axis=1),
            "shadowed_resolved": (res & shadowed).sum(axis=1),
            "false_positives": fps,
            "exact_map": (n_res == counts) & (fps == 0),
            "true_pose": true_pose,
        }
        mask = np.ones(n, dtype=bool)
        for key in list(info):
            info[f"_{key}"] = mask.copy()
        return info


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(__name__, {"make_batched_v1": "make_batched"})
