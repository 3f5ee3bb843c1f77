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
    parser.add_argument(
        "--env",
        choices=["v0", "v1"],
        default="v1",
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
    if args.env == "v1":
        return run_v1(args)
    policies = [*BASELINES, *(["ppo"] if SHIPPED_PPO.exists() else [])]
    compare(policies, args.episodes, args.seed, args.out)
    print(f"\nfigures and table in {args.out}/ (episode.png: one episode of {policies[-1]})")
    return 0


def run_v1(args: argparse.Namespace) -> int:
    """The v1 benchmark with the shipped policies on a small budget: leaderboard and figures."""
    import json

    from agents.benchmark import DEFAULT_POLICIES, TASK_NAMES, benchmark, leaderboard, write_report
    from agents.policies_v1 import OPENLOOP_PLANS, shipped_model

    plans = json.loads(OPENLOOP_PLANS.read_text()) if OPENLOOP_PLANS.exists() else {}
    # Only what is shipped for every task: the board is one table per task.
    policies = [
        p
        for p in DEFAULT_POLICIES
        if (p != "openloop" or all(t in plans for t in TASK_NAMES))
        and (p != "ppo" or all(shipped_model("ppo", t).exists() for t in TASK_NAMES))
    ]
    out = benchmark(list(TASK_NAMES), policies, args.v1_episodes, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "benchmark.json").write_text(json.dumps(out, indent=2))
    write_report(out, args.out)
    print(leaderboard(out))
    print(
        f"leaderboard, rates.png, exact_vs_moves.png and strip_<task>.png in {args.out}/ "
        f"({args.v1_episodes} episodes per cell: run `sonar-env benchmark` for the real numbers)"
    )
    return 0
