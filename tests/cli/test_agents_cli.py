"""`sonar-env train`, `evaluate` and `benchmark` as a newcomer runs them (issue 23).

With and without a terminal: a bar only on a terminal, never a package `make` did not install;
intervals beside the rates; a user's own ``module:function`` policy; ``--odometry``.
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

from sonar_env import cli

EXE = Path(sys.executable).parent / "sonar-env"
#: run.json's keys before issue 23, which it keeps, and the one it gains.
RUN_KEYS = ("bc", "algo", "env", "task", "timesteps", "seed", "wall_seconds", "time_to_target")

PLUGIN = '''
import numpy as np

class Spinner:
    """Turns right forever: the step limit ends every episode."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        batched = np.ndim(obs["pose"]) > 1
        return (np.full(len(obs["pose"]), 7) if batched else np.int64(7)), state

def make_policy(task):
    assert task == "cluster"
    return Spinner()
'''


def _in_a_terminal(argv: list[str], timeout: float = 300) -> tuple[int, bytes]:
    """Run ``argv`` with a pseudo-terminal as stderr (80 columns); its exit code and drawing."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen(argv, stderr=slave, stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    os.close(slave)
    drawn = b""
    try:
        while select.select([master], [], [], timeout)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            drawn += chunk
    finally:
        os.close(master)
    return proc.wait(timeout=timeout), drawn


def _train_without_a_terminal(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    log = out.parent / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.run(
            [str(EXE), "train", "--env", "v1", "--task", "cluster", "--out", str(out), *extra],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            timeout=1200,
        )
    proc.stderr = log.read_text()
    return proc


def test_train_runs_to_the_end_without_a_terminal(tmp_path: Path) -> None:
    # The newcomer's command on a budget CI affords: the cloning scales down with it.
    p = _train_without_a_terminal(tmp_path / "run", "--timesteps", "128", "--n-envs", "2")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "\r" not in p.stderr and "it/s" not in p.stderr  # no bar into a log
    assert (tmp_path / "run" / "model.zip").exists()
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert all(k in run for k in RUN_KEYS) and run["env"] == "sonar_env/SonarMapping-v1"
    assert run["ppo_steps_per_s"] > 0 and run["ppo_wall_seconds"] > 0
    # 12,000 transitions for 60,000 steps: 26 for 128 (it runs on until an episode ends).
    assert run["bc"]["transitions_asked"] == 26
    assert 0 < run["bc"]["transitions"] < 200


@pytest.mark.slow
def test_the_readme_train_command_runs_to_the_end_without_a_terminal(tmp_path: Path) -> None:
    # Issue 23's exact command: 7.5 minutes of cloning, then a crash on the progress bar.
    p = _train_without_a_terminal(tmp_path / "run", "--timesteps", "2048")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "\r" not in p.stderr
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["bc"]["transitions_asked"] == 410 and run["ppo_steps_per_s"] > 0


def test_train_draws_its_bars_on_a_terminal(tmp_path: Path) -> None:
    argv = [str(EXE), "train", "--env", "v1", "--task", "cluster", "--out", str(tmp_path)]
    code, drawn = _in_a_terminal([*argv, "--timesteps", "64", "--n-envs", "2"])
    assert code == 0, drawn[-2000:]
    assert b"demonstrations" in drawn and b"training" in drawn


def test_train_with_the_stop_aware_config_records_it(tmp_path: Path) -> None:
    from agents.train import train

    config = Path(__file__).parents[2] / "agents" / "configs" / "ppo_v1_stop_aware.toml"
    train("cluster", tmp_path, timesteps=64, n_envs=4, config=config, demonstrations=0)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["stop_aware"] == {"truncation_penalty": 1.0, "limit_is_terminal": True}
    assert run["bc"] is None  # --bc-transitions 0: no cloning


def test_bc_transitions_scale_with_the_budget() -> None:
    from agents.train import bc_transitions, load_config

    cfg = load_config(None)
    assert bc_transitions(cfg, 60_000) == bc_transitions(cfg, 300_000) == 12_000
    assert bc_transitions(cfg, 2048) == 410 and bc_transitions(cfg, 0) == 0
    assert bc_transitions(cfg, 0, override=500) == 500
    with pytest.raises(ValueError, match="bc-transitions"):
        bc_transitions(cfg, 10, override=-1)


def test_evaluate_prints_the_intervals_and_writes_exact_map_ci(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "e.json"
    argv = ["evaluate", "--env", "v1", "--policy", "heuristic", "--episodes", "4", "--seed", "3"]
    assert cli.main([*argv, "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    lo, hi = r["exact_map_ci"]
    line = capsys.readouterr()
    assert f"exact_map_rate={r['exact_map_rate']:.3f} [{lo:.3f}, {hi:.3f}]" in line.out
    a, b = r["shadowed_resolved_ci"]
    assert (
        f"shadowed_resolved_rate={r['shadowed_resolved_rate']:.3f} [{a:.3f}, {b:.3f}]" in line.out
    )
    assert line.err == ""  # no bar: stderr is not a terminal under pytest
    assert 0.0 <= r["truncated_rate"] <= 1.0


def test_evaluate_and_benchmark_draw_a_bar_on_a_terminal_only(tmp_path: Path) -> None:
    ev = [str(EXE), "evaluate", "--env", "v1", "--policy", "static", "--episodes", "3"]
    code, drawn = _in_a_terminal(ev)
    # tqdm redraws at most every 0.1 s: the count it shows last is not always the end.
    assert code == 0 and b"cluster: static" in drawn and b"/3 [" in drawn
    bench = [str(EXE), "benchmark", "--env", "v1", "--tasks", "cluster", "--policies", "static"]
    bench += ["--episodes", "2", "--json", str(tmp_path / "b.json"), "--no-strips"]
    code, drawn = _in_a_terminal(bench)
    assert code == 0 and b"benchmark" in drawn and b"/2 [" in drawn
    code, drawn = _in_a_terminal([*bench, "--no-progress"])
    assert code == 0 and b"it/s" not in drawn
    p = subprocess.run(bench, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and p.stderr == ""


def test_a_users_own_policy_gets_its_row(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "my_spinner_mod.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = "my_spinner_mod:make_policy"
    out = tmp_path / "b.json"
    argv = ["benchmark", "--env", "v1", "--tasks", "cluster", "--policies", f"static,{spec}"]
    assert (
        cli.main([*argv, "--episodes", "2", "--seed", "3", "--json", str(out), "--no-strips"]) == 0
    )
    b = json.loads(out.read_text())
    rows = b["results"]["cluster"]
    assert set(rows) == {"static", spec}
    # The spinner never says STOP: the limit ends both episodes; static always STOPs.
    assert rows[spec]["truncated_rate"] == 1.0 and rows["static"]["truncated_rate"] == 0.0
    assert all(e["actions"] == [7] * 20 for e in b["per_episode"]["cluster"][spec])
    ev = tmp_path / "e.json"
    assert (
        cli.main(
            ["evaluate", "--env", "v1", "--policy", spec, "--episodes", "1", "--json", str(ev)]
        )
        == 0
    )
    assert json.loads(ev.read_text())["truncated_rate"] == 1.0


def test_a_bad_policy_spec_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "not_a_policy_mod.py").write_text("def make_policy(task):\n    return 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for spec, says in (
        ("no_such_mod_xyz:make_policy", "cannot import"),
        ("not_a_policy_mod:missing", "no function"),
        ("not_a_policy_mod:make_policy", "has no predict"),
    ):
        assert cli.main(["evaluate", "--env", "v1", "--policy", spec, "--episodes", "1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("sonar-env: error: ") and says in err, err


def test_odometry_reaches_the_env(tmp_path: Path) -> None:
    from agents.rollouts import odometry_kwargs

    # Every version's env takes odometry= (v2 added it to the one env class); default adds
    # nothing, so v1's episodes stay those of a run without the flag.
    assert odometry_kwargs("default", "v1") == {}
    assert odometry_kwargs("none", "v1") == {"odometry": "none"}
    assert odometry_kwargs("hard", "v2") == {"odometry": "hard"}
    with pytest.raises(ValueError, match="--odometry"):
        odometry_kwargs("soft", "v1")
    runs = {}
    for mode in ("default", "hard", None):
        out = tmp_path / f"{mode}.json"
        argv = ["benchmark", "--env", "v1", "--tasks", "cluster", "--policies", "heuristic"]
        argv += ["--episodes", "2", "--seed", "5", "--json", str(out), "--no-strips"]
        assert cli.main(argv + ([] if mode is None else ["--odometry", mode])) == 0
        runs[mode] = json.loads(out.read_text())
    # default is the split's own odometry: the episodes of a run without the flag.
    assert runs["default"]["per_episode"] == runs[None]["per_episode"]
    assert runs["default"]["env_kwargs"] == {} and runs["default"]["odometry"] == "default"
    assert runs["hard"]["env_kwargs"] == {"odometry": "hard"}
    assert runs["hard"]["per_episode"] != runs["default"]["per_episode"]
    ev = tmp_path / "e.json"
    argv = ["evaluate", "--env", "v1", "--policy", "static", "--episodes", "1"]
    assert cli.main([*argv, "--odometry", "none", "--json", str(ev)]) == 0
    assert json.loads(ev.read_text())["env_kwargs"]["odometry"] == "none"
