"""The low-level API for someone else's sim loop: acquire, reconstruct, fuse; no Gymnasium."""

from __future__ import annotations

import dataclasses
import runpy
from pathlib import Path

import numpy as np
import pytest

from recon import RoiGrid
from sonar_env import OccupancyMap, Pose, Scene, SimulatedBackend, SonarSensor, WorldGrid
from sonar_env.acoustics import Medium, Rig
from sonar_env.perception.mapping import FusionConfig, score_map
from sonar_env.sensing.model import default_sensing_matrix, simulated_background

ROI = RoiGrid(18, 18, 0.0125, (0.60, 0.0))


def _sensor(scene):
    rig, medium = Rig.paper(), Medium()
    return SonarSensor(
        SimulatedBackend(scene, rig, medium),
        default_sensing_matrix(ROI, rig, medium),
        background=simulated_background(rig, medium),
    )


def test_single_pole_is_found_where_it_is_for_any_heading():
    for heading in (0.0, 0.7, -2.0):
        pose = Pose(0.5, 0.5, heading)
        pole = pose.to_world([0.61, 0.03])
        sensor = _sensor(Scene([tuple(pole)]))
        reading = sensor.read(pose, np.random.default_rng(1))
        world = OccupancyMap(WorldGrid(2.0, 2.0, 0.025, origin=(-0.5, -0.5)), ROI)
        world.fuse(pose, reading.detected)
        s = score_map(world.occupied_points(), np.array([pole]), 0.0375)
        assert s.resolved.all() and s.false_positive_cells == 0


def test_shadow_region_stays_unknown_and_free_space_goes_down():
    pose = Pose(0.05, 0.5, 0.0)
    sensor = _sensor(Scene([(0.65, 0.5)]))
    world = OccupancyMap(WorldGrid(), ROI)
    world.fuse(pose, sensor.read(pose).detected)
    behind = world.cells_of(np.array([[0.72, 0.5]]))
    beside = world.cells_of(np.array([[0.65, 0.58]]))
    assert world.log_odds.reshape(-1)[behind] == 0.0  # hidden: nothing learnt
    assert world.log_odds.reshape(-1)[beside] < 0.0  # seen empty
    assert world.views.reshape(-1)[behind] == 0


def test_reconstruct_rejects_a_capture_without_pose():
    sensor = _sensor(Scene([(0.6, 0.0)]))
    cap = sensor.acquire(Pose())
    object.__setattr__(cap, "pose", None)
    with pytest.raises(ValueError, match="pose"):
        sensor.reconstruct(cap)


def test_bad_fusion_config_and_detections():
    with pytest.raises(ValueError, match="miss"):
        FusionConfig(miss=0.3)
    with pytest.raises(ValueError, match="one entry per ROI cell"):
        OccupancyMap(WorldGrid(), ROI).fuse(Pose(), np.zeros(3, bool))


def test_example_script_runs(capsys):
    runpy.run_path(
        str(Path(__file__).parents[2] / "examples" / "own_sim_loop.py"), run_name="__main__"
    )
    assert "resolved [True, True]" in capsys.readouterr().out


class _HalfGain(SimulatedBackend):
    """A fault model overriding ``acquire``: ``acquire_samples`` must go through it."""

    def acquire(self, pose, rng=None):  # type: ignore[no-untyped-def]
        capture = super().acquire(pose, rng)
        return dataclasses.replace(capture, echoes=np.round(capture.echoes * 0.5))


@pytest.mark.parametrize("backend_type", [SimulatedBackend, _HalfGain])
def test_acquire_samples_is_the_capture_at_those_samples(backend_type):
    scene = Scene([(0.6, 0.0), (0.65, 0.02), (0.55, -0.05)])
    backend = backend_type(scene)
    pose = Pose(0.02, -0.01, 0.05)
    samples = np.sort(np.random.default_rng(0).choice(16384, 5000, replace=False))
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    whole = backend.acquire(pose, a).echoes.reshape(-1)
    part = backend.acquire_samples(pose, samples, b)
    assert np.array_equal(part, whole[samples])
    assert a.bit_generator.state == b.bit_generator.state  # the same draws either way
    assert np.array_equal(
        backend.acquire_samples(pose, samples), backend.acquire(pose).echoes.reshape(-1)[samples]
    )


def test_reading_only_the_gate_gives_the_same_reconstruction():
    sensor = _sensor(Scene([(0.6, 0.0), (0.66, 0.03), (0.57, -0.04)]))
    assert sensor.samples is not None and 0 < sensor.samples.size < 16384
    for pose in (Pose(), Pose(0.02, -0.01, 0.1)):
        whole = sensor.read(pose, np.random.default_rng(5))
        gated = sensor.read(pose, np.random.default_rng(5), keep_capture=False)
        assert gated.acquisition is None and whole.acquisition is not None
        assert np.array_equal(gated.image, whole.image)
        assert np.array_equal(gated.detected, whole.detected)
        assert np.array_equal(gated.reconstruction.coef, whole.reconstruction.coef)


def test_sensors_of_one_sensing_matrix_share_their_solver_and_read_alike():
    scene = Scene([(0.6, 0.03)])
    a, b = _sensor(scene), _sensor(scene)
    assert a.solve is b.solve  # built once: its Gram matrix is the costly part
    assert np.array_equal(a.gate, b.gate)
    ra = a.read(Pose(), np.random.default_rng(4))
    rb = b.read(Pose(), np.random.default_rng(4))
    assert np.array_equal(ra.detected, rb.detected)
    other = SonarSensor(a.backend, a.sensing_matrix, "omp", {"max_atoms": 3})
    assert other.solve is not a.solve
