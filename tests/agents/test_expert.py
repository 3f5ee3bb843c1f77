"""The privileged expert: the ceiling a policy that knows the ground truth reaches."""

from __future__ import annotations

import math
import runpy
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sonar_env  # noqa: F401 (registers the envs)
from agents.expert import PrivilegedExpert
from agents.rollouts import run_episodes
from sonar_env import Pose, Scene
from sonar_env.robot import Command


def _episode(env, expert, **reset):
    env.reset(**reset)
    actions = []
    while True:
        a = expert.act(env.unwrapped)
        actions.append(a)
        _, _, term, trunc, info = env.step(a)
        if term or trunc:
            return actions, info


def test_expert_looks_behind_the_occluder_then_stops():
    # A pole 12 cm straight behind another, 0.6 m ahead: shadowed from the start pose.
    env = gym.make("sonar_env/SonarMapping-v1", task="cluster", split="train")
    scene = Scene([(1.6, 1.0), (1.72, 1.0)])
    actions, info = _episode(
        env, PrivilegedExpert(), seed=0, options={"scene": scene, "pose": Pose(1.0, 1.0, 0.0)}
    )
    assert info["shadowed_at_start"] == 1
    assert info["exact_map"] and info["shadowed_resolved"] == 1
    assert actions[-1] == Command.STOP and 2 <= len(actions) <= 4  # one or two views, STOP
    # It sees the pair from the start: no search, a move that looks past the occluder.
    assert Command.TURN_LEFT not in actions and Command.TURN_RIGHT not in actions


def test_expert_searches_for_what_the_map_has_not_found():
    # Nothing in view at the start: it explores (turns towards unobserved floor), never STOPs
    # while a pole is left to find, and finds it.
    env = gym.make("sonar_env/SonarMapping-v1", task="cluster", split="train")
    scene = Scene([(1.0, 1.6), (1.0, 1.72)])  # 90 degrees to the left
    actions, info = _episode(
        env, PrivilegedExpert(), seed=0, options={"scene": scene, "pose": Pose(1.0, 1.0, 0.0)}
    )
    assert actions[0] in (Command.TURN_LEFT, Command.TURN_RIGHT)
    assert info["poles_resolved"] == 2


def _right_cluster(heading: float) -> tuple[Scene, Pose]:
    # Two poles 28 degrees to the right of the start heading, out of view at the start.
    b, r = heading + math.radians(-28.0), 0.62
    x, y = 1.0 + r * math.cos(b), 1.0 + r * math.sin(b)
    scene = Scene([(x, y), (x + 0.12 * math.cos(b), y + 0.12 * math.sin(b))])
    return scene, Pose(1.0, 1.0, heading)


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 2.5, -2.0])
def test_expert_searches_both_sides_of_the_start_heading(heading):
    # Both turns uncover as many cells; an explorer without the task's prior turned left
    # until the step limit.
    env = gym.make("sonar_env/SonarMapping-v1", task="cluster", split="train")
    scene, start = _right_cluster(heading)
    actions, info = _episode(
        env, PrivilegedExpert(), seed=0, options={"scene": scene, "pose": start}
    )
    assert Command.TURN_RIGHT in actions
    assert info["exact_map"] and actions[-1] == Command.STOP and len(actions) < 12


def test_expert_reused_mid_episode_plans_as_a_fresh_one():
    # One expert, first asked after a step of another episode: its per-episode state
    # (the first cluster's sector) must follow the env's layout, not the step count.
    env = gym.make("sonar_env/SonarMapping-v1", task="cluster", split="train")
    used = PrivilegedExpert()
    scene, start = _right_cluster(0.0)
    _episode(env, used, seed=0, options={"scene": scene, "pose": start})
    runs = []
    for expert in (used, PrivilegedExpert()):
        scene, start = _right_cluster(2.5)
        env.reset(seed=0, options={"scene": scene, "pose": start})
        env.step(Command.ACQUIRE)  # someone else drove the first step
        actions = []
        while True:
            a = expert.act(env.unwrapped)
            actions.append(a)
            *_, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        runs.append(actions)
    assert runs[0] == runs[1]


def test_the_sector_leads_only_until_something_is_found(monkeypatch):
    # A pair straight ahead (found by the first reading) and a lone pole behind the start:
    # exploring for the lone pole, the first cluster's sector must no longer count.
    env = gym.make("sonar_env/SonarMapping-v1", task="multi", split="train")
    scene = Scene([(1.6, 1.25), (1.72, 1.25), (0.45, 1.25)])
    expert = PrivilegedExpert()
    calls: list[int] = []
    prior = expert._prior

    def spy(e):  # type: ignore[no-untyped-def]
        calls.append(len(e._score().blobs))
        return prior(e)

    monkeypatch.setattr(expert, "_prior", spy)
    actions, info = _episode(
        env, expert, seed=0, options={"scene": scene, "pose": Pose(1.0, 1.25, 0.0)}
    )
    assert info["poles_resolved"] >= 2 and len(actions) > 3  # it went on exploring
    assert calls == [] or max(calls) == 0


def test_expert_is_deterministic_and_runs_through_the_rollouts():
    a = run_episodes("expert", "cluster", [11, 12, 13])
    b = run_episodes("expert", "cluster", [11, 12, 13])
    assert [e.actions for e in a] == [e.actions for e in b]
    assert np.mean([e.exact_map for e in a]) >= 2 / 3


def test_expert_refuses_a_backend_without_ground_truth(tmp_path):
    from sonar_env.backends.replay import ReplayBackend
    from tests.backends.test_recording import _record

    path = tmp_path / "run.h5"
    _record(path, 2)
    with pytest.raises(ValueError, match="simulator only"):
        kwargs = {"backend": ReplayBackend(path), "reward": "infogain"}
        run_episodes("expert", "cluster", [0], env_kwargs=kwargs)


def test_v0_evaluate_points_v1_policies_to_env_v1():
    from agents.v0.evaluate import make_policy

    for name in ("expert", "openloop", "ppo_infogain"):
        with pytest.raises(ValueError, match="add --env v1"):
            make_policy(name)


def _run_example(name: str, argv: list[str], monkeypatch, capsys) -> str:
    monkeypatch.setattr(sys, "argv", [name, *argv])
    runpy.run_path(str(Path(__file__).parents[2] / "examples" / name), run_name="__main__")
    return capsys.readouterr().out


def test_task_ceiling_example_splits_the_misses(monkeypatch, capsys):
    # One step each: some clusters start out of view and are never seen.
    out = _run_example(
        "task_ceiling.py",
        ["--task", "cluster", "--episodes", "6", "--seed", "11", "--max-steps", "1"],
        monkeypatch,
        capsys,
    )
    rows = {}
    for line in out.splitlines()[1:]:
        name, value = line.split("  ", 1)
        rows[name] = float(value.split()[0])
    never, seen_rate = rows["poles never in view unshadowed"], rows["resolved of those in view"]
    assert 0.0 < never < 1.0
    # Resolved poles are those seen and resolved, and any resolved unseen.
    assert rows["poles resolved"] >= (1.0 - never) * seen_rate - 1e-3


def test_pose_noise_ceiling_example_replays_the_expert(monkeypatch, capsys):
    out = _run_example(
        "pose_noise_ceiling.py", ["--policy", "expert", "--episodes", "2"], monkeypatch, capsys
    )
    names = [line.split()[0] for line in out.splitlines()[2:]]
    assert names == ["env", "previous", "odometry", "anchored", "true"]
