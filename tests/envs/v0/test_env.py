"""The Gymnasium env: checkers, determinism, pickling, vectorisation, shadows and moves."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from _compare import same

import sonar_env  # noqa: F401  (registers)
from sonar_env import Pose, Scene
from sonar_env.envs import ENV_ID, SonarMappingEnv, register_envs
from sonar_env.robot import Action

VARIANTS = [
    {},
    {"action_type": "continuous"},
    {"reward": "infogain"},
    {"geometry": "paper"},
    {"difficulty": "hard"},
    {"observe_image": True, "observe_echoes": True},
]


@pytest.mark.parametrize(
    "kwargs", VARIANTS, ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()) or "default"
)
def test_checkers_pass_without_warnings(kwargs):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    # make() of v0 carries one notice, Gymnasium's own: a later version (v2, the latest)
    # supersedes it. The checkers add none.
    with warnings.catch_warnings(record=True) as made:
        warnings.simplefilter("always")
        envs = gym.make(ENV_ID, **kwargs), gym.make(ENV_ID, **kwargs)
    assert {str(w.message) for w in made} <= {
        f"\x1b[33mWARN: The environment {ENV_ID} is out of date. You should consider upgrading "
        "to version `v2`.\x1b[0m"
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(envs[0].unwrapped)
        sb3_check(envs[1])


def _rollout(seed, steps=50, **kwargs):
    env = gym.make(ENV_ID, **kwargs)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs, r, term, trunc, info["resolved"], info["false_positives"]))
        if term or trunc:
            out.append(env.reset()[0])
    return out


def test_seeded_rollout_is_identical_bit_for_bit():
    assert same(_rollout(123), _rollout(123))
    assert not same(_rollout(123, 5), _rollout(124, 5))


def test_pose_noise_is_seeded_too():
    from sonar_env.robot import MotionConfig

    motion = MotionConfig(pose_noise_xy=0.005, pose_noise_heading=0.01)
    assert same(_rollout(5, 20, motion=motion), _rollout(5, 20, motion=motion))


def test_registration_is_idempotent_and_has_spec():
    register_envs()
    register_envs()
    spec = gym.spec(ENV_ID)
    assert spec.max_episode_steps == 20


def test_env_pickles_and_keeps_working():
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(Action.ORBIT_LEFT)
    b = clone.step(Action.ORBIT_LEFT)
    assert same(a[0], b[0]) and a[1] == b[1]


def test_sync_and_async_vector_envs_agree():
    outs = []
    for mode in ("sync", "async"):
        v = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode)
        obs, _ = v.reset(seed=3)
        trace = [obs]
        for a in ([8, 9], [2, 1], [0, 4], [5, 6]):
            trace.append(v.step(np.array(a))[:3])
        v.close()
        outs.append(trace)
    assert same(outs[0], outs[1])


@pytest.mark.parametrize("mode", ["rgb_array"])
def test_render_rgb_array(mode):
    env = gym.make(ENV_ID, render_mode=mode)
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] >= 200 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 4


def test_human_render_runs_headless(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = gym.make(ENV_ID, render_mode="human")
    env.reset(seed=1)
    env.step(Action.ORBIT_LEFT)
    env.close()


def test_observation_never_leaks_ground_truth():
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"occupancy", "observed", "pose"}
    assert obs["occupancy"].shape == (1, 40, 40) and obs["occupancy"].dtype == np.uint8


def test_fixed_scene_through_reset_options():
    env = gym.make(ENV_ID)
    scene = Scene([(0.65, 0.5), (0.72, 0.52)])
    _, info = env.reset(seed=0, options={"scene": scene, "pose": Pose(0.05, 0.5, 0.0)})
    assert info["n_obstacles"] == 2
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"scenery": scene})


def test_bad_arguments_say_what_is_wrong():
    with pytest.raises(ValueError, match="reward"):
        SonarMappingEnv(reward="points")
    with pytest.raises(ValueError, match="render_mode"):
        SonarMappingEnv(render_mode="ascii")
    env = SonarMappingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(42)


def test_stop_terminates_and_charges_unresolved():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    _, r, term, trunc, info2 = env.step(Action.STOP)
    assert term and not trunc
    assert r <= -(info2["n_obstacles"] - info2["resolved"]) + 1e-9


def test_single_pose_misses_shadowed_obstacle_and_sideways_orbit_resolves_it():
    """The defaults: the static reading misses what hides; looking from the side finds it."""
    env = SonarMappingEnv()
    start = Pose(0.05, 0.5, 0.0)
    # A pole 60 cm ahead with a second one 7 cm behind it on the same line of sight.
    scene = Scene([(0.65, 0.5), (0.72, 0.5)])
    _, info = env.reset(seed=0, options={"scene": scene, "pose": start})
    assert info["shadowed_at_start"] == 1
    assert info["resolved"] == 1 and info["shadowed_resolved"] == 0
    for a in (Action.ORBIT_LEFT, Action.ORBIT_LEFT):
        _, _, _, _, info = env.step(a)
    assert info["shadowed_resolved"] == 1 and info["exact_map"]


def test_invalid_actions_are_refused_not_taken_for_stop():
    env = SonarMappingEnv()
    env.reset(seed=0)
    for bad in (0.7, -0.4, "0", None, 10, np.array([1, 2])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    assert env.step(np.int64(1))[2] is False


def test_truncation_charges_what_is_left_unresolved():
    env = gym.make(ENV_ID)
    env.reset(seed=0, options={"scene": Scene([(0.65, 0.5), (0.72, 0.5)]), "pose": Pose(0.05, 0.5)})
    rewards = []
    for _ in range(20):
        _, r, term, trunc, info = env.step(Action.ACQUIRE)
        rewards.append(r)
    assert trunc and not term and info["resolved"] == 1
    assert rewards[-1] <= -2.0 < rewards[-2]


def test_start_pose_must_be_allowed():
    env = SonarMappingEnv()
    with pytest.raises(ValueError, match="cannot stand"):
        env.reset(seed=0, options={"scene": Scene([(0.3, 0.5)]), "pose": Pose(0.1, 0.5)})


def test_every_geometry_and_difficulty_can_be_drawn():
    for geometry in ("arena", "paper"):
        for difficulty in ("easy", "medium", "hard"):
            env = SonarMappingEnv(geometry=geometry, difficulty=difficulty)
            for seed in range(5):
                env.reset(seed=seed)
