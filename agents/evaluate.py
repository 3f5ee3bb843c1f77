"""Evaluate a policy on held-out scenes.

`sonar-env evaluate --policy NAME --episodes N --seed S --json PATH`
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from agents.baselines import BASELINES, Policy
from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_ID, register_envs

#: The shipped PPO policy (`--policy ppo`).
SHIPPED_PPO = Path(__file__).parent / "policies" / "ppo_sonar.zip"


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
    """A trained stable-baselines3 model, acting deterministically."""

    def __init__(self, path: str | Path) -> None:
        from agents.train import load_model

        self.path = Path(path)
        self.model = load_model(self.path)
        self.name = self.path.stem

    def act(self, obs: dict[str, Any]) -> int:
        """The model's deterministic action."""
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)


def make_policy(name: str) -> Policy:
    """A policy by name (static, random, heuristic, nbv, ppo) or by the path of a saved model."""
    if name in BASELINES:
        return BASELINES[name]()
    path = SHIPPED_PPO if name == "ppo" else Path(name)
    if not path.exists():
        raise ValueError(
            f"--policy {name!r} is neither a baseline ({', '.join(BASELINES)}, ppo) "
            "nor an existing model file"
        )
    return SB3Policy(path)


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """Per-episode reset seeds drawn from ``seed``.

    Training seeds its envs with small integers (``seed + rank``); evaluation seeds come
    from a SeedSequence spawned with a distinct key, so held-out scenes never repeat them.
    """
    ss = np.random.SeedSequence([seed, 0x5EA1])
    return [int(s) for s in ss.generate_state(episodes, dtype=np.uint32)]


def run_episodes(
    policy: Policy,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
) -> list[EpisodeResult]:
    """Run ``episodes`` episodes of ``policy`` on scenes drawn from ``seed``."""
    register_envs()
    env = gym.make(ENV_ID, **(env_kwargs or {}))
    results = []
    try:
        for ep_seed in tqdm(
            episode_seeds(seed, episodes), desc=policy.name, disable=not progress, leave=False
        ):
            obs, info = env.reset(seed=ep_seed)
            policy.reset(env.unwrapped, np.random.default_rng(ep_seed))  # type: ignore[arg-type]
            total, steps, done = 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(policy(obs))
                total, steps, done = total + float(reward), steps + 1, terminated or truncated
            results.append(
                EpisodeResult(
                    info["n_obstacles"],
                    info["resolved"],
                    info["shadowed_at_start"],
                    info["shadowed_resolved"],
                    info["false_positives"],
                    bool(info["exact_map"]),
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
) -> dict[str, Any]:
    """Evaluate ``policy`` and return the JSON-ready summary."""
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    pol = make_policy(policy)
    results = run_episodes(pol, episodes, seed, env_kwargs, progress)
    return {
        "policy": policy,
        "seed": seed,
        "env": ENV_ID,
        "env_kwargs": env_kwargs or {},
        **summarise(results),
        "per_episode": [asdict(r) for r in results],
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env evaluate`."""
    parser.add_argument(
        "--policy",
        required=True,
        help="static, random, heuristic, nbv, ppo (shipped) or a model path",
    )
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument(
        "--seed", type=int, default=2026, help="held-out scene seed (never a training seed)"
    )
    parser.add_argument("--json", type=Path, help="write the summary here")
    parser.add_argument("--difficulty", default="medium", choices=["easy", "medium", "hard"])


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env evaluate`."""
    single_thread_blas()
    out = evaluate(args.policy, args.episodes, args.seed, {"difficulty": args.difficulty})
    keys = [
        "episodes",
        "shadowed_resolved_rate",
        "exact_map_rate",
        "f1",
        "fp_per_episode",
        "moves_mean",
    ]
    print(
        "  ".join(
            f"{k}={out[k]:.3f}" if isinstance(out[k], float) else f"{k}={out[k]}" for k in keys
        )
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
    return 0
