"""SonarMapping-v1: checkers, determinism, batched = single, scoring, penalties, info, scenes."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from _compare import same
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.wrappers import TimeLimit
from scipy.optimize import linear_sum_assignment
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sonar_env
from sonar_env import Pose, Scene
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.envs.active_mapping import ActiveMappingEnv
from sonar_env.geometry import wrap_angle
from sonar_env.perception.alignment import PointAlignmentConfig, align_points
from sonar_env.perception.mapping import WorldGrid
from sonar_env.perception.matching import match, score_batch
from sonar_env.robot import Command, target_pose
from sonar_env.tasks import TASKS, get_task

ENV_ID = sonar_env.ENV_ID_V1
SPLITS = [(t, s) for t in sorted(TASKS) for s in ("train", "test")]
GT_KEYS = {
    "n_poles",
    "poles_resolved",
    "shadowed_at_start",
    "shadowed_resolved",
    "false_positives",
    "exact_map",
    "true_pose",
}
FREE_KEYS = {"moves", "path_length", "blocked", "pose", "blobs"}


@pytest.mark.parametrize(("task", "split"), SPLITS)
def test_checkers_pass_without_warnings(task: str, split: str) -> None:
    # make() of v1 carries one notice, Gymnasium's own: v2 supersedes it. The checkers add none.
    with warnings.catch_warnings(record=True) as made:
        warnings.simplefilter("always")
        envs = gym.make(ENV_ID, task=task, split=split), gym.make(ENV_ID, task=task, split=split)
    assert {str(w.message) for w in made} <= {
        f"\x1b[33mWARN: The environment {ENV_ID} is out of date. You should consider upgrading "
        "to version `v2`.\x1b[0m"
    }
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(envs[0].unwrapped)
        sb3_check_env(envs[1])
    assert not [str(w.message) for w in caught]


def _rollout(task: str, seed: int, steps: int = 25, **kwargs: object) -> list[object]:
    env = gym.make(ENV_ID, task=task, split="test", **kwargs)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out: list[object] = [obs, info]
    for _ in range(steps):
        step = env.step(env.action_space.sample())
        out.append(step)
        if step[2] or step[3]:
            out.append(env.reset())
    return out


@pytest.mark.parametrize("task", sorted(TASKS))
def test_seeded_rollouts_are_identical(task: str) -> None:
    assert_same(_rollout(task, 5), _rollout(task, 5))


def assert_same(a: object, b: object) -> None:
    assert same(a, b)


def test_different_seeds_differ() -> None:
    a, b = gym.make(ENV_ID), gym.make(ENV_ID)
    assert not np.array_equal(a.reset(seed=1)[0]["occupancy"], b.reset(seed=2)[0]["occupancy"]) or (
        a.unwrapped.scene != b.unwrapped.scene
    )


def _vector_rollout(mode: str, task: str, split: str, steps: int, **kwargs: object) -> list[object]:
    env = gym.make_vec(
        ENV_ID, num_envs=3, vectorization_mode=mode, task=task, split=split, **kwargs
    )
    out: list[object] = [env.reset(seed=11)]
    rng = np.random.default_rng(0)
    for t in range(steps):
        actions = rng.integers(0 if t > 2 else 1, len(Command), 3)
        obs, reward, term, trunc, info = env.step(actions)
        out.append(
            (
                obs,
                np.round(reward, 12),
                term,
                trunc,
                {k: v for k, v in info.items() if not k.startswith("_")},
            )
        )
    env.close()
    return out


@pytest.mark.parametrize(
    ("task", "split"), [("cluster", "train"), ("cluster", "test"), ("room", "test")]
)
def test_batched_env_equals_single_envs(task: str, split: str) -> None:
    assert_same(
        _vector_rollout("vector_entry_point", task, split, 25),
        _vector_rollout("sync", task, split, 25),
    )


def test_sharded_env_equals_batched_env() -> None:
    sharded = _vector_rollout("vector_entry_point", "cluster", "train", 12, workers=2)
    assert_same(sharded, _vector_rollout("vector_entry_point", "cluster", "train", 12))


def test_the_env_pickles_and_goes_on_alike() -> None:
    env = ActiveMappingEnv(task="cluster")
    env.reset(seed=3)
    env.step(Command.ORBIT_LEFT_MID)
    clone = pickle.loads(pickle.dumps(env))
    assert_same(env.step(Command.TURN_LEFT), clone.step(Command.TURN_LEFT))


# ---------------------------------------------------------------------- scoring
def test_matching_is_one_to_one() -> None:
    poles = np.array([[0.0, 0.0], [0.10, 0.0]])
    # One blob between two poles can serve only one of them.
    s = match(np.array([[0.04, 0.0]]), poles, 0.045)
    assert s.resolved.tolist() == [True, False] and s.false_positives == 0
    # Two blobs on one pole: one matches, the other is a false positive.
    s = match(np.array([[0.0, 0.01], [0.0, -0.02]]), poles, 0.045)
    assert s.resolved.tolist() == [True, False] and s.false_positives == 1
    # Beyond tolerance nothing matches.
    s = match(np.array([[0.0, 0.05]]), poles, 0.045)
    assert not s.resolved.any() and s.false_positives == 1


def test_a_blob_on_a_wall_is_not_a_false_positive() -> None:
    walls = np.array([[0.0, 1.0, 1.0, 1.0]])
    s = match(np.array([[0.5, 0.98], [0.5, 0.5]]), np.zeros((0, 2)), 0.045, walls)
    assert s.false_positives == 1


def test_egocentric_window_equals_its_definition() -> None:
    from sonar_env.envs.active_mapping import (
        EGO_BEHIND,
        EGO_CELLS,
        EGO_RESOLUTION,
        egocentric,
    )

    env = ActiveMappingEnv(task="cluster")
    env.reset(seed=4)
    for a in (Command.ORBIT_LEFT_MID, Command.FORWARD, Command.TURN_LEFT):
        env.step(a)
    log_odds, views = env.map.log_odds.reshape(-1), env.map.views.reshape(-1)
    x0, y0, res, nx, ny = env._ego_grid
    rng = np.random.default_rng(0)
    # The bar's own poses, then poses partly and wholly off the map, any heading.
    poses = [(env.pose.x, env.pose.y, env.pose.heading)]
    poses += [
        (x0 + rng.uniform(-1, 3), y0 + rng.uniform(-1, 3), rng.uniform(-7, 7)) for _ in range(5)
    ]
    for px, py, h in poses:
        c, s = math.cos(h), math.sin(h)
        occupancy = np.empty(EGO_CELLS * EGO_CELLS, np.uint8)
        observed = np.empty_like(occupancy)
        egocentric(log_odds, views, px, py, c, s, env._ego_grid, occupancy, observed)
        # The nearest world cell of each window cell's centre, as the kernel steps to it.
        by0 = EGO_CELLS * EGO_RESOLUTION / 2 - 0.5 * EGO_RESOLUTION
        sx, sy = (s * EGO_RESOLUTION) * (1.0 / res), (-c * EGO_RESOLUTION) * (1.0 / res)
        want_occ, want_obs = np.full_like(occupancy, 255), np.full_like(observed, 255)
        for r in range(EGO_CELLS):
            bx = (r + 0.5) * EGO_RESOLUTION - EGO_BEHIND
            wx = (px + c * bx - s * by0 - x0) * (1.0 / res)
            wy = (py + s * bx + c * by0 - y0) * (1.0 / res)
            for col in range(EGO_CELLS):
                ix, iy = math.floor(wx + col * sx), math.floor(wy + col * sy)
                if 0 <= ix < nx and 0 <= iy < ny:
                    j, k = iy * nx + ix, r * EGO_CELLS + col
                    lo = log_odds[j]
                    want_occ[k] = 128 if lo == 0 else np.rint(255.0 / (1.0 + np.exp(-lo)))
                    want_obs[k] = min(views[j], 15) * 17
        np.testing.assert_array_equal(occupancy, want_occ)
        np.testing.assert_array_equal(observed, want_obs)


def test_compiled_batch_score_equals_linear_sum_assignment() -> None:
    rng = np.random.default_rng(0)
    world = WorldGrid(1.0, 1.0, 0.025)
    ny, nx = world.shape
    for _ in range(30):
        log_odds = np.where(rng.random((1, ny * nx)) < 0.01, 2.0, -0.5)
        poles = rng.uniform(0.05, 0.95, (1, 6, 2))
        counts = np.array([6])
        resolved, fps, nblobs = score_batch(
            log_odds,
            world,
            0.5,
            poles,
            counts,
            np.zeros((1, 1, 4)),
            np.zeros(1, dtype=np.int64),
            0.045,
        )
        ref = match(sonar_env.perception.matching.blobs(log_odds[0], world, 0.5), poles[0], 0.045)
        assert resolved[0].tolist() == ref.resolved.tolist()
        assert fps[0] == ref.false_positives and nblobs[0] == len(ref.blobs)
        # And the assignment is optimal: as many matches as Kuhn-Munkres finds.
        d = np.linalg.norm(ref.blobs[:, None] - poles[0][None], axis=-1)
        rows, cols = linear_sum_assignment(np.where(d <= 0.045, d, 1e6))
        assert int((d[rows, cols] <= 0.045).sum()) == int(resolved.sum())


# ---------------------------------------------------------------------- rewards and limits
def _episode(env: gym.Env, plan: list[int], seed: int) -> float:
    env.reset(seed=seed)
    total = 0.0
    for a in plan:
        _, r, term, trunc, _ = env.step(a)
        total += float(r)
        if term or trunc:
            break
    return total


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make(ENV_ID, max_episode_steps=5),
        lambda: gym.make(ENV_ID, max_steps=50),
        lambda: TimeLimit(gym.make(ENV_ID), 3),
        lambda: gym.make(ENV_ID),
    ],
    ids=["max_episode_steps", "max_steps", "TimeLimit", "default"],
)
def test_running_out_the_clock_never_beats_stop(make: object) -> None:
    env = make()  # type: ignore[operator]
    for seed in range(4):
        stop = _episode(env, [Command.STOP], seed)
        acquire = _episode(env, [Command.ACQUIRE] * 60, seed)
        assert acquire < stop
        # Potential-based: STOP first returns exactly the unresolved poles' charge.
        info = env.unwrapped._info()
        assert stop == pytest.approx(-2.0 * (info["n_poles"] - info["poles_resolved"]))


def test_step_after_the_end_raises() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.step(Command.STOP)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(Command.ACQUIRE)


def test_infogain_pays_nothing_for_acquiring_in_place() -> None:
    env = gym.make(ENV_ID, reward="infogain")
    env.reset(seed=4)
    rewards = [env.step(Command.ACQUIRE)[1] for _ in range(3)]
    assert all(r <= 0.0 for r in rewards[1:])


# ---------------------------------------------------------------------- info
def test_info_holds_every_key_with_the_simulator() -> None:
    env = gym.make(ENV_ID)
    _, info = env.reset(seed=0)
    assert set(info) == GT_KEYS | FREE_KEYS
    assert info["shadowed_at_start"] >= 1


class ExternalBackend(AcquisitionBackend):
    """A backend that is not the simulator (as a board or a recording is), serving its captures."""

    def __init__(self) -> None:
        self._sim = SimulatedBackend(Scene([(0.6, 0.0), (0.7, 0.0)]))
        self.n_tx, self.n_rx = self._sim.n_tx, self._sim.n_rx
        self.n_samples, self.sample_rate = self._sim.n_samples, self._sim.sample_rate

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        return self._sim.acquire(pose, rng)


def test_without_ground_truth_info_has_no_ground_truth_keys() -> None:
    env = gym.make(ENV_ID, backend=ExternalBackend(), reward="infogain")
    _, info = env.reset(seed=0)
    assert set(info) == FREE_KEYS
    _, _, _, _, info = env.step(Command.ACQUIRE)
    assert set(info) == FREE_KEYS and info["blobs"] >= 1
    with pytest.raises(ValueError, match="ground truth"):
        gym.make(ENV_ID, backend=ExternalBackend(), reward="shadow")


# ---------------------------------------------------------------------- layouts, randomisation
@pytest.mark.parametrize(("task", "split"), SPLITS)
def test_every_layout_holds_a_shadowed_pole_on_the_floor(task: str, split: str) -> None:
    env = ActiveMappingEnv(task=task, split=split)
    cfg = get_task(task, split)
    for seed in range(6):
        env.reset(seed=seed)
        assert env.shadowed_at_start.any()
        c = env.scene.centers
        x0, y0, x1, y1 = env.bounds
        assert np.all((c[:, 0] > x0) & (c[:, 0] < x1) & (c[:, 1] > y0) & (c[:, 1] < y1))
        d = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(len(c))
        assert d.min() >= cfg.layout.min_spacing - 1e-9


def test_test_splits_differ_in_distribution() -> None:
    for task in TASKS:
        train, test = get_task(task, "train"), get_task(task, "test")
        assert train.layout != test.layout and test.randomize and not train.randomize


def test_randomisation_draws_within_its_ranges() -> None:
    env = ActiveMappingEnv(task="cluster", split="test")
    r = env.config.randomization
    temps, noises = [], []
    for seed in range(12):
        env.reset(seed=seed)
        sim = env.backend.simulator  # type: ignore[attr-defined]
        temps.append(sim.medium.temperature_c)
        assert r.humidity_pct[0] <= sim.medium.relative_humidity <= r.humidity_pct[1]
        assert np.all(np.abs(sim.rig.rx_gain_db) <= r.gain_db) and np.all(
            np.abs(sim.rig.tx_gain_db) <= r.gain_db
        )
        noises.append(sim.rig.noise_lsb / env.rig.noise_lsb)
        sxy, sdeg = env.pose_noise_episode
        assert r.pose_noise_xy[0] <= sxy <= r.pose_noise_xy[1]
        assert r.pose_noise_heading_deg[0] <= sdeg <= r.pose_noise_heading_deg[1]
    assert min(temps) >= r.temperature_c[0] and max(temps) <= r.temperature_c[1]
    assert (
        len(set(temps)) == 12
        and min(noises) >= r.noise_scale[0]
        and max(noises) <= r.noise_scale[1]
    )


def test_randomisation_off_keeps_the_nominal_rig() -> None:
    env = ActiveMappingEnv(task="cluster", split="test", randomize=False)
    env.reset(seed=0)
    assert env.backend.simulator is env._nominal_simulator  # type: ignore[attr-defined]
    assert env.pose_noise_episode == (0.0, 0.0)


@pytest.mark.parametrize(
    ("scene", "what"),
    [
        (Scene([(5.0, 5.0)]), "not inside the arena"),
        (Scene([(1.0, 1.0), (1.0, 1.0)]), "at the same spot"),
        (Scene([(1.0, 1.0), (1.01, 1.0)]), "overlapping"),
    ],
)
def test_scenes_that_cannot_stand_are_refused(scene: Scene, what: str) -> None:
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=what):
        env.reset(seed=0, options={"scene": scene})


def test_a_fixed_scene_runs() -> None:
    env = gym.make(ENV_ID)
    scene = Scene([(1.6, 1.0), (1.72, 1.0), (1.55, 1.12)])
    _, info = env.reset(seed=0, options={"scene": scene, "pose": Pose(1.0, 1.0, 0.0)})
    assert info["n_poles"] == 3 and info["shadowed_at_start"] >= 1


# ---------------------------------------------------------------------- motion, alignment
def test_orbits_keep_their_pivot_in_place() -> None:
    p = Pose(0.3, -0.2, 0.7)
    for a, r in zip(
        range(Command.ORBIT_LEFT_NEAR, len(Command), 2), (0.45, 0.60, 0.75), strict=True
    ):
        for action in (a, a + 1):
            q = target_pose(p, action)
            pivot = p.to_world(np.array([[r, 0.0]]))
            assert np.allclose(q.to_world(np.array([[r, 0.0]])), pivot)
            assert abs(wrap_angle(q.heading - p.heading)) == pytest.approx(math.radians(15.0))


def test_point_alignment_recovers_a_perturbed_pose() -> None:
    rng = np.random.default_rng(1)
    truth = Pose(1.0, 1.0, 0.3)
    bar = np.array([[0.60, 0.02], [0.66, -0.07], [0.55, 0.09]])
    world = truth.to_world(bar)
    for _ in range(20):
        e = rng.normal(0.0, 1.0, 3) * [0.01, 0.01, math.radians(2.0)]
        odo = Pose(truth.x + e[0], truth.y + e[1], truth.heading + e[2])
        est = align_points(odo, bar, world)
        assert np.abs(est.to_world(bar) - world).max() < 0.25 * max(
            np.abs(odo.to_world(bar) - world).max(), 0.004
        )


def test_alignment_prior_widens_with_the_moves_since_a_correction() -> None:
    base = PointAlignmentConfig()
    assert base.widened(0) is base and base.widened(1) is base
    four = base.widened(4)
    assert four.sigma_xy == 2 * base.sigma_xy and four.sigma_heading == 2 * base.sigma_heading
    assert four.search_heading == base.max_search_heading  # 24 deg capped at 20
    assert base.search_xy < four.search_xy <= base.max_search_xy
    # A reading far off after several unaligned moves is found only by the widened search.
    truth = Pose(1.0, 1.0, 0.3)
    bar = np.array([[0.60, 0.02], [0.66, -0.07], [0.55, 0.09], [0.72, 0.05]])
    world = truth.to_world(bar)
    odo = Pose(truth.x + 0.03, truth.y - 0.02, truth.heading + math.radians(18.0))
    far = np.abs(align_points(odo, bar, world, moves=1).to_world(bar) - world).max()
    near = np.abs(align_points(odo, bar, world, moves=6).to_world(bar) - world).max()
    assert near < 0.005 < far


def test_alignment_follows_the_odometry_spec() -> None:
    base = PointAlignmentConfig()
    assert base.for_odometry(0.01, math.radians(2.0)) is base
    half = base.for_odometry(0.005, math.radians(1.0))
    assert math.isclose(half.sigma_xy, base.sigma_xy / 2)
    assert math.isclose(half.search_heading, base.search_heading / 2)
    assert half.gate == base.gate and half.sigma_point == base.sigma_point  # the sonar's own
    exact = base.for_odometry(0.0, 0.0)  # floored: a few millimetres, tenths of a degree
    assert math.isclose(exact.search_xy, base.search_xy * base.min_scale)
    assert exact.widened(4).sigma_heading == 2 * exact.sigma_heading
    with pytest.raises(ValueError, match="odometry errors"):
        base.for_odometry(-0.01, 0.0)


def test_alignment_keeps_the_pose_object_when_nothing_pairs() -> None:
    pose = Pose(1.0, 1.0, 0.0)
    assert align_points(pose, np.zeros((0, 2)), np.ones((3, 2))) is pose
    assert align_points(pose, np.array([[0.6, 0.0]]), np.array([[5.0, 5.0]])) is pose


def test_env_widens_the_prior_per_move_and_scales_it_to_the_episode(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import sonar_env.envs.active_mapping as am

    calls: list[int] = []
    corrected = {"yes": False}

    def spy(pose, detections, points, config, moves=1):  # type: ignore[no-untyped-def]
        calls.append(moves)
        return Pose(pose.x + 1e-4, pose.y, pose.heading) if corrected["yes"] else pose

    monkeypatch.setattr(am, "align_points", spy)
    env = ActiveMappingEnv(task="cluster", pose_noise=(0.005, 1.0))
    assert env.alignment.for_odometry(0.005, math.radians(1.0)) is not env.alignment
    # Nothing pairs: every reading widens the prior by one more move.
    env.reset(seed=0, options={"scene": Scene([(1.6, 1.0)]), "pose": Pose(1.0, 1.0, 0.0)})
    assert env._alignment == env.alignment.for_odometry(0.005, math.radians(1.0))
    for _ in range(4):
        env.step(Command.TURN_LEFT)
    assert calls == [1, 2, 3, 4]
    # A correction starts the count again; ACQUIRE (no move) is aligned with no widening.
    calls.clear()
    corrected["yes"] = True
    env.step(Command.TURN_LEFT)
    env.step(Command.ACQUIRE)
    env.step(Command.TURN_LEFT)
    assert calls == [5, 0, 1]
    # A new episode starts from scratch.
    calls.clear()
    corrected["yes"] = False
    env.reset(seed=1, options={"scene": Scene([(1.6, 1.0)]), "pose": Pose(1.0, 1.0, 0.0)})
    env.step(Command.TURN_LEFT)
    env.step(Command.TURN_LEFT)
    assert calls == [1, 2]


def test_odometry_noise_does_not_collapse_mapping() -> None:
    # The same scenes and plan under 1 cm / 2 deg odometry noise, with and without alignment.
    plan = [Command.ORBIT_LEFT_MID] * 3 + [Command.ORBIT_RIGHT_MID] * 6
    scene = Scene([(1.6, 1.0), (1.72, 1.0), (1.57, 1.13)])
    resolved = {}
    off = PointAlignmentConfig(min_pairs=99)
    for name, noise, alignment in (
        ("exact", (0.0, 0.0), None),
        ("aligned", (0.01, 2.0), None),
        ("odometry", (0.01, 2.0), off),
    ):
        env = ActiveMappingEnv(task="cluster", pose_noise=noise, alignment=alignment)
        total = 0
        for seed in range(8):
            env.reset(seed=seed, options={"scene": scene, "pose": Pose(1.0, 1.0, 0.0)})
            for a in plan:
                _, _, _, _, info = env.step(a)
            total += info["poles_resolved"]
        resolved[name] = total / (8 * len(scene))
    assert resolved["exact"] > 0.9
    assert resolved["aligned"] >= 0.7 and resolved["aligned"] >= resolved["odometry"] + 0.15


def test_render_rgb_array() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(Command.TURN_LEFT)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3


@pytest.mark.parametrize("humidity", [(-5.0, 50.0), (20.0, 120.0), (60.0, 40.0)])
def test_randomisation_refuses_impossible_humidity(humidity: tuple[float, float]) -> None:
    from sonar_env.tasks import Randomization

    with pytest.raises(ValueError, match="humidity_pct"):
        Randomization(humidity_pct=humidity)
