"""The main job (`make demo`): the shipped policies and the baselines on every task.

Runs the benchmark on a small budget and writes the leaderboard and its figures.
"""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """The benchmark with the shipped policies on a small budget: leaderboard and figures."""
    import json

    from agents.benchmark import DEFAULT_POLICIES, TASK_NAMES, benchmark, leaderboard, write_report
    from agents.policies import OPENLOOP_PLANS, shipped_model

    plans = json.loads(OPENLOOP_PLANS.read_text()) if OPENLOOP_PLANS.exists() else {}
    # Only what is shipped for every task: the board is one table per task.
    policies = [
        p
        for p in DEFAULT_POLICIES
        if (p != "openloop" or all(t in plans for t in TASK_NAMES))
        and (p != "ppo" or all(shipped_model("ppo", t).exists() for t in TASK_NAMES))
    ]
    # The privileged expert's row is the ceiling every other score is read against.
    policies.append("expert")
    out = benchmark(list(TASK_NAMES), policies, args.v1_episodes, args.seed, version=args.env)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "benchmark.json").write_text(json.dumps(out, indent=2))
    write_report(out, args.out)
    print(leaderboard(out))
    print(
        f"leaderboard, rates.png, exact_vs_moves.png and strip_<task>.png in {args.out}/ "
        f"({args.v1_episodes} episodes per cell: run `sonar-env benchmark` for the real numbers)"
    )
    return 0
