"""`sonar-env evaluate`: a policy on held-out episodes, with 95% intervals."""

from __future__ import annotations

import argparse
from pathlib import Path

from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_IDS, NEWEST


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env evaluate`."""
    parser.add_argument(
        "--policy",
        required=True,
        help="static, random, heuristic, nbv, openloop, ppo (the shipped model), ppo_infogain, "
        "expert (v1: the privileged ceiling, simulator only), a model path, or v1: a user's "
        "module:function returning an object with SB3's predict (required)",
    )
    parser.add_argument(
        "--episodes", type=int, default=200, help="episodes to run (default: %(default)s)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=2026,
        help="held-out scene seed, never a training seed (default: %(default)s)",
    )
    parser.add_argument("--json", type=Path, help="write the summary here (default: not written)")
    parser.add_argument(
        "--difficulty",
        default="medium",
        choices=["easy", "medium", "hard"],
        help="scenario difficulty (default: %(default)s)",
    )
    parser.add_argument(
        "--backend",
        default="sim",
        help="sim (the simulator) or replay:RUN.h5 (a `sonar-env record` recording, replayed "
        "in order; run the recorded policy, episodes and seed) (default: %(default)s)",
    )
    parser.add_argument(
        "--env", choices=sorted(ENV_IDS), default=NEWEST, help="which env (default: %(default)s)"
    )
    add_current_arguments(parser)


def add_current_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of v1 and later (v0 runs ignore them)."""
    from agents.evaluate import add_arguments as add_env_arguments
    from agents.policy_files import add_trust_argument

    add_trust_argument(parser)
    add_env_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env evaluate`."""
    single_thread_blas()
    if args.env == "v0":
        from agents.v0.evaluate import run_v0

        return run_v0(args)
    from agents.evaluate import run as run_current

    return run_current(args)
