import numpy as np
import pytest

from recon import RoiGrid
from sonar_env.acoustics import Medium, Rig
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.geometry import Pose
from sonar_env.scene import Cylinder, Scene
from sonar_env.sensing.calibration import (
    calibrate,
    measure_background,
    model_sensing_matrix,
    model_sensing_matrix_for_points,
)

GRID = RoiGrid(3, 3, 0.025, (0.6, 0.0))


def placer(backend, pose=None):
    pose = pose or Pose()

    def place(cell, xy):
        if xy is None:
            backend.scene = Scene()
        else:
            wx, wy = pose.to_world(xy)
            backend.scene = Scene([Cylinder(float(wx), float(wy))])

    return place


def test_model_sensing_matrix_shape_and_provenance():
    H = model_sensing_matrix(GRID)
    assert H.shape == (4 * 4 * 1024, 9)
    assert H.provenance == "model" and H.representation == "raw"
    assert H.temperature_c == 20.0
    assert np.all(np.linalg.norm(H.H, axis=0) > 0)
    # Nearer cells echo louder (Fig. 4 of the paper).
    norms = np.linalg.norm(H.H, axis=0).reshape(3, 3)
    assert np.all(np.diff(norms, axis=0) < 0)
    pts = model_sensing_matrix_for_points(GRID.centers)
    assert np.allclose(pts, H.H)


def test_calibration_recovers_model_h():
    backend = SimulatedBackend(rig=Rig.paper(noise_lsb=0.5), walls=False)
    H = calibrate(
        backend, GRID, placer(backend), repeats=4, rng=np.random.default_rng(0), progress=False
    )
    M = model_sensing_matrix(GRID, rig=backend.rig)
    assert H.provenance == "simulated-calibration"
    for j in range(GRID.n_cells):
        corr = np.corrcoef(H.H[:, j], M.H[:, j])[0, 1]
        assert corr > 0.99
    assert backend.scene.cylinders == ()  # the routine leaves the scene empty


def test_calibration_at_another_pose_and_background():
    pose = Pose(1.0, 0.5, 0.3)
    backend = SimulatedBackend(rig=Rig.paper(), walls=False)
    bg = measure_background(backend, placer(backend, pose), repeats=2, rng=None, pose=pose)
    assert bg.shape == (4, 4, 1024)
    assert np.abs(bg).max() > 1000  # crosstalk and feedthrough are there to subtract
    H = calibrate(
        backend, GRID, placer(backend, pose), repeats=1, progress=False, pose=pose, background=bg
    )
    M = model_sensing_matrix(GRID)
    assert np.allclose(H.H, M.H, atol=1.0)  # noise-free: only the ADC's rounding differs


def test_hardware_provenance():
    class Board(SimulatedBackend):
        nondeterministic = True

    b = Board(walls=False)
    H = calibrate(b, RoiGrid(1, 2, 0.025, (0.6, 0.0)), placer(b), repeats=1, progress=False)
    assert H.provenance == "measured"


def test_bad_repeats():
    b = SimulatedBackend()
    with pytest.raises(ValueError):
        calibrate(b, GRID, placer(b), repeats=0, progress=False)


def test_simulated_backend_acquisition():
    b = SimulatedBackend(Scene([(0.6, 0.0)]), medium=Medium(25.0))
    a = b.acquire(Pose(), np.random.default_rng(1))
    assert a.echoes.shape == (b.n_tx, b.n_rx, b.n_samples)
    assert a.sample_rate == 200e3 and a.temperature_c == 25.0 and a.pose == Pose()
    assert not b.nondeterministic
    b.scene = Scene()
    assert not np.array_equal(b.acquire(Pose()).echoes, a.echoes)
