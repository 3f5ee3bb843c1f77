"""agents.make_vec_env: SB3's VecEnv over the batched env, against SB3's DummyVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import sonar_env  # noqa: F401
from agents.sb3.vec_env import GymnasiumVecEnvAdapter, _info_list, make_vec_env

V1 = "sonar_env/SonarMapping-v1"


def _same_obs(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(
    ("env_id", "workers", "kw"),
    [
        (V1, 1, {"task": "cluster", "max_steps": 6}),
        (V1, 2, {"task": "cluster", "max_steps": 6}),
        # Domain randomisation and odometry noise (test split): an episode the step limit
        # cuts draws its next one's layout, rig and air between its last capture's noise
        # key and the next episode's first, inside one batched step.
        (V1, 1, {"task": "cluster", "split": "test", "max_steps": 4}),
        # Walls: the simulator's per-capture path takes the keys drawn beforehand too.
        (V1, 1, {"task": "room", "max_steps": 3}),
        ("sonar_env/SonarMapping-v0", 1, {"max_steps": 6}),
    ],
)
def test_adapter_matches_dummy_vec_env(env_id: str, workers: int, kw: dict) -> None:
    # v1 resets ended episodes inside the step (SAME_STEP), sharded too; v0 by a masked reset.
    n = 3
    adapter = make_vec_env(env_id, n, seed=11, workers=workers, **kw)
    dummy = DummyVecEnv([lambda: gym.make(env_id, **kw) for _ in range(n)])
    dummy.seed(11)
    assert isinstance(adapter, VecEnv)
    assert _same_obs(adapter.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    n_actions = int(adapter.action_space.n)  # type: ignore[attr-defined]
    ends = truncations = 0
    for t in range(24):
        actions = rng.integers(1, n_actions, n)
        actions[rng.random(n) < 0.15] = 0  # STOP now and then: terminations and truncations
        oa, ra, da, ia = adapter.step(actions)
        od, rd, dd, idd = dummy.step(actions)
        assert _same_obs(oa, od), t
        np.testing.assert_array_equal(ra, rd)
        np.testing.assert_array_equal(da, dd)
        for x, y in zip(ia, idd, strict=True):
            assert x.keys() == y.keys()
            for k in x:
                if k == "terminal_observation":
                    assert _same_obs(x[k], y[k])
                else:
                    np.testing.assert_array_equal(np.asarray(x[k]), np.asarray(y[k]), err_msg=k)
            truncations += bool(x["TimeLimit.truncated"])
        ends += int(da.sum())
    assert ends >= 3 and truncations >= 1  # both kinds of episode end were compared
    adapter.close()
    dummy.close()


def test_adapter_reseeds_and_rejects_a_vector_env_without_autoreset() -> None:
    adapter = make_vec_env(V1, 2, seed=5, task="cluster")
    first = adapter.reset()
    adapter.seed(5)
    again = adapter.reset()
    assert _same_obs(first, again)
    assert adapter.get_attr("render_mode") == [None, None]
    adapter.close()

    no_reset = gym.vector.SyncVectorEnv(
        [lambda: gym.make("CartPole-v1")], autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    with pytest.raises(ValueError, match="NEXT_STEP or SAME_STEP"):
        GymnasiumVecEnvAdapter(no_reset)
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(V1, 0)


def test_info_list_respects_masks() -> None:
    info = {"a": np.array([1, 2]), "_a": np.array([True, False]), "b": np.array([0.5, 1.5])}
    assert _info_list(info, 2) == [{"a": 1, "b": 0.5}, {"b": 1.5}]
