"""v1 agents: the observation decoder, the baselines, load_policy, the benchmark's numbers."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import agents
import sonar_env  # noqa: F401
from agents.baselines import (
    HeuristicPolicy,
    NextBestViewPolicy,
    OpenLoopPolicy,
    nearest_pivot,
    orbit_action,
)
from agents.benchmark import leaderboard
from agents.egomap import CELL_X, CELL_Y, EgoMap, behind_mask, footprints, occupied_level
from agents.rollouts import Episode, bootstrap_ci, parse_pose_noise, summarise
from sonar_env.envs.active_mapping import EGO_CELLS
from sonar_env.robot import Command

V1 = "sonar_env/SonarMapping-v1"


def _obs_with_pole(x: float, y: float, views: int = 1) -> dict[str, np.ndarray]:
    """A synthetic observation: every cell seen ``views`` times, one occupied cell at (x, y)."""
    occ = np.full((1, EGO_CELLS, EGO_CELLS), 30, np.uint8)
    seen = np.full((1, EGO_CELLS, EGO_CELLS), 17 * views, np.uint8)
    r = int((x + 0.4) / 0.025)
    c = int((0.8 - y) / 0.025)
    occ[0, r, c] = 250
    return {"occupancy": occ, "observed": seen, "pose": np.zeros(4, np.float32)}


def test_egomap_decodes_cells_blobs_and_shadows() -> None:
    ego = EgoMap.from_obs(_obs_with_pole(0.6, 0.1))
    (blob,) = ego.blobs()
    assert abs(blob.x - 0.6) < 0.025 and abs(blob.y - 0.1) < 0.025
    assert math.isclose(blob.bearing, math.atan2(blob.y, blob.x))
    behind = behind_mask([blob], 0.12)
    far = np.hypot(CELL_X, CELL_Y)[behind]
    assert behind.any() and (far > blob.range).all()  # the shadow lies beyond the blob
    assert occupied_level() == round(255 / (1 + math.exp(-0.5)))
    with pytest.raises(ValueError, match="one env's observation"):
        EgoMap.from_obs(
            {"occupancy": np.zeros((2, 1, 64, 64)), "observed": np.zeros((2, 1, 64, 64))}
        )


def test_footprints_follow_the_commanded_pose() -> None:
    (fwd,) = footprints(int(Command.FORWARD), 1)
    (left,) = footprints(int(Command.TURN_LEFT), 1)
    assert math.isclose(fwd.pose.x, 0.10) and fwd.length == pytest.approx(0.10)
    assert fwd.cell_xy[:, 0].min() > 0.45  # ROI starts 0.375 m ahead of the moved bar
    assert left.cell_xy[:, 1].mean() > 0.05 and left.length == 0.0


def test_heuristic_turns_to_a_blob_then_orbits_about_its_range() -> None:
    pol = HeuristicPolicy()
    a, _ = pol.predict(_obs_with_pole(0.6, 0.3), episode_start=np.array([True]))
    assert int(a) == Command.TURN_LEFT  # the blob is 27 deg to the left
    a, _ = pol.predict(_obs_with_pole(0.62, 0.0), episode_start=np.array([True]))
    assert int(a) == orbit_action(nearest_pivot(0.62), left=True) == Command.ORBIT_LEFT_MID
    a, _ = pol.predict(_obs_with_pole(0.62, 0.0, views=3), episode_start=np.array([False]))
    assert int(a) == Command.STOP  # nothing unobserved is left around the blob


def test_nbv_prefers_views_of_the_hidden_region_and_stops_when_seen() -> None:
    obs = _obs_with_pole(0.6, 0.0)
    ego = EgoMap.from_obs(obs)
    hidden = behind_mask(ego.blobs(), 0.12)
    obs["observed"][0][hidden] = 0  # the blob's shadow was never observed
    pol = NextBestViewPolicy()
    gains = pol.gains(EgoMap.from_obs(obs))
    best = max(gains, key=gains.__getitem__)
    assert gains[best] >= pol.min_gain and Command.ACQUIRE not in gains
    assert gains[int(Command.ORBIT_LEFT_MID)] > gains[int(Command.TURN_LEFT)]  # looks behind
    assert int(pol.predict(obs)[0]) == best
    assert int(pol.predict(_obs_with_pole(0.6, 0.0, views=2))[0]) == Command.STOP


def test_openloop_replays_its_plan_and_checks_it() -> None:
    pol = OpenLoopPolicy([9, 9])
    obs = _obs_with_pole(0.6, 0.0)
    acts = [int(pol.predict(obs, episode_start=np.array([t == 0]))[0]) for t in range(4)]
    assert acts == [9, 9, 0, 0]
    with pytest.raises(ValueError, match="v1 actions"):
        OpenLoopPolicy([99])


def test_load_policy_names_and_batches() -> None:
    for name in ("static", "random", "heuristic", "nbv"):
        pol = agents.load_policy(name, task="cluster")
        batch = {k: np.stack([v, v]) for k, v in _obs_with_pole(0.6, 0.0).items()}
        actions, state = pol.predict(batch, deterministic=True)
        assert actions.shape == (2,) and state is None
    with pytest.raises(ValueError, match="neither"):
        agents.load_policy("no-such-policy")
    with pytest.raises(ValueError, match="needs task"):
        agents.load_policy("openloop")


def test_baselines_play_real_episodes() -> None:
    env = gym.make(V1, task="cluster", split="train", max_steps=8)
    for name in ("static", "random", "heuristic", "nbv"):
        pol = agents.load_policy(name, task="cluster")
        obs, info = env.reset(seed=3)
        for t in range(8):
            a, _ = pol.predict(obs, episode_start=np.array([t == 0]))
            obs, _, term, trunc, info = env.step(int(a))
            if term or trunc:
                break
        assert term or trunc
        assert {"exact_map", "moves", "shadowed_resolved"} <= set(info)
        if name == "static":
            assert info["moves"] == 0 and t == 0


def test_summary_keys_and_bootstrap_ci() -> None:
    eps = [Episode(i, 3, 3 - i % 2, 1, 1 - i % 2, 0, i % 3 == 0, 2, 0.2, 3, 0.0) for i in range(40)]
    s = summarise(eps)
    assert s["episodes"] == 40 and s["shadowed_resolved_rate"] == 0.5
    assert s["exact_map_rate"] == pytest.approx(np.mean([e.exact_map for e in eps]))
    lo, hi = s["exact_map_ci"]
    assert lo < s["exact_map_rate"] < hi and hi - lo < 0.4
    assert bootstrap_ci([1.0, 1.0, 1.0]) == [1.0, 1.0]
    tp, fn = sum(e.poles_resolved for e in eps), sum(3 - e.poles_resolved for e in eps)
    assert s["f1"] == pytest.approx(2 * tp / (2 * tp + fn))
    table = leaderboard({"episodes": 40, "seed": 0, "results": {"cluster": {"x": s}}})
    assert "| x |" in table and "cluster" in table
    assert parse_pose_noise("0.01,2") == (0.01, 2.0)
    with pytest.raises(ValueError, match="METRES,DEGREES"):
        parse_pose_noise("1cm")


def test_evaluate_v1_cli_writes_the_benchmark_keys(tmp_path) -> None:
    from sonar_env.cli import main

    out = tmp_path / "e.json"
    argv = ["evaluate", "--env", "v1", "--task", "cluster", "--policy", "static"]
    assert main([*argv, "--episodes", "3", "--pose-noise", "0.01,2", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert (
        r["episodes"] == 3 and r["moves_mean"] == 0 and r["env_kwargs"]["pose_noise"] == [0.01, 2]
    )
    for key in (
        "shadowed_resolved_rate",
        "exact_map_rate",
        "exact_map_ci",
        "f1",
        "path_length_mean",
    ):
        assert key in r


def test_benchmark_json_leaderboard_and_figures(tmp_path) -> None:
    from agents.benchmark import benchmark, write_report

    out = benchmark(["cluster"], ["static", "random"], 2, seed=3)
    row = out["results"]["cluster"]
    keys = ("shadowed_resolved_rate", "exact_map_rate", "exact_map_ci", "f1", "fp_per_episode")
    assert all(k in row[p] for p in ("static", "random") for k in (*keys, "moves_mean"))
    assert row["static"]["moves_mean"] == 0 and row["static"]["episodes"] == 2
    # Paired: every policy played the same scenes.
    seeds = {p: [e["seed"] for e in out["per_episode"]["cluster"][p]] for p in ("static", "random")}
    assert seeds["static"] == seeds["random"]
    for path in write_report(out, tmp_path, strips=False):
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" or path.suffix == ".md"
    assert "| static |" in (tmp_path / "leaderboard.md").read_text()
    with pytest.raises(ValueError, match="unknown"):
        benchmark(["nowhere"], ["static"], 1, 0)


@pytest.mark.slow
def test_episode_strip_is_a_png(tmp_path) -> None:
    from agents.benchmark import plot_strip

    plot_strip("cluster", "heuristic", 5, tmp_path / "strip.png")
    assert (tmp_path / "strip.png").read_bytes()[:4] == b"\x89PNG"


def test_shadowed_ci_brackets_the_pooled_rate() -> None:
    from agents.rollouts import ratio_ci

    rng = np.random.default_rng(1)
    den = rng.integers(1, 6, 200).tolist()
    num = [int(rng.integers(0, d + 1)) for d in den]
    lo, hi = ratio_ci(num, den)
    pooled = sum(num) / sum(den)
    assert lo < pooled < hi and hi - lo < 0.15
    assert ratio_ci([1, 2], [2, 4]) == [0.5, 0.5]
