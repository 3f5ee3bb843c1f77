"""Inputs the library used to accept silently, or refuse late and unclearly (issue 15)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from recon import RoiGrid
from sonar_env import Acquisition, AcquisitionBackend, Pose, Scene, SimulatedBackend, SonarSensor
from sonar_env.acoustics import Medium, Rig
from sonar_env.envs import ENV_ID
from sonar_env.scenarios import check_scene
from sonar_env.sensing.calibration import model_sensing_matrix
from sonar_env.sensing.model import default_sensing_matrix, simulated_background

ROI = RoiGrid(18, 18, 0.0125, (0.60, 0.0))
GROUND_TRUTH_KEYS = {
    "n_obstacles",
    "resolved",
    "shadowed_at_start",
    "shadowed_resolved",
    "false_positives",
    "exact_map",
    "shadowed_start_mask",
    "resolved_mask",
}


class ReplayBackend(AcquisitionBackend):
    """Replays captures taken earlier, as a recording does: no scene, no ground truth."""

    def __init__(self, captures: list[Acquisition]) -> None:
        first = captures[0]
        self.n_tx, self.n_rx, self.n_samples = first.echoes.shape
        self.sample_rate = first.sample_rate
        self.captures, self.next = captures, 0

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        cap = self.captures[self.next % len(self.captures)]
        self.next += 1
        return dataclasses.replace(cap, pose=pose)


def _sensor(backend: AcquisitionBackend) -> SonarSensor:
    rig, medium = Rig.paper(), Medium()
    return SonarSensor(
        backend,
        default_sensing_matrix(ROI, rig, medium),
        background=simulated_background(rig, medium),
    )


@pytest.fixture(scope="module")
def captures() -> list[Acquisition]:
    sim = SimulatedBackend(Scene([(0.6, 0.0)]))
    rng = np.random.default_rng(3)
    return [sim.acquire(Pose(), rng) for _ in range(3)]


# ------------------------------------------------------------------ the sensor
def test_a_capture_at_another_sample_rate_is_refused(captures: list[Acquisition]) -> None:
    sensor = _sensor(ReplayBackend(captures))
    sensor.reconstruct(captures[0])  # H's own rate: fine
    wrong = dataclasses.replace(captures[0], sample_rate=250_000.0)
    with pytest.raises(ValueError, match=r"sampled at 250000 Hz but H at 200000 Hz: configure"):
        sensor.reconstruct(wrong)


@pytest.mark.parametrize("keep_capture", [True, False])
def test_a_backend_at_another_sample_rate_is_refused(
    captures: list[Acquisition], keep_capture: bool
) -> None:
    slow = [dataclasses.replace(c, sample_rate=100_000.0) for c in captures]
    sensor = _sensor(ReplayBackend(slow))
    with pytest.raises(ValueError, match="sampled at 100000 Hz but H at 200000 Hz"):
        sensor.read(Pose(), keep_capture=keep_capture)


def test_a_raw_array_is_refused_where_a_capture_is_expected(
    captures: list[Acquisition],
) -> None:
    sensor = _sensor(ReplayBackend(captures))
    with pytest.raises(TypeError, match=r"takes an Acquisition .* got ndarray: wrap raw echoes"):
        sensor.reconstruct(captures[0].echoes, Pose())  # type: ignore[arg-type]


# ------------------------------------------------------------------ building H
def test_an_roi_beyond_the_rig_s_range_is_refused_when_h_is_built() -> None:
    with pytest.raises(ValueError, match="too large for the rig") as err:
        model_sensing_matrix(RoiGrid(40, 10, 0.025, (0.8, 0.0)))
    message = str(err.value)
    assert len(message) < 400  # not a list of every silent column
    assert "hears to about 0.88 m" in message and "shrink the ROI" in message


def test_an_roi_behind_the_bar_is_refused_with_its_own_fix() -> None:
    with pytest.raises(ValueError, match=r"behind the bar.*center x > 0"):
        model_sensing_matrix(RoiGrid(3, 3, 0.025, (-0.3, 0.0)))


# ------------------------------------------------------------------ scenes
ARENA = (0.0, 0.0, 1.0, 1.0)


@pytest.mark.parametrize(
    ("cylinders", "match"),
    [
        ([(5.0, 5.0)], r"pole 0 at \(5, 5\) m is not inside the arena"),
        ([(0.005, 0.5)], "radius included"),  # centre inside, the pole across the edge
        ([(0.6, 0.5), (0.6, 0.5)], "poles 0 and 1 are at the same spot"),
        ([(0.6, 0.5), (0.62, 0.5)], r"poles 0 and 1 are overlapping .* 0\.50 cm inside"),
    ],
)
def test_bad_scenes_are_refused(cylinders: list[tuple[float, float]], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        check_scene(Scene(cylinders), ARENA)


def test_touching_and_separate_poles_pass() -> None:
    check_scene(Scene([(0.6, 0.5), (0.625, 0.5), (0.3, 0.2)]), ARENA)


def test_the_env_refuses_a_bad_scene_at_reset() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not inside the arena"):
        env.reset(options={"scene": Scene([(-0.2, 0.5)])})
    env.close()


# ------------------------------------------------------------------ info without ground truth
def test_info_has_no_ground_truth_keys_without_a_simulator(captures: list[Acquisition]) -> None:
    env = gym.make(ENV_ID, backend=ReplayBackend(captures), reward="infogain")
    _, info = env.reset(seed=0)
    assert set(info) == {"moves", "blocked", "pose"}
    _, _, _, _, info = env.step(8)
    assert not GROUND_TRUTH_KEYS & set(info)
    env.close()


def test_the_simulator_s_info_keeps_every_key() -> None:
    env = gym.make(ENV_ID)
    _, info = env.reset(seed=0)
    assert GROUND_TRUTH_KEYS | {"moves", "blocked", "pose"} == set(info)
    env.close()
