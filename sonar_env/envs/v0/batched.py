"""SonarMapping as a natively batched vector env: one acquisition, solve and fusion per step."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from sonar_env.envs.v0.sonar_mapping import SonarMappingEnv, encode_maps
from sonar_env.envs.vector import VectorStep, check_actions, check_batch_arguments, reset_arguments
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import fuse_batch, score_batch
from sonar_env.robot import Action, motion_cost
from sonar_env.scene import Scene

#: Solvers whose batch solve is vectorised over the batch (recon._greedy).
BATCHED_SOLVERS = ("omp", "ols")


class BatchedSonarMappingEnv(VectorEnv[dict[str, NDArray[Any]], NDArray[Any], NDArray[Any]]):
    """``num_envs`` SonarMapping envs stepped as one batch.

    ## Description

    ``num_envs`` copies of :class:`~sonar_env.envs.v0.sonar_mapping.SonarMappingEnv` stepped
    together. Each step runs one batched acquisition (:meth:`EchoSimulator.acquire_batch`),
    one baseband transform of the range-gated samples, one batched OMP solve, one compiled
    map fusion call and one compiled score for all sub-envs, instead of ``num_envs`` of
    each.
    Scene generation, motion and every random number stay per sub-env, from its own
    ``np_random``: seeded with ``s``, sub-env ``i`` is seeded ``s + i`` as in
    :class:`gymnasium.vector.SyncVectorEnv`, and the episodes are those of a
    ``SyncVectorEnv`` of ``gym.make`` envs: captures are bit for bit the single env's, and
    so are maps, rewards and infos as long as the batched single-precision OMP picks the
    atoms the one-signal solve picks (it did on every step tested; a near tie could differ).
    The optional ``image`` differs in the last float32 bit (batched back substitution).

    ## Action Space

    ``batch_space`` of the single env's: ``MultiDiscrete([10] * num_envs)`` by default.

    ## Observation Space

    ``batch_space`` of the single env's ``Dict``: every key gets a leading ``num_envs`` axis.

    ## Rewards

    As the single env, per sub-env, ``float64`` of shape ``(num_envs,)``.

    ## Starting State

    As the single env. ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``;
    ``options`` (``scene``, ``pose``, ``reset_mask``) apply as in ``SyncVectorEnv``.

    ## Episode End

    Terminated on STOP; truncated after ``max_episode_steps`` (20 from the spec). Autoreset
    is ``NEXT_STEP``: the step after an episode ends resets that sub-env, returns its first
    observation with reward 0, and ignores its action.

    ## Arguments

    ```python
    gymnasium.make_vec("sonar_env/SonarMapping-v0", num_envs=64,
                       vectorization_mode="vector_entry_point", **single_env_kwargs)
    ```

    * ``num_envs``: number of sub-envs.
    * ``workers``: through ``make_vec`` only: ``W > 1`` splits the sub-envs into ``W``
      shards, one per process, this one included
      (:class:`~sonar_env.envs.sharded.ShardedVectorEnv`: the same episodes; on 2 cores
      1.2x to 1.5x the steps per second of 64 envs in one process, 1.4x to 1.8x with 128);
      1 by default.
    * ``max_episode_steps``: truncation length (``None``: never truncate).
    * every keyword of :class:`SonarMappingEnv` except ``render_mode`` (no rendering),
      ``backend`` (the batch is simulated) and the image solvers (``solver`` must be
      ``"omp"`` or ``"ols"``).

    ## Version History

    * v0: initial version.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012  (VectorEnv declares it so)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self, num_envs: int, *, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        check_batch_arguments("BatchedSonarMappingEnv", num_envs, max_episode_steps, kwargs)
        if kwargs.get("solver", "omp") not in BATCHED_SOLVERS:
            raise ValueError(
                f"BatchedSonarMappingEnv solves with {BATCHED_SOLVERS}, "
                f"got solver={kwargs['solver']!r}: "
                "use vectorization_mode='sync' for the image solvers"
            )
        kwargs.pop("render_mode", None)
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        # Sub-envs hold configuration, scene generation, motion and each one's np_random.
        self.envs = [SonarMappingEnv(**kwargs) for _ in range(self.num_envs)]
        first = self.envs[0]
        self.render_mode = None
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._discrete = first.action_type == "discrete"
        self._infogain = first.reward_name == "infogain"
        self._as_image = first.as_image
        self._observe_image = first.observe_image
        self._observe_echoes = first.observe_echoes
        self.world, self.roi, self.rewards = first.world, first.roi, first.rewards
        self._simulator = first.backend.simulator  # type: ignore[attr-defined]

        self._init_sensor(first)
        self._init_map(first)
        n = self.num_envs
        self._scenes: list[Scene] = [Scene()] * n
        self._pose: list[Pose] = [Pose()] * n
        self._true_pose: list[Pose] = [Pose()] * n
        self._k = 0
        self._alloc_obstacles(max(first.scenario_config.n_obstacles[1], 1))
        self._false_positives = np.zeros(n, dtype=np.int64)
        self._moves = np.zeros(n, dtype=np.int64)
        self._blocked = np.zeros(n, dtype=bool)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._max_steps = self.envs[0].max_steps
        self._autoreset = np.zeros(n, dtype=bool)
        self._image = np.zeros((n, self.roi.n_cells), dtype=np.float32)
        self._echoes = np.zeros(
            (n, first.rig.n_tx * first.rig.n_rx * first.rig.n_samples), dtype=np.float32
        )

    def check_actions(self, actions: Any, num_envs: int) -> NDArray[Any]:
        """:func:`check_actions` for this env's action space (the sharded env asks it)."""
        return check_actions(actions, num_envs, self._discrete)

    # ------------------------------------------------------------------ setup
    def _init_sensor(self, env: SonarMappingEnv) -> None:
        sensor = env.sensor
        self._solve = sensor.solve
        self._measure = sensor.measurement  # background, baseband, gate and cast, precomputed
        # As the single env: without the echoes observation only the range gate's samples
        # are noised, rounded and transformed (a third of the capture).
        self._samples = None if self._observe_echoes else sensor.samples

    def _init_map(self, env: SonarMappingEnv) -> None:
        world, roi = self.world, self.roi
        ny, nx = world.shape
        self._ny, self._nx = ny, nx
        self._n_cells = ny * nx
        self._fusion = env.map.config
        self._obstacle_radius = env.map.obstacle_radius
        self._roi_centers = roi.centers
        self._tolerance = env.resolve_tolerance
        n = self.num_envs
        self.log_odds = np.zeros((n, self._n_cells))
        self.views = np.zeros((n, self._n_cells), dtype=np.int32)
        self.hits = np.zeros((n, self._n_cells), dtype=np.int32)
        self._counts = np.zeros(n, dtype=np.int64)  # obstacles per sub-env

    def _alloc_obstacles(self, k: int) -> None:
        """Per-obstacle arrays padded to ``k`` obstacles (grown when a scene has more)."""
        if k <= self._k:
            return
        n, old = self.num_envs, self._k
        grow = [(n, k)]

        def pad(a: NDArray[Any] | None, shape: tuple[int, ...]) -> NDArray[Any]:
            out = np.zeros(shape, dtype=bool)
            if a is not None and old:
                out[..., :old] = a
            return out

        self._valid = pad(getattr(self, "_valid", None), *grow)
        self._resolved = pad(getattr(self, "_resolved", None), *grow)
        self._shadowed_at_start = pad(getattr(self, "_shadowed_at_start", None), *grow)
        obstacles = getattr(self, "_obstacles", np.zeros((n, 0, 2)))
        self._obstacles = np.zeros((n, k, 2))
        self._obstacles[:, :old] = obstacles
        self._k = k

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``) and acquire once each."""
        seeds, mask, options = reset_arguments(seed, options, self.num_envs)
        idx = np.flatnonzero(mask)
        for i in idx:
            gym.Env.reset(self.envs[i], seed=seeds[i])
            self._begin_episode(int(i), options)
        self._acquire_and_fuse(idx)
        self._score_into_state(idx)
        self._autoreset[idx] = False
        return self._observation(), self._info()

    def step(self, actions: NDArray[Any]) -> VectorStep:
        """Step every sub-env; those whose episode ended last step are reset instead."""
        actions = check_actions(actions, self.num_envs, self._discrete)
        n = self.num_envs
        resetting = self._autoreset.copy()
        stop = np.zeros(n, dtype=bool)
        if self._discrete:
            stop = (actions == Action.STOP) & ~resetting
        cost = np.zeros(n)
        entropy_before = self._entropy() if self._infogain else np.zeros(n)
        movers, targets, reached = [], [], []
        for i in range(n):
            if resetting[i]:
                self._begin_episode(i, {})
            elif not stop[i]:
                target, pose = self._motion(i, actions[i])
                movers.append(i)
                targets.append(target)
                reached.append(pose)
        if movers:
            self._move(np.asarray(movers), targets, reached, cost)
        acquiring = np.flatnonzero(~stop)
        self._acquire_and_fuse(acquiring)
        stepped = ~resetting
        reward = np.zeros(n)
        reward -= self.rewards.step + self.rewards.motion * cost
        reward -= self.rewards.blocked * self._blocked
        reward[stop] = 0.0
        self._elapsed += stepped
        # As SonarMappingEnv: it truncates itself at max_steps and charges what is left
        # unresolved then; the spec's max_episode_steps may only cut episodes shorter.
        limit = self._max_steps
        if self.max_episode_steps is not None:
            limit = min(limit, self.max_episode_steps)
        truncated = stepped & ~stop & (self._elapsed >= limit)
        reward += self._mapping_reward(stop, entropy_before, stop | truncated)
        reward[resetting] = 0.0
        terminated = stop.copy()
        self._autoreset = terminated | truncated
        return self._observation(), reward, terminated, truncated, self._info()

    def close_extras(self, **kwargs: Any) -> None:
        """Close the sub-envs (their simulated backends)."""
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ per sub-env
    def _begin_episode(self, i: int, options: dict[str, Any]) -> None:
        """SonarMappingEnv.reset up to the first acquisition (which is batched)."""
        scenario = self.envs[i].scenario(options)
        scene, start = scenario.scene, scenario.start
        self._scenes[i] = scene
        self._pose[i] = self._true_pose[i] = start
        shadowed = (
            scenario.shadowed
            if scenario.shadowed is not None
            else self.envs[i].shadowed(scene, start)
        )
        k = len(scene)
        self._alloc_obstacles(k)
        self.log_odds[i] = 0.0
        self.views[i] = 0
        self.hits[i] = 0
        self._valid[i] = False
        self._valid[i, :k] = True
        self._shadowed_at_start[i] = False
        self._shadowed_at_start[i, :k] = shadowed
        self._resolved[i] = False
        self._obstacles[i, :k] = scene.centers
        self._counts[i] = k
        self._false_positives[i] = 0
        self._moves[i] = 0
        self._blocked[i] = False
        self._elapsed[i] = 0

    def _motion(self, i: int, action: Any) -> tuple[Pose, Pose]:
        """SonarMappingEnv.step's commanded pose and the pose truly reached."""
        env = self.envs[i]
        pose, true_pose = self._pose[i], self._true_pose[i]
        if self._discrete:
            target = env.robot.target(pose, int(action))
        else:
            target = env.robot.target_continuous(pose, np.asarray(action))
        reached = true_pose
        if target != pose:
            reached = env.robot.execute(true_pose.compose(*pose.relative(target)), env.np_random)
        return target, reached

    def _move(
        self,
        idx: NDArray[np.int64],
        targets: list[Pose],
        reached: list[Pose],
        cost: NDArray[np.float64],
    ) -> None:
        """Robot.allowed for each mover (the single env's very test), then the allowed moves."""
        blocked = [
            not self.envs[i].robot.allowed(pose, self._scenes[i], self.world)
            for i, pose in zip(idx.tolist(), reached, strict=True)
        ]
        self._blocked[idx] = blocked
        for j, i in enumerate(idx.tolist()):
            before, target = self._pose[i], targets[j]
            if not blocked[j] and target != before:
                self._true_pose[i], self._pose[i] = reached[j], target
                self._moves[i] += 1
            cost[i] = motion_cost(before, self._pose[i])

    # ------------------------------------------------------------------ batched hot path
    def _acquire_and_fuse(self, idx: NDArray[np.int64]) -> None:
        if idx.size == 0:
            return
        scenes = [self._scenes[i] for i in idx]
        poses = [self._true_pose[i] for i in idx]
        rngs = [self.envs[i].np_random for i in idx]
        x = self._simulator.acquire_batch(scenes, poses, rngs, self._samples)
        x = x.reshape(len(idx), -1)
        if self._observe_echoes:
            full_scale = float(2 ** (self.envs[0].rig.adc_bits - 1))
            self._echoes[idx] = np.clip(x.astype(np.float32) / full_scale, -1.0, 1.0)
        if self._samples is not None:
            g = self._measure.from_samples(x)  # (B, rows), one fold for the batch
        else:
            g = np.stack([self._measure(capture) for capture in x])
        rec = self._solve(g.T)
        if self._observe_image:
            flat = np.asarray(rec.image, dtype=float).reshape(self.roi.n_cells, -1).T
            peak = flat.max(axis=1, initial=0.0)
            img = np.divide(flat, peak[:, None], out=flat.copy(), where=peak[:, None] > 0)
            self._image[idx] = np.clip(img.astype(np.float32), 0.0, 1.0)
        supports = rec.support if isinstance(rec.support, list) else [rec.support]
        self._fuse(idx, supports)

    def _fuse(self, idx: NDArray[np.int64], supports: list[NDArray[np.int64]]) -> None:
        """OccupancyMap.fuse for the sub-envs ``idx``: one compiled call for the batch."""
        fuse_batch(
            self.log_odds,
            self.views,
            self.hits,
            idx,
            [self._pose[i] for i in idx],
            [self._roi_centers[sp] for sp in supports],
            self.world,
            self.roi,
            self._fusion,
            self._obstacle_radius,
        )

    def _score(self) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """OccupancyMap.score of every sub-env: resolved obstacles (padded), false positives."""
        return score_batch(
            self.log_odds,
            self._obstacles,
            self._counts,
            self.world,
            self._fusion.occupied,
            self._tolerance,
        )

    def _score_into_state(self, idx: NDArray[np.int64]) -> None:
        resolved, fps = self._score()
        self._resolved[idx] = resolved[idx]
        self._false_positives[idx] = fps[idx]

    def _entropy(self) -> NDArray[np.float64]:
        p = np.clip(1.0 / (1.0 + np.exp(-self.log_odds)), 1e-12, 1 - 1e-12)
        return -np.sum(p * np.log2(p) + (1 - p) * np.log2(1 - p), axis=1)

    def _mapping_reward(
        self,
        stop: NDArray[np.bool_],
        entropy_before: NDArray[np.float64],
        final: NDArray[np.bool_],
    ) -> NDArray[np.float64]:
        resolved, fps = self._score()
        cfg = self.rewards
        if self._infogain:
            value = np.where(stop, 0.0, cfg.entropy * (entropy_before - self._entropy()))
        else:
            new, lost = resolved & ~self._resolved, self._resolved & ~resolved
            sh = self._shadowed_at_start
            gained = cfg.resolve * (new.sum(axis=1) - lost.sum(axis=1)) + cfg.shadowed_bonus * (
                (new & sh).sum(axis=1) - (lost & sh).sum(axis=1)
            )
            value = gained - cfg.false_positive * (fps - self._false_positives)
            unresolved = (~resolved & self._valid).sum(axis=1)
            value = np.where(final, value - cfg.unresolved_at_stop * unresolved, value)
        self._resolved, self._false_positives = resolved & self._valid, fps
        return value

    # ------------------------------------------------------------------ observation, info
    def _observation(self) -> dict[str, NDArray[Any]]:
        n, ny, nx = self.num_envs, self._ny, self._nx
        if self._as_image:
            occupancy = np.empty((n, 1, ny, nx), np.uint8)
            observed = np.empty((n, 1, ny, nx), np.uint8)
            encode_maps(
                self.log_odds.reshape(-1),
                self.views.reshape(-1),
                occupancy.reshape(-1),
                observed.reshape(-1),
            )
            obs: dict[str, NDArray[Any]] = {"occupancy": occupancy, "observed": observed}
        else:
            occ = 1.0 / (1.0 + np.exp(-self.log_odds))
            seen = np.minimum(self.views, 15)
            obs = {
                "occupancy": occ.astype(np.float32),
                "observed": (seen / 15.0).astype(np.float32),
            }
        x0, y0 = self.world.origin
        w, h = self.world.width, self.world.height
        pose = np.array(
            [
                [
                    2.0 * (p.x - x0) / w - 1.0,
                    2.0 * (p.y - y0) / h - 1.0,
                    math.cos(p.heading),
                    math.sin(p.heading),
                ]
                for p in self._pose
            ]
        )
        obs["pose"] = np.clip(pose.astype(np.float32), -1.0, 1.0)
        if self._observe_image:
            obs["image"] = self._image.copy()
        if self._observe_echoes:
            obs["echoes"] = self._echoes.copy()
        return obs

    def _info(self) -> dict[str, Any]:
        """The single env's info, batched as SyncVectorEnv batches it (``_key`` masks)."""
        n = self.num_envs
        valid, res, sh = self._valid, self._resolved, self._shadowed_at_start
        n_obstacles = valid.sum(axis=1)
        shadow_masks = np.empty(n, dtype=object)
        resolved_masks = np.empty(n, dtype=object)
        for i in range(n):
            k = int(n_obstacles[i])
            shadow_masks[i] = tuple(sh[i, :k].tolist())
            resolved_masks[i] = tuple(res[i, :k].tolist())
        n_resolved = res.sum(axis=1)
        info: dict[str, Any] = {
            "n_obstacles": n_obstacles,
            "resolved": n_resolved,
            "shadowed_at_start": sh.sum(axis=1),
            "shadowed_resolved": (res & sh).sum(axis=1),
            "false_positives": self._false_positives.copy(),
            "exact_map": (n_resolved == n_obstacles) & (self._false_positives == 0),
            "moves": self._moves.copy(),
            "blocked": self._blocked.copy(),
            "shadowed_start_mask": shadow_masks,
            "resolved_mask": resolved_masks,
            "pose": np.array([[p.x, p.y, p.heading] for p in self._pose]),
        }
        mask = np.ones(n, dtype=bool)
        for key in list(info):
            info[f"_{key}"] = mask.copy()
        return info


def make_batched(
    num_envs: int, *, workers: int = 1, context: str | None = None, **kwargs: Any
) -> VectorEnv:
    """The registered ``vector_entry_point`` of v0: the batched env, in-process or sharded.

    Args:
        num_envs: Number of sub-envs.
        workers: Processes to spread them over, this one included (1: the batched env in
            this process).
        context: The multiprocessing start method of the workers (None: the platform's).
        **kwargs: Keywords of :class:`BatchedSonarMappingEnv`.
    """
    from sonar_env.envs.sharded import ShardedVectorEnv

    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if workers == 1:
        return BatchedSonarMappingEnv(num_envs, **kwargs)
    return ShardedVectorEnv(
        num_envs, workers=int(workers), context=context, batched=BatchedSonarMappingEnv, **kwargs
    )
