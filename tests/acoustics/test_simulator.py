import math

import numpy as np
import pytest
from scipy.signal import hilbert

from sonar_env.acoustics import (
    EchoSimulator,
    Medium,
    Rig,
    echoes,
    piston_directivity,
    two_way_pulse,
)
from sonar_env.geometry import Pose
from sonar_env.scene import Cylinder, Scene, Wall

A = 0.0125  # the paper's pole radius


def mono_rig(**kw):
    """One transducer at the bar centre, unit gains, no crosstalk: for hand computation."""
    base = {
        "positions": ((0.0, 0.0),),
        "crosstalk_level": 0.0,
        "feedthrough_level": 0.0,
        "noise_lsb": 0.0,
    }
    base.update(kw)
    return Rig(**base)


def envelope(x):
    return np.abs(hilbert(x))


def echo_peak(sim, x, y):
    e = sim.expected(Scene([(x, y)]), Pose())[0, 0]
    return envelope(e).max(), e


def test_paper_rig_preset():
    r = Rig.paper()
    assert r.n_tx == r.n_rx == 4
    assert np.allclose(np.diff(r.position_array[:, 1]), 0.05)
    assert r.position_array[:, 1].mean() == pytest.approx(0.0)
    assert (r.sample_rate, r.n_samples, r.burst_cycles, r.adc_bits) == (200e3, 1024, 16, 14)
    assert r.height == pytest.approx(0.20)


def onset_and_peak(e):
    env = envelope(e)
    return np.flatnonzero(np.abs(e) > 1e-3 * np.abs(e).max())[0], np.argmax(env)


def test_echo_arrives_at_two_way_time_of_flight():
    rig = mono_rig()
    sim = EchoSimulator(rig, walls=False)
    fine = two_way_pulse(rig, 1 / 200e3 / 32)
    pulse_peak = np.argmax(np.abs(hilbert(fine))) / 32  # envelope peak after onset, samples
    for d in (0.4, 0.6, 0.8):
        _, e = echo_peak(sim, d, 0.0)
        onset, peak = onset_and_peak(e)
        expected = 2 * (d - A) / sim.c * 200e3
        assert expected <= onset <= expected + 2.5  # the resonators' rise is slow at first
        assert abs(peak - (expected + pulse_peak)) <= 1.0


def test_amplitude_follows_cylinder_echo_law():
    rig = mono_rig()
    sim = EchoSimulator(rig, walls=False)
    att = sim.attenuation
    for d in (0.3, 0.5, 0.75):  # 1024 samples reach 0.88 m
        peak, _ = echo_peak(sim, d, 0.0)
        r = d - A
        law = rig.source_counts / (2 * r) * math.sqrt(A / (r + A)) * math.exp(-att * 2 * r)
        assert peak == pytest.approx(law, rel=0.02)


def test_absorption_in_the_echo():
    rig = mono_rig()
    warm = EchoSimulator(rig, Medium(25, 50), walls=False)
    cold = EchoSimulator(rig, Medium(10, 50), walls=False)
    ratio_db = 20 * np.log10(echo_peak(cold, 0.8, 0)[0] / echo_peak(warm, 0.8, 0)[0])
    assert ratio_db == pytest.approx((1.86 - 1.02) * 2 * (0.8 - A), abs=0.1)


def test_directivity_first_null_and_width():
    ka = 2 * math.pi * 50e3 / 343.99 * 0.019
    assert ka == pytest.approx(17.35, abs=0.05)
    assert piston_directivity(ka, math.cos(math.radians(12.75))) == pytest.approx(0.0, abs=0.01)
    half = math.radians(14.6 / 2)
    assert 20 * math.log10(piston_directivity(ka, math.cos(half))) == pytest.approx(-6.0, abs=0.3)
    assert piston_directivity(ka, -0.5) == 0.0


def test_echo_falls_off_axis_as_directivity_squared():
    sim = EchoSimulator(mono_rig(), walls=False)
    on, _ = echo_peak(sim, 0.6, 0.0)
    for deg in (4.0, 8.0, 12.75):
        th = math.radians(deg)
        off, _ = echo_peak(sim, 0.6 * math.cos(th), 0.6 * math.sin(th))
        assert off / on == pytest.approx(piston_directivity(sim.ka, math.cos(th)) ** 2, abs=0.01)


