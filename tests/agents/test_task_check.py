"""SonarMapping-v2: its registration, its task table's sectors and checks, and the gate.

The gate test runs ``agents.task_check.task_check`` on a few episodes (8, against the
acceptance's 60), so its thresholds sit below the published gates by about the sampling
error of 8 episodes (expert >= 0.75 without odometry noise where the gate is 0.90; best
fixed plan <= 0.5 where it is 0.35). A task the planner cannot survey, as v1's multi was
for v1's expert (0.000 exact maps on 300 test episodes, README), fails them.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import sonar_env  # noqa: F401  (registers the envs)
from agents.task_check import task_check
from sonar_env.envs import ENV_ID_V2
from sonar_env.perception.mapping import WorldGrid
from sonar_env.tasks import (
    ODOMETRY_HARD,
    TASKS_V2,
    LayoutConfig,
    TaskConfig,
    get_task,
)


@pytest.mark.parametrize("task", sorted(TASKS_V2))
def test_v2_makes_every_task_with_its_own_table(task: str) -> None:
    env = gym.make(ENV_ID_V2, task=task, split="test")
    env.reset(seed=3)
    u = env.unwrapped
    assert u.version == "v2"  # type: ignore[attr-defined]
    assert u.config is get_task(task, "test", "v2")  # type: ignore[attr-defined]
    env.close()


def test_odometry_settings() -> None:
    hard = gym.make(ENV_ID_V2, task="cluster", odometry="hard").unwrapped
    hard.reset(seed=1)
    assert hard.pose_noise_episode == ODOMETRY_HARD == (0.01, 2.0)  # type: ignore[attr-defined]
    none = gym.make(ENV_ID_V2, task="cluster", split="test", odometry="none").unwrapped
    none.reset(seed=1)
    assert none.pose_noise_episode == (0.0, 0.0)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="odometry"):
        gym.make(ENV_ID_V2, task="cluster", odometry="soft")
    with pytest.raises(ValueError, match="not both"):
        gym.make(ENV_ID_V2, task="cluster", odometry="hard", pose_noise=(0.0, 0.0))


def test_v2_test_noise_and_splits_differ() -> None:
    for task, splits in TASKS_V2.items():
        r = splits["test"].randomization
        assert r.pose_noise_xy[1] <= 0.005 and r.pose_noise_heading_deg[1] <= 1.0, task
        assert splits["train"].layout != splits["test"].layout, task


def test_every_multi_pole_lies_in_the_sector() -> None:
    env = gym.make(ENV_ID_V2, task="multi", split="test").unwrapped
    lay = env.config.layout  # type: ignore[attr-defined]
    reach = lay.cluster_radius + max(lay.shadow_depth)
    for seed in range(12):
        env.reset(seed=seed)
        start = env.layout.start  # type: ignore[attr-defined]
        for x, y in env.scene.centers:  # type: ignore[attr-defined]
            r = math.hypot(x - start.x, y - start.y)
            off = abs(
                math.remainder(math.atan2(y - start.y, x - start.x) - start.heading, math.tau)
            )
            assert lay.cluster_range[0] - reach <= r <= lay.cluster_range[1] + reach
            assert off <= math.radians(lay.cluster_bearing_deg) + math.asin(min(reach / r, 1))


def test_impossible_configurations_name_their_field() -> None:
    world = WorldGrid(2.0, 2.0, 0.025)
    with pytest.raises(ValueError, match="cluster_range"):
        TaskConfig("far", "test", world, LayoutConfig(cluster_range=(3.0, 3.5)), 20)
    with pytest.raises(ValueError, match="poles_per_cluster"):
        LayoutConfig(poles_per_cluster=(2, 30))
    with pytest.raises(ValueError, match="max_steps"):
        TaskConfig("short", "test", world, LayoutConfig(), 6, expert_moves=5.6)
    with pytest.raises(ValueError, match="n_clusters"):
        LayoutConfig("multi", n_clusters=(9, 9), sector_clusters="all", cluster_bearing_deg=10.0)


@pytest.mark.parametrize("task", ["cluster", "multi"])
def test_the_gate_holds_on_a_few_episodes(task: str) -> None:
    out = task_check(task, "test", "v2", "none", episodes=8, seed=2024, plans=80, search_episodes=4)
    assert out["expert_exact_map_rate"] >= 0.75
    assert out["openloop_best_exact_map_rate"] <= 0.5
    assert out["max_steps"] >= 1.5 * out["expert_moves_mean"]
    assert out["openloop_plans_searched"] >= 80
    assert np.isfinite(out["never_in_view_rate"]) and out["never_in_view_rate"] < 0.2
