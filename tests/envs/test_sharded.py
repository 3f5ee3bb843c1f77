"""The batched env split over processes: the same episodes as one batched env."""

from __future__ import annotations

import multiprocessing

import gymnasium as gym
import numpy as np
import pytest
from _compare import same

import sonar_env  # noqa: F401  (registers)
from sonar_env.envs import ENV_ID, MAX_EPISODE_STEPS
from sonar_env.envs.sharded import ShardedVectorEnv
from sonar_env.envs.v0.batched import BatchedSonarMappingEnv, make_batched

N = 5  # an uneven split: shards of 2 and 3, or 2, 1 and 2


@pytest.mark.parametrize("workers", [2, 3])
def test_shards_give_the_batched_envs_episodes_bit_for_bit(workers):
    sharded = ShardedVectorEnv(
        N, workers=workers, batched=BatchedSonarMappingEnv, max_episode_steps=MAX_EPISODE_STEPS
    )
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


def _rows_that_ended(step):
    """A SAME_STEP step with ``final_info`` and ``final_obs`` cut to the rows that ended."""
    obs, reward, terminated, truncated, info = step
    info = dict(info)
    ended = info.get("_final_obs")
    if ended is not None:
        info["final_obs"] = {k: v[ended] for k, v in info["final_obs"].items()}
        info["final_info"] = {k: v[ended] for k, v in info["final_info"].items()}
    return obs, reward, terminated, truncated, info


def test_v1_shards_autoreset_in_the_same_step_as_the_batched_env():
    from gymnasium.vector import AutoresetMode

    from sonar_env.envs.active_batched import BatchedActiveMappingEnv

    kw = {"task": "cluster", "max_steps": 4, "autoreset_mode": AutoresetMode.SAME_STEP}
    sharded = ShardedVectorEnv(N, workers=2, batched=BatchedActiveMappingEnv, **kw)
    batched = BatchedActiveMappingEnv(N, **kw)
    try:
        assert same(sharded.reset(seed=3), batched.reset(seed=3))
        rng = np.random.default_rng(2)
        ends = 0
        for _ in range(16):  # STOPs and step-limit cuts, in one shard or both
            actions = rng.integers(1, sharded.single_action_space.n, N)
            actions[rng.random(N) < 0.2] = 0
            a, b = sharded.step(actions), batched.step(actions)
            # Rows that did not end are free in Gymnasium's layout (the shards send the
            # ended rows of final_obs alone); the ended rows and all else agree bit for bit.
            assert same(_rows_that_ended(a), _rows_that_ended(b))
            ends += int(np.sum(a[2] | a[3]))
        assert ends >= 4
    finally:
        sharded.close()
        batched.close()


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
    env = ShardedVectorEnv(4, workers=2, batched=BatchedSonarMappingEnv)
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
    before = set(multiprocessing.active_children())
    with pytest.raises(ValueError, match="render"):
        ShardedVectorEnv(4, workers=2, batched=BatchedSonarMappingEnv, render_mode="rgb_array")
    assert set(multiprocessing.active_children()) <= before


def test_a_bad_action_is_refused_before_any_shard_steps():
    sharded = ShardedVectorEnv(
        3, workers=2, batched=BatchedSonarMappingEnv, max_episode_steps=MAX_EPISODE_STEPS
    )
    batched = BatchedSonarMappingEnv(3, max_episode_steps=MAX_EPISODE_STEPS)
    try:
        assert same(sharded.reset(seed=2), batched.reset(seed=2))
        with pytest.raises(ValueError, match="integers"):
            sharded.step(np.array([0, 0, 99]))  # only the worker's slice is bad
        for actions in ([1, 8, 9], [0, 2, 1], [3, 3, 3]):
            assert same(sharded.step(np.array(actions)), batched.step(np.array(actions)))
    finally:
        sharded.close()
        batched.close()


def test_with_the_image_observation_shards_agree_but_for_float32_rounding():
    # The batched solve's BLAS products round by batch size: the coefficients (the image)
    # may differ in the last float32 bits between shards of 2 and one batch of 4; the
    # supports, and so maps, rewards and infos, do not.
    kwargs = {"observe_image": True, "max_episode_steps": MAX_EPISODE_STEPS}
    sharded = ShardedVectorEnv(4, workers=2, batched=BatchedSonarMappingEnv, **kwargs)
    batched = BatchedSonarMappingEnv(4, **kwargs)
    try:
        results = [(sharded.reset(seed=5), batched.reset(seed=5))]
        rng = np.random.default_rng(1)
        for _ in range(15):
            actions = rng.integers(0, 10, 4)
            results.append((sharded.step(actions), batched.step(actions)))
        for a, b in results:
            obs_a, obs_b = a[0], b[0]
            np.testing.assert_allclose(obs_a.pop("image"), obs_b.pop("image"), atol=1e-5)
            assert same(a, b)
    finally:
        sharded.close()
        batched.close()


def test_a_dead_worker_is_a_clear_error():
    env = ShardedVectorEnv(4, workers=2, batched=BatchedSonarMappingEnv)
    try:
        env.reset(seed=0)
        env._processes[0].kill()
        env._processes[0].join()
        with pytest.raises(RuntimeError, match="shard 1"):
            env.step(np.zeros(4, dtype=int))
    finally:
        env.close()