def test_wall_echo_image_source():
    rig = mono_rig(n_samples=2048)  # 1 m and back needs more than 1024 samples
    sim = EchoSimulator(rig, walls=True)
    e = sim.expected(Scene(walls=[((1.0, -1.0), (1.0, 1.0))]), Pose())[0, 0]
    onset, _ = onset_and_peak(e)
    assert 2.0 / sim.c * 200e3 <= onset <= 2.0 / sim.c * 200e3 + 2.5
    law = rig.source_counts / 2.0 * math.exp(-sim.attenuation * 2.0)
    assert envelope(e).max() == pytest.approx(law, rel=0.02)
    # The BRIEF's law gives sqrt((r + a) / a) = 19.1 dB between a wall and a 2.5 cm pole at
    # 1 m with a = the radius; its "~16 dB" is the same law with a = the diameter.
    pole, _ = echo_peak(EchoSimulator(rig, walls=False), 1.0 + A, 0.0)
    assert 20 * math.log10(envelope(e).max() / pole) == pytest.approx(19.1, abs=0.3)
    assert not np.any(
        EchoSimulator(rig, walls=False).expected(Scene(walls=[((1, -1), (1, 1))]), Pose())
    )


def test_pose_moves_the_bar():
    scene = Scene([(1.6, 2.0)])
    a = echoes(scene, Pose(1.0, 2.0, 0.0))
    b = echoes(Scene([(0.6, 0.0)]), Pose())
    assert np.array_equal(a, b)
    c = echoes(Scene([(1.0, 2.6)]), Pose(1.0, 2.0, math.pi / 2))
    assert np.allclose(c, b, atol=1.0)


def test_rng_none_is_noise_free_and_deterministic():
    scene = Scene([(0.6, 0.01), (0.55, -0.03)])
    a = echoes(scene, Pose())
    b = echoes(scene, Pose())
    assert np.array_equal(a, b)
    sim = EchoSimulator()
    assert np.array_equal(
        sim.acquire(Scene(), Pose()), np.clip(np.rint(sim.background), -8192, 8191)
    )


def test_seeded_noise_is_deterministic_and_sized():
    scene = Scene([(0.6, 0.0)])
    a = echoes(scene, Pose(), np.random.default_rng(3))
    b = echoes(scene, Pose(), np.random.default_rng(3))
    c = echoes(scene, Pose(), np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    quiet = echoes(scene, Pose())
    late = slice(950, 1024)  # after every echo: noise only
    assert np.std((a - quiet)[..., late]) == pytest.approx(Rig.paper().noise_lsb, rel=0.1)


def test_quantised_signed_counts_within_adc_range():
    x = echoes(Scene([(0.3, 0.0)]), Pose(), np.random.default_rng(0))
    assert x.dtype == np.float64 and x.shape == (4, 4, 1024)
    assert np.array_equal(x, np.rint(x))
    assert x.min() >= -8192 and x.max() <= 8191
    # The firing transducer's own channel clips on the drive feedthrough, as on a board.
    assert x[0, 0].max() == 8191


def test_crosstalk_arrives_at_spacing_over_c():
    sim = EchoSimulator()
    bg = sim.background
    for j, d in ((1, 0.05), (2, 0.10), (3, 0.15)):
        onset, _ = onset_and_peak(bg[0, j])
        assert d / sim.c * 200e3 <= onset <= d / sim.c * 200e3 + 2.5
    assert np.abs(bg[0, 1]).max() > np.abs(bg[0, 3]).max()


def test_gain_spread_is_fixed_per_rig():
    rig = Rig.paper()
    sim = EchoSimulator(rig, walls=False)
    e = sim.expected(Scene([(0.6, 0.0)]), Pose())
    peaks = np.abs(hilbert(e, axis=-1)).max(axis=-1)
    # Channels (1,2) and (2,1) see the same geometry: they differ by the gains alone.
    g = rig.channel_gains
    assert peaks[1, 2] / peaks[2, 1] == pytest.approx(g[1, 2] / g[2, 1], rel=1e-3)


def test_second_order_adds_paths():
    scene = Scene([(0.6, 0.03), (0.6, -0.03)])
    one = EchoSimulator(second_order=False).expected(scene, Pose())
    two = EchoSimulator(second_order=True).expected(scene, Pose())
    extra = two - one
    assert np.abs(extra).max() > 0
    assert np.abs(extra).max() < 0.5 * np.abs(one).max()


def test_echo_past_record_is_dropped():
    x = EchoSimulator(mono_rig(), walls=False).expected(Scene([(3.0, 0.0)]), Pose())
    assert not np.any(x)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_samples": 0},
        {"positions": ((0, 0), (0, 0))},
        {"positions": ((0, 0, 0),)},
        {"quality_factor": 0.1},
        {"sample_rate": 80e3},
        {"adc_bits": 40},
        {"noise_lsb": -1},
        {"tx_gain_db": (0.0, 1.0)},
        {"burst_cycles": 0},
    ],
)
def test_bad_rig_raises(kwargs):
    with pytest.raises(ValueError):
        Rig(**kwargs)


