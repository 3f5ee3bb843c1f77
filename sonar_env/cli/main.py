"""The `sonar-env` command line: one subcommand per job, each in the module that owns it.

Every subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; they are
imported only when their subcommand runs, so ``sonar-env --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import warnings
from collections.abc import Sequence
from importlib import metadata
from typing import Any, NoReturn

from sonar_env.errors import SonarEnvError

# name -> (module, one-line help). Bench targets are nested under `bench`.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("sonar_env.cli.demo", "the main job: shipped policy vs baselines on occluded scenes"),
    "paper": ("sonar_env.experiments.paper", "the paper's 59-configuration experiment"),
    "train": ("sonar_env.cli.train", "train a repositioning policy with stable-baselines3"),
    "evaluate": ("sonar_env.cli.evaluate", "evaluate a policy on held-out scenes"),
    "compare": ("sonar_env.cli.compare", "evaluate several policies; table and plots"),
    "benchmark": ("agents.benchmark", "the benchmark: every task's test split, every policy, CIs"),
    "task-check": ("agents.task_check", "a task's gate: the privileged planner vs open-loop plans"),
    "calibrate": ("sonar_env.cli.calibrate", "measure H on the board, resumable (HDF5)"),
    "record": ("sonar_env.cli.record", "record every acquisition of a session to HDF5"),
    "fidelity": ("sonar_env.sensing.fidelity", "fit the simulator's rig and air to a recording"),
    "board": ("sonar_env.cli.board", "the sonar board: emulate one on a pty, info, acquire"),
    "replay-path": (
        "sonar_env.integrations.replay_path",
        "the sonar along a robot's recorded path (ROS 2 bag in, ROS 2 bag and figure out)",
    ),
}
BENCHES: dict[str, tuple[str, str]] = {
    "recon": ("recon.bench", "OMP-C throughput against a textbook baseline"),
    "sim": ("sonar_env.acoustics.bench", "acoustic simulator acquisitions per second"),
    "env": ("sonar_env.cli.bench_env", "environment steps per second, single and vectorised"),
    "board": ("sonar_env.board.bench", "board link: acquisitions per second, host overhead"),
}


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, like every other error."""

    def error(self, message: str) -> NoReturn:
        """Print ``sonar-env: error: ...`` with where to read the usage, and exit 2."""
        raise UsageError(f"{message} (see '{self.prog} --help')")


class UsageError(Exception):
    """A command line argparse refused: reported as one line, exit status 2."""


def _add(sub: Any, name: str, module: str, help_: str) -> None:
    parser = sub.add_parser(name, help=help_, description=help_)
    parser.set_defaults(command_module=module)
    try:
        importlib.import_module(module).add_arguments(parser)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module.startswith(exc.name):
            raise
        parser.set_defaults(command_missing=str(exc))
    try:
        # Also after the subcommand; SUPPRESS keeps the top-level value when it is not given.
        parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG)
    except argparse.ArgumentError:
        pass  # the subcommand has a --debug of its own


_DEBUG = "on an error, show the traceback, not one line (default: off)"


def version() -> str:
    """The installed distribution's version (``sonar-env --version``)."""
    try:
        return metadata.version("sonar-env")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "0+unknown"


def build_parser() -> argparse.ArgumentParser:
    """Return the full argument parser (subcommands included)."""
    parser = _Parser(
        prog="sonar-env",
        description="Active sensing with in-air sonar: reconstruction, simulation, RL.",
    )
    parser.add_argument(
        "--version", action="version", version=f"sonar-env {version()}", help="print the version"
    )
    parser.add_argument("--debug", action="store_true", help=_DEBUG)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_) in COMMANDS.items():
        _add(sub, name, module, help_)
    bench = sub.add_parser("bench", help="benchmarks that write JSON", description="Benchmarks.")
    bench_sub = bench.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name, (module, help_) in BENCHES.items():
        _add(bench_sub, name, module, help_)
    return parser


def _is_user_error(exc: BaseException) -> bool:
    """Whether ``exc`` means bad input or a failing device, not a bug (one line, exit 2)."""
    if isinstance(exc, ImportError):
        # A missing optional package is the user's to install; one of ours missing is a bug.
        name = getattr(exc, "name", None) or ""
        return name.split(".")[0] not in ("recon", "sonar_env", "agents")
    kinds: list[type[BaseException]] = [UsageError, ValueError, OSError, SonarEnvError]
    gym_error = sys.modules.get("gymnasium.error")
    if gym_error is not None:  # DependencyNotInstalled and the like
        kinds.append(gym_error.Error)
    return isinstance(exc, tuple(kinds))


def _one_line(message: str) -> str:
    line = " ".join(message.split()) or "an error without a message (rerun with --debug)"
    return line if line.startswith("sonar-env") else f"sonar-env: error: {line}"


def _warning_line(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    line: str | None = None,
) -> str:
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(message))  # Gymnasium colours its warnings
    return f"sonar-env: warning: {' '.join(text.split())}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sonar-env`` console script.

    Errors caused by the input (bad arguments, a missing file, a value out of range, an
    unplugged board) print one line, ``sonar-env: error: ...``, and return 2; ``--debug``
    shows the traceback instead. Anything else is a bug and keeps its traceback.

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).

    Returns:
        The exit status.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if not debug:
        # A warning is a line for the user too (errors are), not a file, a line number and
        # the source line that raised it.
        warnings.formatwarning = _warning_line
    # A command names its version (--env, the newest by default): Gymnasium's notice that an
    # older one is "out of date" tells its user nothing (library users still get it).
    warnings.filterwarnings(
        "ignore", message=r".*SonarMapping-v\d+ is out of date", category=DeprecationWarning
    )
    try:
        args = build_parser().parse_args(argv)
        if getattr(args, "command_missing", None):
            raise UsageError(f"this command is not available: {args.command_missing}")
        return int(importlib.import_module(args.command_module).run(args) or 0)
    except KeyboardInterrupt:
        if debug:
            raise
        print("sonar-env: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:
        # A subcommand's SystemExit("sonar-env: error: ...") is a user error too.
        if isinstance(exc.code, str) and not debug:
            print(_one_line(exc.code), file=sys.stderr)
            return 2
        raise
    except Exception as exc:
        if debug or not _is_user_error(exc):
            raise
        print(_one_line(str(exc)), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
