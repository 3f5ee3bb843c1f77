"""`sonar-env compare`: several policies side by side, a table and plots."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_IDS, NEWEST


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env compare`."""
    parser.add_argument(
        "--policies",
        default="static,random,heuristic,nbv,ppo",
        help="comma-separated policy names or model paths (default: %(default)s)",
    )
    parser.add_argument(
        "--env",
        choices=sorted(ENV_IDS),
        default=NEWEST,
        help="v0: v0's table, bars and learning curve; v1 and later: the benchmark of these "
        "policies on every task's test split, its leaderboard and figures in --out "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--episodes", type=int, default=200, help="episodes per policy (default: %(default)s)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=2026,
        help="held-out scene seed, never a training seed (default: %(default)s)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/compare"),
        help="folder for the table and plots (default: %(default)s)",
    )
    parser.add_argument(
        "--run", type=Path, help="a training run directory, for the learning curve (default: none)"
    )
    parser.add_argument(
        "--json", type=Path, help="also write the results here (default: not written)"
    )
    from agents.policy_files import add_trust_argument

    add_trust_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env compare`."""
    if args.env == "v0":
        from agents.v0.compare import run as run_v0

        return run_v0(args)
    from agents.benchmark import TASK_NAMES, benchmark, leaderboard, write_report

    single_thread_blas()
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    out = benchmark(
        list(TASK_NAMES),
        policies,
        args.episodes,
        args.seed,
        version=args.env,
        trusted=args.trust_policy,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "benchmark.json").write_text(json.dumps(out, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    write_report(out, args.out, trusted=args.trust_policy)
    print(leaderboard(out))
    return 0