def test_bad_oversample_raises():
    with pytest.raises(ValueError):
        EchoSimulator(oversample=0)


def test_one_call_capture_equals_paths_then_synthesis():
    # A wall-free first-order scene takes the one-kernel route; the same echoes through
    # paths() and the general synthesis must agree (the walls and second-order route).
    from sonar_env.acoustics import kernels

    sim = EchoSimulator()
    scene = Scene([(0.55, 0.02), (0.60, 0.0), (0.625, 0.0), (0.65, 0.03), (0.58, -0.04)])
    for pose in (Pose(), Pose(0.03, -0.02, 0.2), Pose(0.1, 0.1, -0.4)):
        ch, amp, delay = sim.paths(scene, pose)
        out = np.zeros((16, sim.rig.n_samples))
        kernels.synthesize(out, ch, amp, delay, sim.table, sim._rate, sim.oversample)
        assert np.array_equal(sim.expected(scene, pose).reshape(16, -1), out)


def test_pole_in_front_of_a_wall_shadows_its_echo():
    rig = mono_rig()
    sim = EchoSimulator(rig, walls=True)
    wall = [((0.8, -1.0), (0.8, 1.0))]
    _, clear, _ = sim.paths(Scene(walls=wall), Pose())
    _, amp, _ = sim.paths(Scene([(0.4, 0.0)], walls=wall), Pose())
    assert amp[-1] < 0.5 * clear[-1]  # the wall path is last; the pole halves it or more


def test_gaussian_noise_statistics():
    from sonar_env.acoustics import gaussian_noise

    n = gaussian_noise(np.random.default_rng(0), (200_000,), 3.0)
    assert n.dtype == np.float32
    assert abs(float(n.mean())) < 0.03
    assert float(n.std()) == pytest.approx(3.0, rel=0.01)
    a = gaussian_noise(np.random.default_rng(5), (4, 4, 1024), 1.0)
    b = gaussian_noise(np.random.default_rng(5), (4, 4, 1024), 1.0)
    assert np.array_equal(a, b)


def test_gaussian_noise_is_gaussian_to_the_tails():
    from scipy.special import ndtr

    from sonar_env.acoustics import gaussian_noise

    n = gaussian_noise(np.random.default_rng(1), (4_000_000,), 1.0).astype(np.float64)
    for z, step in ((1.0, 1 / 4096), (2.0, 1 / 4096), (3.0, 1 / 4096), (4.0, 2.0**-24)):
        expected = 2 * ndtr(-z)
        # The table's CDF moves in steps of one bin (1/4096 in the centre, 2^-24 in the
        # refined outer bins): up to half a step off per side, plus 5 binomial errors.
        se = (expected * (1 - expected) / n.size) ** 0.5
        assert abs(float((np.abs(n) > z).mean()) - expected) < step + 5 * se
    # The extreme bins are refined by a second draw: values beyond 4.3 sigma, where a
    # single 65,536-bin table would have stopped, still occur.
    assert float(np.abs(n).max()) > 4.5


def test_a_capture_takes_one_draw_of_its_generator():
    from sonar_env.acoustics.simulator import noise_key

    sim = EchoSimulator()
    scene = Scene([(0.55, 0.02), (0.62, -0.03)])
    rng = np.random.default_rng(7)
    shadow = np.random.default_rng(7)
    gated = np.arange(300, 700, dtype=np.int64)
    sim.acquire(scene, Pose(), rng)
    noise_key(shadow)
    assert rng.bit_generator.state == shadow.bit_generator.state
    sim.acquire_batch([scene], [Pose()], [rng], gated)
    noise_key(shadow)
    assert rng.bit_generator.state == shadow.bit_generator.state


