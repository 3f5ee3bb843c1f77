"""The STOP-aware training signal: the step limit is charged to the learner, not to the env."""

from __future__ import annotations

import numpy as np
import pytest

from agents.sb3.stop_aware import StopAwareConfig, StopAwareVecEnv
from agents.sb3.vec_env import make_vec_env
from sonar_env.robot import Command

V1 = "sonar_env/SonarMapping-v1"


def _pair(max_steps: int, config: StopAwareConfig) -> tuple:
    kw = {"task": "cluster", "max_steps": max_steps}
    return make_vec_env(V1, 2, seed=7, **kw), StopAwareVecEnv(
        make_vec_env(V1, 2, seed=7, **kw), config
    )


def test_the_limit_costs_the_penalty_and_ends_the_episode_for_the_learner() -> None:
    plain, wrapped = _pair(3, StopAwareConfig(truncation_penalty=1.5))
    for a, b in zip(plain.reset().values(), wrapped.reset().values(), strict=True):
        assert np.array_equal(a, b)
    spin = np.full(2, int(Command.TURN_RIGHT))
    cuts = 0
    for _ in range(4):
        obs_p, r_p, d_p, i_p = plain.step(spin)
        obs_w, r_w, d_w, i_w = wrapped.step(spin)
        assert all(np.array_equal(obs_p[k], obs_w[k]) for k in obs_p)  # the env is untouched
        assert np.array_equal(d_p, d_w)
        for j in range(2):
            if i_p[j]["TimeLimit.truncated"]:
                cuts += 1
                assert r_w[j] == np.float32(r_p[j] - np.float32(1.5))
                assert i_w[j]["TimeLimit.truncated"] is False and i_w[j]["stop_aware_cut"]
                assert "terminal_observation" in i_w[j]
            else:
                assert r_w[j] == r_p[j] and "stop_aware_cut" not in i_w[j]
    assert cuts == 2  # both sub-envs ran out their 3 steps once in 4
    plain.close()
    wrapped.close()


def test_stop_is_not_charged_and_the_limit_can_stay_bootstrapped() -> None:
    plain, wrapped = _pair(3, StopAwareConfig(truncation_penalty=0.5, limit_is_terminal=False))
    plain.reset()
    wrapped.reset()
    _, r_p, d_p, _ = plain.step(np.zeros(2, dtype=np.int64))  # STOP: terminated, not cut
    _, r_w, d_w, _ = wrapped.step(np.zeros(2, dtype=np.int64))
    assert d_p.all() and np.array_equal(d_p, d_w) and np.array_equal(r_p, r_w)
    spin = np.full(2, int(Command.TURN_LEFT))
    for _ in range(3):
        _, r_p, _, _ = plain.step(spin)
        _, r_w, _, i_w = wrapped.step(spin)
    assert all(i["TimeLimit.truncated"] for i in i_w)  # still bootstrapped, still charged
    assert np.allclose(r_w, r_p - 0.5)
    plain.close()
    wrapped.close()


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="magnitude"):
        StopAwareConfig(truncation_penalty=-1.0)
    with pytest.raises(ValueError, match="unknown"):
        StopAwareConfig.from_table({"penalty": 1.0})
    assert StopAwareConfig.from_table({"limit_is_terminal": False}) == StopAwareConfig(1.0, False)
