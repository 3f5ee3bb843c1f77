"""The batched env split into shards stepped by threads of this process (GIL released).

Each shard is a batched env of its own; a step runs every shard's step in its own thread.
The compiled kernels (``sonar_env._jit.jit``: ``nogil=True``) and numpy's large products
release the GIL, so the shards' captures, solves, fusion and observations run at once on
several cores while their Python parts take turns; nothing is pickled or piped.
"""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from sonar_env.envs.sharded import join_resets, join_steps
from sonar_env.envs.vector import VectorStep, reset_arguments


class ThreadedVectorEnv(VectorEnv):
    """``num_envs`` SonarMapping envs as ``workers`` batched shards, one thread each.

    Sub-env ``i`` is the batched env's sub-env ``i`` (``reset(seed=s)`` seeds it ``s +
    i``), so episodes, observations, rewards and infos are those of one batched env of
    ``num_envs``, concatenated in sub-env order, as :class:`~sonar_env.envs.sharded.
    ShardedVectorEnv` gives them. BLAS runs on one thread per shard (the caller's
    :func:`sonar_env.blas.single_thread_blas`).

    Raises:
        ValueError: On bad ``num_envs``, ``workers`` or actions (checked before any shard
            steps).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012  (VectorEnv declares it so)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(self, num_envs: int, *, workers: int = 2, batched: Any, **kwargs: Any) -> None:
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if int(workers) != workers or not 1 <= workers <= num_envs:
            raise ValueError(
                f"workers must be an integer in [1, num_envs={num_envs}], got {workers!r}"
            )
        self.num_envs = int(num_envs)
        self.render_mode = None
        self._bounds = [round(w * self.num_envs / workers) for w in range(int(workers) + 1)]
        self._sizes = [hi - lo for lo, hi in itertools.pairwise(self._bounds)]
        self._shards = [batched(n, **kwargs) for n in self._sizes]
        self._pool = ThreadPoolExecutor(max_workers=int(workers), thread_name_prefix="sonar")
        first = self._shards[0]
        self.metadata = {**type(self).metadata, **getattr(first, "metadata", {})}
        self.single_observation_space = first.single_observation_space
        self.single_action_space = first.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``), as the batched env."""
        seeds, mask, rest = reset_arguments(seed, options, self.num_envs)
        jobs = [
            self._pool.submit(
                shard.reset, seed=seeds[lo:hi], options={**rest, "reset_mask": mask[lo:hi]}
            )
            for shard, (lo, hi) in zip(self._shards, itertools.pairwise(self._bounds), strict=True)
        ]
        return join_resets([job.result() for job in jobs], self._sizes)

    def step(self, actions: NDArray[Any]) -> VectorStep:
        """Step every shard at once, each in its thread; results in sub-env order."""
        actions = self._shards[0].check_actions(actions, self.num_envs)
        jobs = [
            self._pool.submit(shard.step, actions[lo:hi])
            for shard, (lo, hi) in zip(self._shards, itertools.pairwise(self._bounds), strict=True)
        ]
        return join_steps([job.result() for job in jobs], self._sizes)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the shards and the threads."""
        self._pool.shutdown(wait=True)
        for shard in self._shards:
            shard.close()