def test_noise_at_a_sample_does_not_depend_on_the_samples_produced():
    sim = EchoSimulator()
    scene = Scene([(0.55, 0.02)])
    full = sim.acquire(scene, Pose(), np.random.default_rng(3)).reshape(-1)
    some = np.array([5, 17, 4000, 4001, 9000, 16383], dtype=np.int64)
    part = sim.acquire_batch([scene], [Pose()], [np.random.default_rng(3)], some)[0]
    assert np.array_equal(part, full[some])


def test_noise_words_are_splitmix64_and_lanes_index_the_table():
    from sonar_env.acoustics import kernels
    from sonar_env.acoustics.simulator import _normal_table

    # SplitMix64's published first outputs for seed 1234567.
    expected = [6457827717110365317, 3203168211198807973, 9817491932198370423]
    assert [int(kernels.noise_word(np.uint64(1234567), g)) for g in range(3)] == expected

    mask = (1 << 64) - 1

    def word(key, g):  # SplitMix64, output g, in Python integers
        z = (key + (g + 1) * 0x9E3779B97F4A7C15) & mask
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        return z ^ (z >> 31)

    table = _normal_table()
    for key in (0, 1, 2**63, mask, 0x5DEECE66D):
        got = kernels.unit_noise_array(table, np.uint64(key), 4003)
        ref = []
        for k in range(4003):
            b = (word(key, k >> 2) >> (16 * (k & 3) + 4)) & 4095
            if 0 < b < 4095:
                ref.append(table[0, b])
            else:  # an extreme bin: its sub-bin comes from the salted word
                sub = (word(key ^ 0xD1B54A32D192ED03, k >> 2) >> (16 * (k & 3) + 4)) & 4095
                ref.append(table[1, sub] if b == 0 else -table[1, sub])
        assert np.array_equal(got, np.array(ref, dtype=np.float32))


def test_the_cached_pulse_table_is_the_computed_one_for_every_rig_of_that_shape():
    from sonar_env.acoustics.pulse import cached_pulse_table, pulse_table

    rig = Rig.paper()
    # A randomised episode's rig: other gains and noise, the same pulse.
    drawn = Rig.paper(tx_gain_db=(0.5,) * rig.n_transducers, noise_lsb=4.0)
    first = cached_pulse_table(rig)
    again = cached_pulse_table(drawn)
    assert np.array_equal(first, pulse_table(rig))
    assert np.array_equal(again, pulse_table(drawn))
    assert again is not first and again.flags.writeable  # each simulator owns its copy
    other = Rig.paper(quality_factor=4.0)
    assert np.array_equal(cached_pulse_table(other), pulse_table(other))
    assert not np.array_equal(cached_pulse_table(other), first)


def test_captures_mixed_across_simulators_equal_each_simulators_own():
    from dataclasses import replace

    base = EchoSimulator()
    rng = np.random.default_rng(0)
    sims, scenes, poses, keys = [], [], [], []
    for b in range(6):
        rig = replace(
            Rig.paper(),
            tx_gain_db=tuple(rng.uniform(-1, 1, 4).tolist()),
            noise_lsb=float(rng.uniform(2, 4)),
        )
        # Two captures share a simulator; one has walls (its own simulator's path).
        sim = sims[-1] if b == 3 else EchoSimulator(rig, Medium(temperature_c=15 + b))
        sims.append(sim)
        walls = (Wall((0.4, -0.3), (0.4, 0.3)),) if b == 5 else ()
        scenes.append(Scene((Cylinder(0.5 + 0.05 * b, 0.02 * b, A),), walls=walls))
        poses.append(Pose(0.0, 0.01 * b, 0.02 * b))
        keys.append(int(rng.integers(1, 2**62)))
    gate = np.arange(0, 4 * 4 * Rig.paper().n_samples, 3)
    gate.setflags(write=False)
    mixed = base.acquire_each(sims, scenes, poses, keys, gate)
    for b in range(6):
        own = sims[b].acquire_batch([scenes[b]], [poses[b]], [keys[b]], gate)[0]
        assert np.array_equal(mixed[b], own), b
    # A second call reuses the pool's rows and gives the same captures.
    assert np.array_equal(base.acquire_each(sims, scenes, poses, keys, gate), mixed)
