"""`sonar-env evaluate`: one policy on one task and split of SonarMapping-v1 or later.

The JSON has the benchmark's keys (:func:`agents.rollouts.summarise`) and the v0
evaluation's headline keys, plus ``per_episode``.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from typing import Any

from agents.rollouts import (
    ODOMETRY,
    backend_kwargs,
    odometry_kwargs,
    parse_pose_noise,
    report,
    run_episodes,
    summarise,
)
from agents.seeding import episode_seeds
from sonar_env.deprecation import deprecated_aliases
from sonar_env.envs import env_id
from sonar_env.progress import add_progress_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `sonar-env evaluate` for v1 and later (v0 runs ignore them)."""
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
    add_odometry_argument(parser)
    add_progress_argument(parser)


def add_odometry_argument(parser: argparse.ArgumentParser) -> None:
    """``--odometry default|none|hard`` (evaluate and benchmark, as task-check)."""
    parser.add_argument(
        "--odometry",
        choices=ODOMETRY,
        default="default",
        help="odometry: the split's own, none (exact) or hard; on v1 none and hard are a "
        "pose noise of 0,0 and 0.01,2 (default: %(default)s)",
    )


def evaluate(
    policy: str,
    task: str,
    split: str,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    reset_options: dict[str, Any] | None = None,
    version: str = "v1",
    trusted: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``task``/``split`` of SonarMapping ``version``; a JSON summary.

    ``policy`` is anything :func:`agents.policies.load_policy` takes, ``module:function``
    included; ``trusted`` allows a stable-baselines3 ``.zip`` policy (``--trust-policy``);
    ``progress`` draws a bar on stderr when it is a terminal.

    Raises:
        ValueError: On a bad episode count, task or policy.
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    import sonar_env

    if task not in sonar_env.TASKS:
        raise ValueError(f"--task must be one of {sorted(sonar_env.TASKS)}, got {task!r}")
    kwargs = env_kwargs or {}
    eps = run_episodes(
        policy,
        task,
        episode_seeds(seed, episodes),
        split,
        kwargs,
        reset_options,
        version,
        trusted,
        progress,
    )
    return {
        "policy": policy,
        "seed": seed,
        "env": env_id(version),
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
        **summarise(eps, seed),
        "per_episode": [asdict(e) for e in eps],
    }


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env evaluate` on v1 or later."""
    kwargs: dict[str, Any] = {}
    if args.randomize:
        kwargs["randomize"] = True
    noise = parse_pose_noise(args.pose_noise)
    if noise is not None:
        kwargs["pose_noise"] = noise
    odometry = odometry_kwargs(args.odometry, args.env)
    if noise is not None and odometry:
        raise ValueError("give --pose-noise or --odometry, not both")
    kwargs.update(odometry)
    backend, reset_options = backend_kwargs(args.backend)
    kwargs.update(backend)
    out = evaluate(
        args.policy,
        args.task,
        args.split,
        args.episodes,
        args.seed,
        kwargs,
        reset_options,
        args.env,
        trusted=args.trust_policy,
        progress=not args.no_progress,
    )
    report(out, args.json)
    return 0


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(
    __name__, {"evaluate": "evaluate", "run_v1": "run", "add_arguments": "add_arguments"}
)
