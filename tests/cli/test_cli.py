"""The command line's surface: one-line errors with exit status 2, --version, help on every flag."""

from __future__ import annotations

import argparse
import fcntl
import os
import select
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

import sonar_env
from sonar_env import cli
from sonar_env.errors import SonarEnvError
from sonar_env.progress import progress_bar, progress_enabled

EXE = Path(sys.executable).parent / "sonar-env"
#: Subcommands whose help is checked to state each flag's default (the rest: help at all).
STATED_DEFAULTS = {
    "sonar-env",
    "sonar-env demo",
    "sonar-env paper",
    "sonar-env train",
    "sonar-env evaluate",
    "sonar-env compare",
    "sonar-env bench",
    "sonar-env bench recon",
    "sonar-env bench sim",
    "sonar-env bench env",
}


def _parsers(parser: argparse.ArgumentParser, name: str = "sonar-env"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, p in action.choices.items():
                yield from _parsers(p, f"{name} {sub}")


def test_every_flag_of_every_subcommand_has_help_with_its_default() -> None:
    bare, no_default = [], []
    for name, parser in _parsers(cli.build_parser()):
        for action in parser._actions:
            flags = [s for s in action.option_strings if s.startswith("--")]
            if not flags or action.help == argparse.SUPPRESS or flags[0] == "--help":
                continue
            if not action.help:
                bare.append(f"{name} {flags[0]}")
            elif (
                name in STATED_DEFAULTS
                and flags[0] != "--version"
                and not any(w in action.help for w in ("default", "required"))
            ):
                no_default.append(f"{name} {flags[0]}")
    assert bare == []
    assert no_default == []


def test_version_is_the_package_metadata() -> None:
    r = subprocess.run([EXE, "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0
    assert r.stdout.strip() == f"sonar-env {sonar_env.__version__}"


@pytest.mark.parametrize(
    "args",
    [
        ["evaluate", "--policy", "/nonexistent/policy.zip", "--episodes", "2"],
        ["evaluate", "--policy", "heuristic", "--episodes", "0"],
        ["evaluate", "--policy", "heuristic", "--episodes", "two"],  # argparse's own error
        ["no-such-command"],
    ],
)
def test_errors_are_one_line_and_exit_2(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("sonar-env: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err


def test_the_console_script_exits_2_with_one_line(tmp_path: Path) -> None:
    r = subprocess.run(
        [EXE, "train", "--config", str(tmp_path / "none.toml"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.splitlines() == [
        f"sonar-env: error: --config {tmp_path / 'none.toml'}: no such file"
    ]


def test_debug_shows_the_traceback() -> None:
    with pytest.raises(ValueError, match="--episodes must be at least 1"):
        cli.main(["evaluate", "--policy", "heuristic", "--episodes", "0", "--debug"])
    with pytest.raises(ValueError, match="--episodes must be at least 1"):
        cli.main(["--debug", "evaluate", "--policy", "heuristic", "--episodes", "0"])


def test_typed_errors_and_string_exits_are_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def fail_typed(args: argparse.Namespace) -> int:
        raise SonarEnvError("the board did not answer on /dev/ttyACM0:\n check the cable")

    def fail_exit(args: argparse.Namespace) -> int:
        raise SystemExit("sonar-env: error: --port is required with --backend board")

    from agents import demo

    for fail, expected in (
        (fail_typed, "sonar-env: error: the board did not answer on /dev/ttyACM0: check the cable"),
        (fail_exit, "sonar-env: error: --port is required with --backend board"),
    ):
        monkeypatch.setattr(demo, "run", fail)
        assert cli.main(["demo"]) == 2
        assert capsys.readouterr().err.splitlines() == [expected]


def test_a_bug_keeps_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    from agents import demo

    def buggy(args: argparse.Namespace) -> int:
        return {}["missing"]  # a KeyError is the code's fault, not the user's

    monkeypatch.setattr(demo, "run", buggy)
    with pytest.raises(KeyError):
        cli.main(["demo"])


def test_progress_bars_are_off_when_stderr_is_not_a_terminal(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # Under pytest's capture stderr is a pipe, as in a log or CI.
    assert not progress_enabled()
    assert list(progress_bar(range(3), desc="x")) == [0, 1, 2]
    assert capsys.readouterr().err == ""


def test_progress_bars_are_on_in_a_terminal() -> None:
    # A real pseudo-terminal as stderr (80 columns: a 0 x 0 one makes tqdm draw nothing).
    code = (
        "from sonar_env.progress import progress_enabled, progress_bar;"
        "print(progress_enabled(), progress_enabled(False));"
        "[None for _ in progress_bar(range(3), desc='bar', leave=True)]"
    )
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=slave, stdout=subprocess.PIPE)
    os.close(slave)
    drawn = b""
    try:
        while select.select([master], [], [], 60)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            drawn += chunk
    finally:
        os.close(master)
        stdout, _ = proc.communicate(timeout=60)
    assert stdout.decode().split() == ["True", "False"]
    assert b"bar" in drawn and b"3/3" in drawn
