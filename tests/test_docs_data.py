"""docs/data.md's commands work as written: each one parses, the set-up leaves DEV set, and
(slow) the whole page runs in order against the emulator."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from sonar_env.cli import build_parser

DOC = Path(__file__).parents[1] / "docs" / "data.md"


def _blocks() -> list[str]:
    return re.findall(r"```bash\n(.*?)```", DOC.read_text(), flags=re.S)


def _sonar_env_commands() -> list[list[str]]:
    commands = []
    for block in _blocks():
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if not words or words[0] != "sonar-env":
                continue
            # What the shell does with the line is not the command's: stop at > or &.
            cut = next((i for i, w in enumerate(words) if w in (">", "&", "&&", "|")), None)
            commands.append([w.replace("$DEV", "/dev/pts/99") for w in words[1:cut]])
    return commands


def _bash(script: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run(
        ["bash", "-c", script], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_the_page_has_its_commands() -> None:
    names = [c[0] for c in _sonar_env_commands()]
    assert names == ["board", "calibrate", "record", "record", "evaluate", "fidelity"]


@pytest.mark.parametrize("argv", _sonar_env_commands(), ids=lambda a: " ".join(a[:2]))
def test_every_command_on_the_page_parses(argv: list[str]) -> None:
    args = build_parser().parse_args(argv)
    if argv[0] == "evaluate" and any(a.startswith("replay:") for a in argv):
        # A replay of a v1 recording needs the v1 env: v0 is the default.
        assert args.env == "v1"


def test_the_set_up_block_leaves_dev_set(tmp_path: Path) -> None:
    setup = _blocks()[0]
    r = _bash(setup + '\necho "DEV=$DEV"\nkill %1\nwait\n', tmp_path, timeout=120)
    lines = [line for line in r.stdout.splitlines() if line.startswith("DEV=")]
    assert lines and lines[0].startswith("DEV=/dev/"), (r.stdout, r.stderr)


@pytest.mark.slow
def test_the_whole_page_runs_in_order(tmp_path: Path) -> None:
    script = "set -e\n" + "\n".join(_blocks()) + "\nkill %1\nwait || true\n"
    r = _bash(script, tmp_path, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    for name in ("H.h5", "run.h5", "grid.h5", "fit.json"):
        assert (tmp_path / name).is_file(), name
