"""Evaluate a policy on held-out scenes.

`sonar-env evaluate --policy NAME --episodes N --seed S --json PATH`
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.rollouts import backend_kwargs, report
from agents.seeding import episode_seeds
from agents.v0.baselines import BASELINES, Policy
from sonar_env.envs import ENV_ID, register_envs
from sonar_env.progress import progress_bar

#: The shipped PPO policy (`--policy ppo`): weights and a JSON config, nothing unpickled.
SHIPPED_PPO = Path(__file__).parent.parent / "policies" / "ppo_sonar.policy.json"


@dataclass
class EpisodeResult:
    """One episode's end state."""

    n_obstacles: int
    resolved: int
    shadowed_at_start: int
    shadowed_resolved: int
    false_positives: int
    exact_map: bool
    moves: int
    steps: int
    reward: float


class SB3Policy(Policy):
    """A trained stable-baselines3 policy, acting deterministically.

    Args:
        path: A ``.policy.json`` (:mod:`agents.policy_files`) or an SB3 ``.zip``.
        trusted: Allow a ``.zip``, which unpickles it (``--trust-policy``).
    """

    def __init__(self, path: str | Path, trusted: bool = False) -> None:
        from agents.policies import load_model_file

        self.path = Path(path)
        self.model = load_model_file(self.path, trusted=trusted)
        self.name = self.path.name.removesuffix(".policy.json").removesuffix(self.path.suffix)

    def act(self, obs: dict[str, Any]) -> int:
        """The model's deterministic action."""
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)


def make_policy(name: str, trusted: bool = False) -> Policy:
    """A policy by name (static, random, heuristic, nbv, ppo) or by the path of a saved model.

    Args:
        name: The name or path.
        trusted: Allow an SB3 ``.zip``, which unpickles it (``--trust-policy``).

    Returns:
        The policy.

    Raises:
        ValueError: On an unknown name, a missing file, or a zip without ``trusted``.
    """
    if name in BASELINES:
        return BASELINES[name]()
    path = SHIPPED_PPO if name == "ppo" else Path(name)
    if not path.exists() and name in ("openloop", "ppo_infogain", "expert"):
        raise ValueError(f"--policy {name} is a SonarMapping-v1 policy: add --env v1")
    if not path.exists():
        raise ValueError(
            f"--policy {name!r} is neither a baseline ({', '.join(BASELINES)}, ppo) "
            "nor an existing model file"
        )
    return SB3Policy(path, trusted=trusted)


def run_episodes(
    policy: Policy,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
    reset_options: dict[str, Any] | None = None,
) -> list[EpisodeResult]:
    """Run ``episodes`` episodes of ``policy`` on scenes drawn from ``seed``.

    ``reset_options`` go to every ``env.reset`` (a replay starts where the recording did).
    """
    register_envs()
    env = gym.make(ENV_ID, **(env_kwargs or {}))
    results = []
    try:
        for ep_seed in progress_bar(
            episode_seeds(seed, episodes), desc=policy.name, enabled=progress
        ):
            obs, info = env.reset(seed=ep_seed, options=reset_options)
            policy.reset(env.unwrapped, np.random.default_rng(ep_seed))  # type: ignore[arg-type]
            total, steps, done = 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(policy(obs))
                total, steps, done = total + float(reward), steps + 1, terminated or truncated
            # A replayed recording has no ground truth: its info holds no scores (zeros).
            results.append(
                EpisodeResult(
                    info.get("n_obstacles", 0),
                    info.get("resolved", 0),
                    info.get("shadowed_at_start", 0),
                    info.get("shadowed_resolved", 0),
                    info.get("false_positives", 0),
                    bool(info.get("exact_map", False)),
                    info["moves"],
                    steps,
                    total,
                )
            )
    finally:
        env.close()
    return results


def summarise(results: list[EpisodeResult]) -> dict[str, float | int]:
    """The evaluation metrics over episodes.

    ``f1`` is obstacle-level and micro-averaged: TP resolved obstacles, FN unresolved ones,
    FP false-positive map cells.
    """
    n = len(results)
    tp = sum(r.resolved for r in results)
    fn = sum(r.n_obstacles - r.resolved for r in results)
    fp = sum(r.false_positives for r in results)
    shadowed = sum(r.shadowed_at_start for r in results)
    return {
        "episodes": n,
        "shadowed_resolved_rate": sum(r.shadowed_resolved for r in results) / shadowed
        if shadowed
        else float("nan"),
        "resolved_rate": tp / (tp + fn) if tp + fn else float("nan"),
        "exact_map_rate": sum(r.exact_map for r in results) / n if n else float("nan"),
        "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan"),
        "fp_per_episode": fp / n if n else float("nan"),
        "moves_mean": sum(r.moves for r in results) / n if n else float("nan"),
        "steps_mean": sum(r.steps for r in results) / n if n else float("nan"),
        "reward_mean": sum(r.reward for r in results) / n if n else float("nan"),
        "shadowed_at_start": shadowed,
    }


def evaluate(
    policy: str,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
    reset_options: dict[str, Any] | None = None,
    trusted: bool = False,
) -> dict[str, Any]:
    """Evaluate ``policy`` and return the JSON-ready summary.

    ``trusted`` allows a stable-baselines3 ``.zip`` policy (``--trust-policy``).
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    pol = make_policy(policy, trusted=trusted)
    results = run_episodes(pol, episodes, seed, env_kwargs, progress, reset_options)
    return {
        "policy": policy,
        "seed": seed,
        "env": ENV_ID,
        # A backend object (a replay) is named, not serialised.
        "env_kwargs": {
            k: v if isinstance(v, (str, int, float, bool, type(None))) else repr(v)
            for k, v in (env_kwargs or {}).items()
        },
        **summarise(results),
        "per_episode": [asdict(r) for r in results],
    }


def run_v0(args: argparse.Namespace) -> int:
    """Run `sonar-env evaluate --env v0`."""
    env_kwargs: dict[str, Any] = {"difficulty": args.difficulty}
    backend, reset_options = backend_kwargs(args.backend)
    env_kwargs.update(backend)
    out = evaluate(
        args.policy,
        args.episodes,
        args.seed,
        env_kwargs,
        reset_options=reset_options,
        trusted=args.trust_policy,
    )
    report(out, args.json)
    return 0
