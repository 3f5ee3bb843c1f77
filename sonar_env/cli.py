"""The `sonar-env` command line: one subcommand per job, each in the module that owns it.

Every subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; they are
imported only when their subcommand runs, so ``sonar-env --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# name -> (module, one-line help). Bench targets are nested under `bench`.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("agents.demo", "the main job: shipped policy vs baselines on occluded scenes"),
    "paper": ("sonar_env.experiments.paper", "the paper's 59-configuration experiment"),
    "train": ("agents.train", "train a repositioning policy with stable-baselines3"),
    "evaluate": ("agents.evaluate", "evaluate a policy on held-out scenes"),
    "compare": ("agents.compare", "evaluate several policies; table and plots"),
}
BENCHES: dict[str, tuple[str, str]] = {
    "recon": ("recon.bench", "OMP-C throughput against a textbook baseline"),
    "sim": ("sonar_env.acoustics.bench", "acoustic simulator acquisitions per second"),
    "env": ("sonar_env.envs.bench", "environment steps per second, single and vectorised"),
}


def _add(sub: argparse._SubParsersAction, name: str, module: str, help_: str) -> None:
    parser = sub.add_parser(name, help=help_, description=help_)
    parser.set_defaults(_module=module)
    try:
        importlib.import_module(module).add_arguments(parser)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module.startswith(exc.name):
            raise
        parser.set_defaults(_missing=str(exc))


def build_parser() -> argparse.ArgumentParser:
    """Return the full argument parser (subcommands included)."""
    parser = argparse.ArgumentParser(
        prog="sonar-env",
        description="Active sensing with in-air sonar: reconstruction, simulation, RL.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_) in COMMANDS.items():
        _add(sub, name, module, help_)
    bench = sub.add_parser("bench", help="benchmarks that write JSON", description="Benchmarks.")
    bench_sub = bench.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name, (module, help_) in BENCHES.items():
        _add(bench_sub, name, module, help_)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sonar-env`` console script."""
    args = build_parser().parse_args(argv)
    if getattr(args, "_missing", None):
        print(f"sonar-env: this command is not available: {args._missing}", file=sys.stderr)
        return 2
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
