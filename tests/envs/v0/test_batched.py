"""The batched vector env: spaces, autoreset, determinism, and agreement with SyncVectorEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from _compare import same
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import sonar_env  # noqa: F401  (registers)
from sonar_env import Pose, Scene
from sonar_env.envs import ENV_ID, MAX_EPISODE_STEPS
from sonar_env.envs.v0.batched import BatchedSonarMappingEnv
from sonar_env.robot import Action

N = 4


def _actions(space, rng, steps):
    space.seed(int(rng.integers(1 << 31)))
    return [space.sample() for _ in range(steps)]


def _rollout(env, seed, actions):
    out = [env.reset(seed=seed)]
    out += [env.step(a) for a in actions]
    return out


def _obs_equal(key, a, b):
    # The image is |coefficients|: the batch's back substitution and the single solve's
    # LAPACK trtrs round differently in the last float32 bit. The rest is exact.
    if key == "image":
        return a.shape == b.shape and np.allclose(a, b, rtol=0, atol=1e-5)
    return np.array_equal(a, b)


def _agreement(kwargs, seed=3, steps=30):
    """Fractions of (step, sub-env) whose observation and reward match SyncVectorEnv's."""
    batched = BatchedSonarMappingEnv(N, max_episode_steps=MAX_EPISODE_STEPS, **kwargs)
    sync = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="sync", **kwargs)
    actions = _actions(batched.action_space, np.random.default_rng(seed), steps)
    ours, theirs = _rollout(batched, seed, actions), _rollout(sync, seed, actions)
    batched.close()
    sync.close()
    same_obs = same_reward = 0
    for t, (a, b) in enumerate(zip(ours, theirs, strict=True)):
        if t:  # step results: episode ends come from actions and time, never from rounding
            assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
            assert a[1].dtype == np.float64 and a[2].dtype == np.bool_ and a[3].dtype == np.bool_
            same_reward += int(np.isclose(a[1], b[1], rtol=0, atol=1e-9).sum())
        assert a[-1].keys() == b[-1].keys()
        for i in range(N):
            same_obs += all(_obs_equal(k, a[0][k][i], b[0][k][i]) for k in b[0])
    return same_obs / (len(ours) * N), same_reward / (steps * N)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"action_type": "continuous"},
        {"reward": "infogain"},
        {"geometry": "paper"},
        {"observe_image": True, "observe_echoes": True},
    ],
    ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()) or "default",
)
def test_agrees_with_sync_vector_env(kwargs):
    # The batched single-precision OMP may in principle pick another atom on a near tie
    # (the batch's correlation is a matrix product, the single env's a matrix-vector
    # product); everything else is the same arithmetic. In practice every step matches.
    obs, reward = _agreement(kwargs)
    assert obs >= 0.9 and reward >= 0.9, (obs, reward)


def test_default_config_matches_sync_bit_for_bit():
    obs, reward = _agreement({}, seed=11, steps=40)
    assert obs == 1.0 and reward == 1.0


def test_spaces_shapes_and_dtypes():
    env = BatchedSonarMappingEnv(N, max_episode_steps=MAX_EPISODE_STEPS)
    single = gym.make(ENV_ID)
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.observation_space == batch_space(single.observation_space, N)
    assert env.action_space == batch_space(single.action_space, N)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert all(info[f"_{k}"].all() for k in info if not k.startswith("_"))
    for _ in range(5):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert reward.shape == term.shape == trunc.shape == (N,)
        assert info["pose"].shape == (N, 3) and info["resolved"].dtype == np.int64
    env.close()
    single.close()


def test_seeded_runs_are_identical_and_seeds_differ():
    env = BatchedSonarMappingEnv(N, max_episode_steps=MAX_EPISODE_STEPS)
    actions = _actions(env.action_space, np.random.default_rng(0), 25)
    first = _rollout(env, 7, actions)
    assert same(first, _rollout(env, 7, actions))
    assert not same(first, _rollout(env, 8, actions))
    # Sub-env i is seeded seed + i, as SyncVectorEnv seeds it: sub-envs differ.
    obs = first[0][0]["occupancy"]
    assert not np.array_equal(obs[0], obs[1])


