import numpy as np
import pytest

from sonar_env.acoustics import EchoSimulator, occlusion, strip_transmission
from sonar_env.acoustics.shadowing import leg_transmission
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

LAMBDA = 343.99 / 50e3


def test_strip_limits():
    assert strip_transmission(np.array([40.0]), np.array([41.0]))[0] == pytest.approx(1.0, abs=0.01)
    assert strip_transmission(np.array([-40.0]), np.array([-39.0]))[0] == pytest.approx(
        1.0, abs=0.01
    )
    assert strip_transmission(np.array([-30.0]), np.array([30.0]))[0] == pytest.approx(
        0.0, abs=0.02
    )
    # A knife edge on the line of sight passes half the amplitude (ITU-R P.526).
    assert strip_transmission(np.array([0.0]), np.array([1e6]))[0] == pytest.approx(0.5, abs=1e-3)


def test_soft_edge_no_step():
    start, end = np.array([[0.0, 0.0]]), np.array([[0.6, 0.0]])
    offsets = np.arange(-0.06, 0.06001, 0.00025)
    t = np.array(
        [
            leg_transmission(start, end, np.array([[0.55, h]]), np.array([0.0125]), LAMBDA)[0]
            for h in offsets
        ]
    )
    assert t[len(t) // 2] < 0.5  # behind the pole: a deep but partial shadow
    assert t[0] > 0.9 and t[-1] > 0.9  # well clear: (almost) no loss
    assert np.max(np.abs(np.diff(t))) < 0.04  # 0.25 mm moves never jump: no hard ray cut
    assert np.all((t >= 0) & (t <= 1))


def test_pole_behind_or_beside_the_path_does_not_shadow():
    start, end = np.array([[0.0, 0.0]]), np.array([[0.6, 0.0]])
    for c in ([[0.8, 0.0]], [[-0.1, 0.0]], [[0.3, 0.3]]):
        assert (
            leg_transmission(start, end, np.array(c, float), np.array([0.0125]), LAMBDA)[0] > 0.97
        )


def test_same_axis_pole_is_shadowed_and_labels_agree_with_echoes():
    scene = Scene([(0.625, 0.0), (0.60, 0.0)])  # far pole first, the near one 2.5 cm ahead
    occ = occlusion(scene, Pose())
    assert occ.shadowed.tolist() == [True, False]
    assert occ.path_gain.shape == (4, 4, 2)
    assert np.all(occ.path_gain[..., 1] > 0.97)
    assert occ.shadowed_paths[..., 0].mean() > 0.5
    sim = EchoSimulator(walls=False)
    _, amp_pair, _ = sim.paths(scene, Pose())
    _, amp_alone, _ = sim.paths(Scene([(0.625, 0.0)]), Pose())
    assert np.allclose(amp_pair.reshape(16, 2)[:, 0], amp_alone * occ.path_gain[..., 0].ravel())


def test_side_by_side_poles_are_not_shadowed():
    occ = occlusion(Scene([(0.6, 0.025), (0.6, -0.025)]), Pose())
    assert not occ.shadowed.any()


def test_orbit_lifts_the_shadow():
    scene = Scene([(0.625, 0.0), (0.60, 0.0)])
    orbit = Pose(0.6, -0.6, np.pi / 2)  # 90 degrees about the ROI centre, facing it
    assert not occlusion(scene, orbit).shadowed.any()
    sideways = Pose(0.0, 0.10, 0.0)  # a 10 cm sideways move is not enough (see paper.py)
    assert occlusion(scene, sideways).shadowed[0]


def test_empty_scene_occlusion():
    occ = occlusion(Scene(), Pose())
    assert occ.path_gain.shape == (4, 4, 0) and occ.shadowed.shape == (0,)


def test_wall_blocks_pole_behind_it():
    scene = Scene([(0.6, 0.0)], walls=[((0.4, -1.0), (0.4, 1.0))])
    assert occlusion(scene, Pose()).path_gain.max() == 0.0


def test_shadowed_labels_equal_occlusion_with_and_without_walls():
    from dataclasses import replace

    from sonar_env.acoustics import occlusion_simulator
    from sonar_env.scenarios import DIFFICULTIES, ScenarioGenerator

    sim = occlusion_simulator()
    rng = np.random.default_rng(0)
    for walls in (False, True):
        config = replace(DIFFICULTIES["hard"], walls=walls)
        gen = ScenarioGenerator(config, (0.0, 0.0, 1.0, 1.0), lambda s, p: np.ones(len(s), bool))
        for _ in range(150):
            sc = gen.sample(rng)
            pose = Pose(sc.start.x + rng.uniform(-0.2, 0.2), sc.start.y, rng.uniform(-1, 1))
            assert np.array_equal(sim.shadowed(sc.scene, pose), occlusion(sc.scene, pose).shadowed)
    assert sim.shadowed(Scene(), Pose()).shape == (0,)
