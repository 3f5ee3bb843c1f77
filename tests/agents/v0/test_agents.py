"""Agents: baselines, evaluation determinism, a tiny training run end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.v0.baselines import BASELINES
from agents.v0.evaluate import episode_seeds, evaluate
from agents.v0.train import latest_checkpoint, train
from sonar_env.cli import main


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baselines_run_and_report_the_metrics(name):
    out = evaluate(name, episodes=3, seed=11, progress=False)
    for key in (
        "shadowed_resolved_rate",
        "exact_map_rate",
        "f1",
        "fp_per_episode",
        "moves_mean",
        "episodes",
    ):
        assert key in out
    assert out["episodes"] == 3


def test_static_is_the_single_pose_reading():
    out = evaluate("static", episodes=10, seed=3, progress=False)
    assert out["moves_mean"] == 0
    assert out["shadowed_resolved_rate"] <= 0.2


def test_evaluation_is_deterministic_for_a_seed():
    a = evaluate("random", episodes=4, seed=5, progress=False)
    b = evaluate("random", episodes=4, seed=5, progress=False)
    assert a == b
    assert evaluate("random", episodes=4, seed=6, progress=False) != a


def test_held_out_seeds_never_match_training_seeds():
    seeds = set(episode_seeds(2026, 1000))
    assert len(seeds) == 1000 and not seeds & set(range(10_000))


def test_unknown_policy_is_a_clear_error():
    with pytest.raises(ValueError, match="neither a baseline"):
        evaluate("no-such-policy", episodes=1, seed=0)


def test_tiny_training_run_end_to_end(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(
        'algo = "ppo"\nseed = 1\neval_every = 64\neval_episodes = 2\ncheckpoint_every = 64\n'
        "[hyperparameters]\nn_steps = 32\nbatch_size = 32\nn_epochs = 1\n"
    )
    out = tmp_path / "run"
    model = train("ppo", 128, 2, out, cfg, progress=False)
    assert model.exists() and (out / "run.json").exists()
    record = json.loads((out / "run.json").read_text())
    assert record["seed"] == 1 and record["train_env_seeds"] == [1, 2]
    assert latest_checkpoint(out) is not None
    # Resume continues from the checkpoint up to the new total; the model evaluates via the CLI.
    train("ppo", 192, 2, out, cfg, resume=True, progress=False)
    with pytest.raises(ValueError, match="already"):
        train("ppo", 64, 2, out, cfg, resume=True, progress=False)
    js = tmp_path / "eval.json"
    assert (
        main(
            [
                "evaluate",
                "--env",
                "v0",
                "--policy",
                str(out / "model.policy.json"),  # written beside model.zip: no unpickling
                "--episodes",
                "2",
                "--seed",
                "9",
                "--json",
                str(js),
            ]
        )
        == 0
    )
    assert json.loads(js.read_text())["episodes"] == 2


def test_seeds_are_distinct_per_episode():
    s = episode_seeds(1, 50)
    assert len(set(s)) == 50 and np.all(np.array(s) >= 0)