def test_autoreset_next_step_and_truncation():
    env = BatchedSonarMappingEnv(N, max_episode_steps=MAX_EPISODE_STEPS)
    env.reset(seed=1)
    stop_first = np.array([Action.STOP] + [Action.ACQUIRE] * (N - 1))
    _, reward, term, trunc, _ = env.step(stop_first)
    assert term.tolist() == [True] + [False] * (N - 1) and not trunc.any()
    # The next step resets sub-env 0 whatever its action: reward 0, a fresh episode.
    _, reward, term, trunc, info = env.step(np.full(N, Action.FORWARD))
    assert reward[0] == 0.0 and not term[0] and not trunc[0] and info["moves"][0] == 0
    steps = 2
    while not trunc[1:].any():
        _, reward, term, trunc, info = env.step(np.full(N, Action.ACQUIRE))
        steps += 1
    assert steps == MAX_EPISODE_STEPS and trunc[1:].all() and not trunc[0] and not term.any()
    env.close()


def test_reset_options_and_mask():
    env = BatchedSonarMappingEnv(N, max_episode_steps=None)
    scene, pose = Scene([(0.65, 0.5), (0.72, 0.52)]), Pose(0.05, 0.5, 0.0)
    _, info = env.reset(seed=0, options={"scene": scene, "pose": pose})
    assert info["n_obstacles"].tolist() == [2] * N
    assert np.allclose(info["pose"], [[0.05, 0.5, 0.0]] * N)
    mask = np.array([True] + [False] * (N - 1))
    _, info = env.reset(options={"reset_mask": mask})
    assert info["n_obstacles"][1:].tolist() == [2] * (N - 1)
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"bogus": 1})
    env.close()


def test_make_vec_vector_entry_point_and_close():
    env = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, BatchedSonarMappingEnv)
    assert env.unwrapped.max_episode_steps == MAX_EPISODE_STEPS
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    assert env.closed


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"render_mode": "rgb_array"}, "render"),
        ({"solver": "pinv"}, "solver"),
        ({"reward": "bogus"}, "reward"),
    ],
)
def test_rejects_what_it_does_not_support(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BatchedSonarMappingEnv(2, **kwargs)


def test_rejects_bad_actions():
    env = BatchedSonarMappingEnv(2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.array([0, 11]))
    with pytest.raises(ValueError, match="num_envs"):
        env.step(np.array([1, 1, 1]))
    env.close()


def test_acquire_batch_matches_acquire_and_leaves_the_same_rng_state():
    from sonar_env.acoustics.simulator import EchoSimulator

    sim = EchoSimulator()
    env = BatchedSonarMappingEnv(1)
    scenes, poses = [], []
    for seed in range(6):
        env.reset(seed=seed)
        scenes.append(env._scenes[0])
        poses.append(env._true_pose[0])
    scenes.append(Scene())  # an empty scene pads like any other
    poses.append(Pose(0.1, 0.5, 0.2))
    env.close()
    one = [np.random.default_rng(s) for s in range(len(scenes))]
    many = [np.random.default_rng(s) for s in range(len(scenes))]
    many[-1] = one[-1] = None
    expected = np.stack([sim.acquire(s, p, r) for s, p, r in zip(scenes, poses, one, strict=True)])
    assert np.array_equal(sim.acquire_batch(scenes, poses, many), expected)
    assert all(
        a is None or a.bit_generator.state == b.bit_generator.state
        for a, b in zip(one, many, strict=True)
    )
    samples = np.concatenate([np.arange(500, 900), np.arange(5000, 5100), [16383]])
    again = [np.random.default_rng(s) for s in range(len(scenes) - 1)] + [None]
    part = sim.acquire_batch(scenes, poses, again, samples)
    assert np.array_equal(part, expected.reshape(len(scenes), -1)[:, samples])
