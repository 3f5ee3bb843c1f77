"""Specular-point directivity and receive-band noise (issue 15), and the legacy model."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar
from scipy.signal import welch

from sonar_env.acoustics import (
    EchoSimulator,
    PhysicsModel,
    Rig,
    kernels,
    piston_directivity,
    receive_band_filter,
    receive_band_noise,
)
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

LEGACY = PhysicsModel.legacy()
A = 0.0125  # the paper's pole radius
BAR = Rig.paper().position_array
KA = EchoSimulator().ka


def _reflect(u: np.ndarray, n: np.ndarray) -> np.ndarray:
    return u - 2.0 * np.dot(u, n) * n


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _point(c: np.ndarray, a: float, phi: float) -> np.ndarray:
    return c + a * np.array([math.cos(phi), math.sin(phi)])


def _specular_by_search(t: np.ndarray, r: np.ndarray, c: np.ndarray, a: float) -> np.ndarray:
    """The point on the circle where tx -> point -> rx is shortest (Fermat), found by scipy."""
    start = math.atan2(*(_unit(t - c) + _unit(r - c))[::-1])

    def length(phi: float) -> float:
        p = _point(c, a, phi)
        return float(np.linalg.norm(t - p) + np.linalg.norm(r - p))

    res = minimize_scalar(
        length, bounds=(start - 1.0, start + 1.0), method="bounded", options={"xatol": 1e-12}
    )
    return _point(c, a, res.x)


def _piston(ka: float, source: np.ndarray, target: np.ndarray) -> float:
    d = target - source
    return float(piston_directivity(ka, d[0] / np.linalg.norm(d)))


@pytest.mark.parametrize("seed", range(5))
def test_specular_point_obeys_the_reflection_law(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        c = np.array([rng.uniform(0.3, 0.9), rng.uniform(-0.2, 0.2)])
        t, r = BAR[rng.integers(4)], BAR[rng.integers(4)]
        n = np.array(kernels.specular_normal(*t, *r, *c, A))
        p = c + A * n
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-12)
        # Incoming along p - t, mirrored in the surface normal, leaves toward r.
        out = _reflect(_unit(p - t), n)
        assert np.allclose(out, _unit(r - p), atol=1e-8)
        # ... and it is the stationary (shortest) point, found independently.
        assert np.allclose(p, _specular_by_search(t, r, c, A), atol=1e-8)


def test_monostatic_specular_point_faces_the_transducer():
    c = np.array([0.6, 0.1])
    n = np.array(kernels.specular_normal(*BAR[0], *BAR[0], *c, A))
    assert np.allclose(n, _unit(BAR[0] - c), atol=1e-14)


def test_first_order_directivity_at_the_specular_point_against_scipy():
    cx, cy = np.array([0.55, 0.6, 0.7]), np.array([0.08, -0.02, -0.15])
    radii = np.full(3, A)
    got = kernels.specular_directivity(cx, cy, radii, BAR[:, 0].copy(), BAR[:, 1].copy(), KA)
    for k in range(3):
        c = np.array([cx[k], cy[k]])
        for i in range(4):
            for j in range(4):
                p = _specular_by_search(BAR[i], BAR[j], c, A)
                want = _piston(KA, BAR[i], p) * _piston(KA, BAR[j], p)
                assert got[i, j, k] == pytest.approx(want, rel=1e-6, abs=1e-9)


def test_second_order_directivity_against_an_independent_two_bounce_search():
    centres = np.array([[0.6, 0.06], [0.68, -0.02], [0.52, -0.08]])
    radii = np.full(3, A)
    got = kernels.second_order_directivity(
        centres[:, 0].copy(), centres[:, 1].copy(), radii, BAR[:, 0].copy(), BAR[:, 1].copy(), KA
    )
    checked = 0
    for k in range(3):
        for m in range(3):
            if k == m:
                continue
            ck, cm = centres[k], centres[m]
            for i in range(4):
                for j in range(4):
                    t, r = BAR[i], BAR[j]

                    def length(phi: np.ndarray, t=t, r=r, ck=ck, cm=cm) -> float:
                        pk, pm = _point(ck, A, phi[0]), _point(cm, A, phi[1])
                        return float(
                            np.linalg.norm(pk - t)
                            + np.linalg.norm(pm - pk)
                            + np.linalg.norm(r - pm)
                        )

                    x0 = [
                        math.atan2(*(_unit(t - ck) + _unit(cm - ck))[::-1]),
                        math.atan2(*(_unit(ck - cm) + _unit(r - cm))[::-1]),
                    ]
                    res = minimize(
                        length,
                        x0,
                        method="Nelder-Mead",
                        options={"xatol": 1e-11, "fatol": 1e-15, "maxiter": 4000},
                    )
                    pk, pm = _point(ck, A, res.x[0]), _point(cm, A, res.x[1])
                    # Only genuine reflections: both bounces turn the path by less than 160 deg.
                    nk, nm = _unit(pk - ck), _unit(pm - cm)
                    if np.dot(nk, _unit(t - pk)) < 0.2 or np.dot(nm, _unit(r - pm)) < 0.2:
                        continue
                    want = _piston(KA, t, pk) * _piston(KA, r, pm)
                    assert got[i, j, k, m] == pytest.approx(want, rel=1e-5, abs=1e-8)
                    checked += 1
    assert checked >= 40


def test_simulator_paths_scale_by_specular_over_centre_directivity():
    scene, pose = Scene([(0.62, 0.09)]), Pose()
    ch0, amp0, d0 = EchoSimulator(walls=False, physics=LEGACY).paths(scene, pose)
    ch1, amp1, d1 = EchoSimulator(walls=False).paths(scene, pose)
    assert np.array_equal(ch0, ch1) and np.array_equal(d0, d1)  # delays do not move
    c = np.array([0.62, 0.09])
    for i in range(4):
        for j in range(4):
            p = _specular_by_search(BAR[i], BAR[j], c, A)
            ratio = (_piston(KA, BAR[i], p) * _piston(KA, BAR[j], p)) / (
                _piston(KA, BAR[i], c) * _piston(KA, BAR[j], c)
            )
            assert amp1[i * 4 + j] / amp0[i * 4 + j] == pytest.approx(ratio, rel=1e-6)
    assert not np.allclose(amp0, amp1, rtol=1e-3)  # 9 cm off axis the change is visible


#: sha256 of int16 captures made before issue 15 (the untouched simulator), four scenes:
#: poles only, a same-axis cluster off-pose, walls, second order; noise-free, noisy, gated.
LEGACY_CAPTURES_SHA256 = "6828992c2687aeb4113eb3be96418c1802293fad98cdaa556d200ca9bef34a4f"


def test_legacy_model_reproduces_the_old_captures_exactly():
    room = (((1.2, -0.6), (1.2, 0.6)), ((-0.3, 0.35), (1.2, 0.35)))
    cases = [
        ({"walls": False}, Scene([(0.6, 0.0)]), Pose()),
        (
            {"walls": False},
            Scene([(0.55, 0.02), (0.6, 0.0), (0.625, 0.0), (0.65, 0.03)]),
            Pose(0.01, -0.02, 0.1),
        ),
        ({"walls": True}, Scene([(0.5, 0.1), (0.62, -0.05)], room), Pose(0.0, 0.05, -0.2)),
        (
            {"walls": True, "second_order": True},
            Scene([(0.55, 0.0), (0.6, 0.05), (0.65, -0.03)]),
            Pose(),
        ),
    ]
    flat = np.arange(16384)
    gate = flat[(flat % 1024 >= 600) & (flat % 1024 < 800)]
    h = hashlib.sha256()
    for cfg, scene, pose in cases:
        sim = EchoSimulator(physics=LEGACY, **cfg)
        for seed in (None, 11):
            rng = None if seed is None else np.random.default_rng(seed)
            h.update(sim.acquire(scene, pose, rng).astype(np.int16).tobytes())
        gated = sim.acquire_batch(
            [scene, scene], [pose, pose], [np.random.default_rng(3), None], gate
        )
        h.update(gated.astype(np.int16).tobytes())
    assert h.hexdigest() == LEGACY_CAPTURES_SHA256


def _sampled_resonance_psd(rig: Rig, f: np.ndarray) -> np.ndarray:
    """One-sided PSD of unit-variance noise: continuous white noise through the receive
    resonance h(t) = exp(-t/tau) sin(w_d t), sampled at fs (aliases summed), from H(s)."""
    fs, tau = rig.sample_rate, rig.ring_time
    wd = 2 * math.pi * rig.center_frequency_hz * math.sqrt(1 - 1 / (4 * rig.quality_factor**2))

    def power(freq: np.ndarray) -> np.ndarray:
        s = 2j * math.pi * freq
        return np.abs(wd / ((s + 1 / tau) ** 2 + wd**2)) ** 2

    psd = sum(power(f - k * fs) for k in range(-400, 401))
    grid = np.linspace(0, fs / 2, 4001)
    total = np.trapezoid(sum(power(grid - k * fs) for k in range(-400, 401)), grid)
    return psd / total  # integrates to 1 over 0..fs/2


@pytest.mark.parametrize("q", [3.0, 5.0])
def test_band_noise_has_the_rms_and_the_receive_band_spectrum(q):
    rig = Rig.paper(quality_factor=q)
    x = receive_band_noise(np.random.default_rng(7), rig, 256).astype(np.float64)
    assert x.std() == pytest.approx(rig.noise_lsb, rel=0.02)
    # Stationary from the first sample (the recursion is warmed up before it).
    assert x[:, :8].std() == pytest.approx(rig.noise_lsb, rel=0.08)
    f, p = welch(x, fs=rig.sample_rate, nperseg=256, axis=-1)
    p = p.mean(axis=0) / rig.noise_lsb**2
    want = _sampled_resonance_psd(rig, f)
    band = (f > 20e3) & (f < 80e3)
    assert np.allclose(p[band], want[band], rtol=0.12)
    peak = f[np.argmax(p)]
    assert abs(peak - rig.center_frequency_hz) <= 2e3
    # White noise of the same rms is flat: the shape is not an artefact of the estimate.
    rng = np.random.default_rng(7)
    w = rng.standard_normal(x.shape) * rig.noise_lsb
    pw = welch(w, fs=rig.sample_rate, nperseg=256, axis=-1)[1].mean(axis=0) / rig.noise_lsb**2
    assert not np.allclose(pw[band], want[band], rtol=0.5)


def test_band_noise_filter_is_the_minimum_phase_unit_variance_recursion():
    b0, b1, a1, a2 = receive_band_filter(Rig.paper())
    assert abs(b1 / b0) < 1  # minimum phase
    roots = np.roots([1.0, -a1, -a2])
    assert np.allclose(np.abs(roots), math.exp(-1 / (Rig.paper().ring_time * 200e3)))


@pytest.mark.parametrize(
    "physics", [PhysicsModel(), PhysicsModel(noise="band"), PhysicsModel("centre", "band"), LEGACY]
)
@pytest.mark.parametrize("second_order", [False, True])
def test_gated_and_batched_captures_are_the_whole_capture(physics, second_order):
    sim = EchoSimulator(second_order=second_order, physics=physics)
    scenes = [Scene([(0.55, 0.02), (0.6, 0.0), (0.625, 0.0)]), Scene([(0.7, -0.1)]), Scene()]
    poses = [Pose(), Pose(0.02, 0.0, 0.1), Pose()]
    whole = [
        sim.acquire(s, p, np.random.default_rng(20 + b))
        for b, (s, p) in enumerate(zip(scenes, poses, strict=True))
    ]
    rng = np.random.default_rng(0)
    samples = np.unique(
        np.concatenate([rng.choice(16384, 900, replace=False), np.arange(1000, 1100)])
    )
    batch = sim.acquire_batch(
        scenes, poses, [np.random.default_rng(20 + b) for b in range(3)], samples
    )
    for b in range(3):
        assert np.array_equal(batch[b], whole[b].reshape(-1)[samples])


def test_band_and_white_noise_differ_but_share_the_key_draw():
    scene = Scene([(0.6, 0.0)])
    rngs = [np.random.default_rng(5), np.random.default_rng(5)]
    band = EchoSimulator(physics=PhysicsModel("centre", "band")).acquire(scene, Pose(), rngs[0])
    white = EchoSimulator(physics=LEGACY).acquire(scene, Pose(), rngs[1])
    assert not np.array_equal(band, white)
    assert rngs[0].bit_generator.state == rngs[1].bit_generator.state  # one draw each


def test_shadow_labels_do_not_depend_on_the_physics():
    scene = Scene([(0.6, 0.0), (0.625, 0.0), (0.55, 0.04)])
    a = EchoSimulator(physics=LEGACY).occlusion(scene, Pose())
    b = EchoSimulator().occlusion(scene, Pose())
    assert np.array_equal(a.path_gain, b.path_gain) and np.array_equal(a.shadowed, b.shadowed)


def test_physics_model_options_and_names():
    assert PhysicsModel() == PhysicsModel("specular", "white")
    assert PhysicsModel.named("band") == PhysicsModel("specular", "band")
    assert PhysicsModel().name == "current" and LEGACY.name == "legacy"
    assert PhysicsModel.named("legacy") == LEGACY
    assert PhysicsModel("centre", "band").name == "directivity=centre,noise=band"
    with pytest.raises(ValueError, match="directivity"):
        PhysicsModel("centroid", "band")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="noise"):
        PhysicsModel("centre", "pink")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="legacy"):
        PhysicsModel.named("new")
    with pytest.raises(ValueError, match="PhysicsModel"):
        EchoSimulator(physics="legacy")  # type: ignore[arg-type]


def test_published_callers_keep_the_legacy_model():
    from sonar_env import SonarMappingEnv
    from sonar_env.experiments.paper import PaperSetup

    env = SonarMappingEnv()  # what SonarMapping-v0 builds
    assert env.backend.simulator.physics == LEGACY  # type: ignore[attr-defined]
    env.close()
    assert PaperSetup().physics == LEGACY
    assert EchoSimulator().physics == PhysicsModel()
