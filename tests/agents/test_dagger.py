"""DAgger from the privileged planner: the mixture, the labels, the config, the train hook."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.dagger import DaggerConfig, dagger, rollout
from sonar_env.envs import env_id, register_envs

KW = {"task": "cluster", "split": "train", "reward": "shadow", "randomize": True}


def _model(seed: int = 0):
    import gymnasium as gym
    from stable_baselines3 import PPO

    from agents.sb3.features import policy_kwargs

    register_envs()
    env = gym.make(env_id("v2"), **KW)
    return PPO(
        "MultiInputPolicy", env, seed=seed, device="cpu", policy_kwargs=policy_kwargs(32, [32])
    )


def test_beta_one_is_the_planner_and_its_labels() -> None:
    from agents.rollouts import run_episodes

    model = _model()
    seeds = [11, 12, 13]
    _, acts, rets, stats = rollout(
        model, env_id("v2"), "v2", KW, seeds, 1.0, np.random.default_rng(0), 1, 0.99
    )
    # With beta 1 every action is the teacher's: the episodes are the expert's own, and
    # each state's label is the action the expert took there.
    ref = run_episodes(
        "expert", "cluster", seeds, split="train", env_kwargs={"randomize": True}, version="v2"
    )
    assert acts == [a for ep in ref for a in ep.actions]
    assert stats["episodes"] == 3
    assert stats["exact_map_rate"] == pytest.approx(np.mean([e.exact_map for e in ref]))
    assert stats["learner_agreement"] is None  # the learner took no step
    assert len(rets) == len(acts)


def test_dagger_aggregates_and_is_seeded() -> None:
    cfg = DaggerConfig(iterations=2, episodes=3, epochs=1, batch_size=32, n_envs=2)

    def run() -> tuple[list[dict], np.ndarray]:
        import torch

        torch.manual_seed(0)
        model = _model()
        hist = dagger(model, env_id("v2"), "v2", KW, cfg, seed=5)
        flat = np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
        return hist, flat

    h1, w1 = run()
    h2, w2 = run()
    assert [h["beta"] for h in h1] == [1.0, 0.5]
    assert h1[1]["transitions"] > h1[0]["transitions"]  # the data set is aggregated
    assert h1[1]["rollout_learner_agreement"] is not None
    assert json.dumps(h1) is not None
    strip = [{k: v for k, v in h.items() if k != "wall_seconds"} for h in h1]
    assert strip == [{k: v for k, v in h.items() if k != "wall_seconds"} for h in h2]
    assert np.array_equal(w1, w2)


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"iterations": 0}, "iterations"),
        ({"beta_decay": 1.5}, "beta_decay"),
        ({"episode": 10}, "unknown keys"),
    ],
)
def test_bad_dagger_tables_say_what_to_fix(table: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DaggerConfig.from_table(table)
