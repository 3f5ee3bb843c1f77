"""`sonar-env demo`, the main job: the shipped policies and the baselines, every task."""

from __future__ import annotations

import argparse
from pathlib import Path

from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_IDS, NEWEST


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env demo`."""
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/demo"),
        help="folder for the table and figures (default: %(default)s)",
    )
    parser.add_argument(
        "--episodes", type=int, default=100, help="episodes per policy (default: %(default)s)"
    )
    parser.add_argument(
        "--seed", type=int, default=2026, help="held-out scene seed (default: %(default)s)"
    )
    parser.add_argument(
        "--env",
        choices=sorted(ENV_IDS),
        default=NEWEST,
        help="v1: the v1 benchmark on every task's test split, small budget; v0: the v0 "
        "comparison (default: %(default)s)",
    )
    parser.add_argument(
        "--v1-episodes",
        type=int,
        default=10,
        help="v1: test episodes per task and policy, kept small so the demo runs in under "
        "2 minutes on 2 cores (default: %(default)s)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the demo."""
    single_thread_blas()
    if args.env != "v0":
        from agents.demo import run as run_current

        return run_current(args)
    from agents.v0.baselines import BASELINES
    from agents.v0.compare import compare
    from agents.v0.evaluate import SHIPPED_PPO

    policies = [*BASELINES, *(["ppo"] if SHIPPED_PPO.exists() else [])]
    compare(policies, args.episodes, args.seed, args.out)
    print(f"\nfigures and table in {args.out}/ (episode.png: one episode of {policies[-1]})")
    return 0
