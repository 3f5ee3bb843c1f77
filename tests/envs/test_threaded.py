"""The batched env split into shards stepped by threads: the same episodes as one batched env."""

from __future__ import annotations

import numpy as np
import pytest
from _compare import same
from gymnasium.vector import AutoresetMode

from sonar_env.envs import active_batched
from sonar_env.envs.active_batched import BatchedActiveMappingEnv, make_batched
from sonar_env.envs.threaded import ThreadedVectorEnv

N = 5  # shards of 2 and 3


def _rows_that_ended(step):
    """A SAME_STEP step with final_obs and final_info cut to the rows that ended.

    Gymnasium's layout leaves the other rows free: a shard where nothing ended sends none.
    """
    obs, reward, terminated, truncated, info = step
    info = dict(info)
    if "final_obs" in info:
        ended = info["_final_obs"]
        info["final_obs"] = {k: v[ended] for k, v in info["final_obs"].items()}
        info["final_info"] = {k: v[ended] for k, v in info["final_info"].items()}
    return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_threaded_shards_give_the_batched_envs_episodes_bit_for_bit(mode):
    # The test split: a simulator per episode, odometry noise and the alignment.
    kw = {"task": "cluster", "split": "test", "max_steps": 5, "autoreset_mode": mode}
    threaded = make_batched(N, workers=2, shards="thread", **kw)
    batched = BatchedActiveMappingEnv(N, **kw)
    assert isinstance(threaded, ThreadedVectorEnv)
    try:
        assert same(threaded.reset(seed=3), batched.reset(seed=3))
        rng = np.random.default_rng(2)
        for _ in range(14):
            actions = rng.integers(1, batched.single_action_space.n, N)
            actions[rng.random(N) < 0.2] = 0
            a, b = threaded.step(actions), batched.step(actions)
            if mode is AutoresetMode.SAME_STEP:
                a, b = _rows_that_ended(a), _rows_that_ended(b)
            assert same(a, b)
    finally:
        threaded.close()
        batched.close()


def test_auto_shards_only_onto_idle_cores(monkeypatch):
    monkeypatch.setattr(active_batched.os, "getloadavg", lambda: (8.0, 8.0, 8.0))
    assert active_batched.auto_workers(128) == 1
    monkeypatch.setattr(active_batched.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    monkeypatch.setattr(active_batched.os, "sched_getaffinity", lambda _: {0, 1})
    assert active_batched.auto_workers(128) == 2
    assert active_batched.auto_workers(100) == 1  # shards of 50 would not pay
    env = make_batched(3, task="cluster")
    assert isinstance(env, BatchedActiveMappingEnv)
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "word"), [({"workers": "two"}, "auto"), ({"workers": 2, "shards": "gpu"}, "shards")]
)
def test_bad_forms_raise(kwargs, word):
    with pytest.raises(ValueError, match=word):
        make_batched(4, task="cluster", **kwargs)
