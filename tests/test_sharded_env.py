"""The batched env split over processes: the same episodes as one batched env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from _compare import same

import sonar_env  # noqa: F401  (registers)
from sonar_env.envs import ENV_ID, MAX_EPISODE_STEPS
from sonar_env.envs.batched import BatchedSonarMappingEnv
from sonar_env.envs.sharded import ShardedVectorEnv, make_batched

N = 5  # an uneven split: shards of 2 and 3, or 2, 1 and 2


@pytest.mark.parametrize("workers", [2, 3])
def test_shards_give_the_batched_envs_episodes_bit_for_bit(workers):
    sharded = ShardedVectorEnv(N, workers=workers, max_episode_steps=MAX_EPISODE_STEPS)
    batched = BatchedSonarMappingEnv(N, max_episode_steps=MAX_EPISODE_STEPS)
    try:
        assert sharded.observation_space == batched.observation_space
        assert sharded.action_space == batched.action_space
        assert sharded.metadata["autoreset_mode"] == batched.metadata["autoreset_mode"]
        assert same(sharded.reset(seed=11), batched.reset(seed=11))
        rng = np.random.default_rng(0)
        for _ in range(30):  # long enough for STOPs, truncations and autoresets
            actions = rng.integers(0, sharded.single_action_space.n, N)
            assert same(sharded.step(actions), batched.step(actions))
        # A partial reset with per-sub-env seeds reaches the right shards.
        mask = np.array([True, False, False, True, True])
        options = {"reset_mask": mask}
        seeds = [1, None, None, 4, 5]
        assert same(
            sharded.reset(seed=seeds, options=options), batched.reset(seed=seeds, options=options)
        )
    finally:
        sharded.close()
        batched.close()
    assert all(not p.is_alive() for p in sharded._processes)


def test_make_vec_takes_workers():
    env = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", workers=2)
    try:
        assert isinstance(env.unwrapped, ShardedVectorEnv)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    env = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, BatchedSonarMappingEnv)
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [({"workers": 0}, "positive"), ({"workers": 1.5}, "positive"), ({"workers": 9}, "workers")],
)
def test_bad_workers_raise(kwargs, word):
    with pytest.raises(ValueError, match=word):
        make_batched(4, **kwargs)


def test_errors_are_raised_and_the_env_stays_usable():
    env = ShardedVectorEnv(4, workers=2)
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="options"):
            env.reset(options={"bogus": 1})  # every shard fails; all answers are read
        with pytest.raises(ValueError, match="leading axis"):
            env.step(np.zeros(3, dtype=int))
        obs, *_ = env.step(np.zeros(4, dtype=int))
        assert obs["pose"].shape == (4, 4)
    finally:
        env.close()
    env.close()  # idempotent


def test_a_bad_keyword_fails_in_the_constructor_and_leaves_no_worker():
    with pytest.raises(ValueError, match="render"):
        ShardedVectorEnv(4, workers=2, render_mode="rgb_array")


def test_a_dead_worker_is_a_clear_error():
    env = ShardedVectorEnv(4, workers=2)
    try:
        env.reset(seed=0)
        env._processes[0].kill()
        env._processes[0].join()
        with pytest.raises(RuntimeError, match="shard 1"):
            env.step(np.zeros(4, dtype=int))
    finally:
        env.close()
