"""The main job (`make demo`): the shipped policy and the baselines on occluded scenes.

Prints the comparison table and writes a picture of one episode (``OUT/episode.png``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.baselines import BASELINES
from agents.compare import compare
from agents.evaluate import SHIPPED_PPO
from sonar_env.blas import single_thread_blas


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


def run(args: argparse.Namespace) -> int:
    """Run the demo."""
    single_thread_blas()
    policies = [*BASELINES, *(["ppo"] if SHIPPED_PPO.exists() else [])]
    compare(policies, args.episodes, args.seed, args.out)
    print(f"\nfigures and table in {args.out}/ (episode.png: one episode of {policies[-1]})")
    return 0
