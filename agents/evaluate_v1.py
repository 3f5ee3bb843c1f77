"""`sonar-env evaluate --env v1`: one policy on one v1 task and split.

The JSON has the benchmark's keys (:func:`agents.rollouts.summarise_v1`) and the v0
evaluation's headline keys, plus ``per_episode``.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from typing import Any

from agents.rollouts import (
    backend_kwargs,
    parse_pose_noise,
    report,
    run_episodes_v1,
    summarise_v1,
)
from agents.seeding import episode_seeds


def add_v1_arguments(parser: argparse.ArgumentParser) -> None:
    """The v1 options of `sonar-env evaluate` (v0 runs ignore them)."""
    parser.add_argument(
        "--env", choices=["v0", "v1"], default="v0", help="which env (default: %(default)s)"
    )
    parser.add_argument(
        "--task", default="cluster", help="v1 task: cluster, multi or room (default: %(default)s)"
    )
    parser.add_argument(
        "--split", choices=["train", "test"], default="test", help="v1 split (default: %(default)s)"
    )
    parser.add_argument(
        "--randomize",
        action="store_true",
        default=None,
        help="v1: force domain randomisation on (default: the split's, on for test)",
    )
    parser.add_argument(
        "--pose-noise",
        default=None,
        metavar="METRES,DEGREES",
        help="v1: odometry noise per move, e.g. 0.01,2 (default: the split's randomisation)",
    )


def evaluate_v1(
    policy: str,
    task: str,
    split: str,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    reset_options: dict[str, Any] | None = None,
    trusted: bool = False,
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``task``/``split``; the JSON-ready summary.

    ``trusted`` allows a stable-baselines3 ``.zip`` policy (``--trust-policy``).

    Raises:
        ValueError: On a bad episode count, task or policy.
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    import sonar_env

    if task not in sonar_env.TASKS:
        raise ValueError(f"--task must be one of {sorted(sonar_env.TASKS)}, got {task!r}")
    kwargs = env_kwargs or {}
    eps = run_episodes_v1(
        policy, task, episode_seeds(seed, episodes), split, kwargs, reset_options, trusted
    )
    return {
        "policy": policy,
        "seed": seed,
        "env": "sonar_env/SonarMapping-v1",
        "task": task,
        "split": split,
        # A backend object (a replay) is named, not serialised.
        "env_kwargs": {
            k: list(v)
            if isinstance(v, tuple)
            else v
            if isinstance(v, (str, int, float, bool))
            else repr(v)
            for k, v in kwargs.items()
        },
        **summarise_v1(eps, seed),
        "per_episode": [asdict(e) for e in eps],
    }


def run_v1(args: argparse.Namespace) -> int:
    """Run `sonar-env evaluate --env v1`."""
    kwargs: dict[str, Any] = {}
    if args.randomize:
        kwargs["randomize"] = True
    noise = parse_pose_noise(args.pose_noise)
    if noise is not None:
        kwargs["pose_noise"] = noise
    backend, reset_options = backend_kwargs(args.backend)
    kwargs.update(backend)
    out = evaluate_v1(
        args.policy,
        args.task,
        args.split,
        args.episodes,
        args.seed,
        kwargs,
        reset_options,
        trusted=args.trust_policy,
    )
    report(out, args.json)
    return 0
