"""SensingMatrix: validation, analytic and baseband models, transform, file format."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from scipy.signal import hilbert

import recon
from recon.bench import CARRIER, N_SAMPLES, SAMPLE_RATE, sparse_signals, synthetic_raw_h


def _small(rng, representation_kwargs=None, **kw):
    grid = recon.RoiGrid(2, 3)
    H = rng.standard_normal((2 * 2 * 64, 6))
    return recon.SensingMatrix(
        H, grid, n_tx=2, n_rx=2, n_samples=64, sample_rate=200e3, carrier_hz=50e3, **kw
    )


@pytest.fixture(scope="module")
def paper_h():
    return synthetic_raw_h(recon.RoiGrid.paper())


def test_analytic_signal_is_per_channel():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((3, 4 * 100))
    a = recon.analytic_signal(x, 100)
    ref = hilbert(x.reshape(3, 4, 100), axis=-1).reshape(3, 400)
    np.testing.assert_allclose(a, ref, atol=1e-12)
    np.testing.assert_allclose(a.real, x, atol=1e-12)
    # A channel's Hilbert transform does not leak into the next channel.
    one = np.zeros(400)
    one[100:200] = rng.standard_normal(100)
    b = recon.analytic_signal(one, 100)
    assert np.abs(b[:100]).max() == 0 and np.abs(b[200:]).max() < 1e-14
    # The solvers' (m, B) layout via axis=0 gives the same numbers.
    np.testing.assert_allclose(recon.analytic_signal(x.T, 100, axis=0), a.T, atol=1e-12)


def test_analytic_signal_rejects_bad_layout():
    with pytest.raises(ValueError, match="n_samples"):
        recon.analytic_signal(np.zeros(150), 100)


def test_to_baseband_tone_and_layouts():
    t = np.arange(N_SAMPLES) / SAMPLE_RATE
    env = np.exp(-(((t - 2e-3) / 3e-4) ** 2))
    x = np.concatenate([np.cos(2 * np.pi * CARRIER * t + 0.3) * env, np.zeros(N_SAMPLES)])
    y = recon.to_baseband(x, N_SAMPLES, SAMPLE_RATE, CARRIER, 8)
    assert y.shape == (2 * N_SAMPLES // 8,)
    peak = int(np.argmax(np.abs(y)))
    assert abs(y[peak]) == pytest.approx(1.0, abs=0.01)  # the analytic signal's amplitude
    assert np.angle(y[peak]) == pytest.approx(0.3, abs=0.01)
    assert np.abs(y[N_SAMPLES // 8 :]).max() == 0  # the silent second channel stays silent
    X = np.stack([x, 2 * x, -x])
    Y = recon.to_baseband(X, N_SAMPLES, SAMPLE_RATE, CARRIER, 8)
    np.testing.assert_allclose(Y[1], 2 * y)
    np.testing.assert_allclose(
        recon.to_baseband(X.T, N_SAMPLES, SAMPLE_RATE, CARRIER, 8, axis=0), Y.T
    )
    # A carrier without a whole number of periods per block takes the phase-ramp path.
    z = recon.to_baseband(x, N_SAMPLES, SAMPLE_RATE, 49e3, 8)
    assert abs(z).max() == pytest.approx(0.99, abs=0.02)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"decimation": 3}, "multiple of decimation"),
        ({"decimation": 0}, "decimation"),
        ({"carrier_hz": 150e3}, "carrier_hz"),
        ({"sample_rate": -1.0}, "sample_rate"),
    ],
)
def test_to_baseband_rejects_bad_parameters(kwargs, word):
    args = {"n_samples": 1024, "sample_rate": 200e3, "carrier_hz": 50e3, "decimation": 8}
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        recon.to_baseband(np.zeros(2048), **args)


def test_sensing_matrix_models_and_transform(paper_h):
    rng = np.random.default_rng(1)
    a = paper_h.analytic()
    b = paper_h.baseband(8)
    assert a.representation == "analytic" and a.is_complex and a.shape == (16384, 25)
    assert b.representation == "baseband" and b.decimation == 8 and b.shape == (2048, 25)
    raw, _ = sparse_signals(paper_h.H, 3, rng)
    g = raw.T  # (m, B)
    np.testing.assert_array_equal(paper_h.transform(g), g)
    np.testing.assert_allclose(a.transform(g), recon.analytic_signal(g, N_SAMPLES, axis=0))
    np.testing.assert_allclose(
        b.transform(g[:, 0]), recon.to_baseband(raw[0], N_SAMPLES, SAMPLE_RATE, CARRIER, 8)
    )
    # The same linear operator as H's columns: transforming H's raw column gives H's column.
    np.testing.assert_allclose(b.transform(paper_h.H[:, 7]), b.H[:, 7])
    np.testing.assert_allclose(a.transform(paper_h.H[:, 7]), a.H[:, 7])
    with pytest.raises(ValueError, match="raw measurements"):
        b.transform(np.zeros(2048))
    with pytest.raises(ValueError, match="needs a raw H"):
        a.baseband()
    with pytest.raises(ValueError, match="needs a raw H"):
        b.analytic()


def test_baseband_preserves_maps(paper_h):
    rng = np.random.default_rng(2)
    full = recon.OMPSolver(paper_h.analytic(), 10, 0.1)
    base = recon.OMPSolver(paper_h.baseband(8), 10, 0.1)
    raw, truths = sparse_signals(paper_h.H, 60, rng)
    rf, rb = full.solve(raw.T), base.solve(raw.T)  # raw real g: each transforms it itself
    agree = np.mean([np.array_equal(x, y) for x, y in zip(rf.support, rb.support, strict=True)])
    exact = np.mean([np.array_equal(x, t) for x, t in zip(rb.support, truths, strict=True)])
    assert agree >= 0.95
    assert exact >= 0.9


def test_normalized(paper_h):
    n, norms = paper_h.analytic().normalized()
    np.testing.assert_allclose(np.linalg.norm(n.H, axis=0), 1.0)
    np.testing.assert_allclose(n.H * norms, paper_h.analytic().H)


def test_sensing_matrix_is_frozen_and_read_only():
    s = _small(np.random.default_rng(3))
    with pytest.raises(AttributeError):
        s.n_tx = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        s.H[0, 0] = 1.0


@pytest.mark.parametrize(
    ("change", "word"),
    [
        ({"H": np.zeros((10, 6))}, "rows"),
        ({"H": np.zeros((256, 5))}, "columns"),
        ({"H": np.zeros(256)}, "2-D"),
        ({"H": np.zeros((0, 6))}, "empty"),
        ({"H": np.full((256, 6), np.nan)}, "NaN"),
        ({"provenance": "guessed"}, "provenance"),
        ({"representation": "wavelet"}, "representation"),
        ({"decimation": 2}, "decimation"),
        ({"sample_rate": 0.0}, "sample_rate"),
        ({"carrier_hz": 1e6}, "carrier_hz"),
        ({"n_tx": 0}, "n_tx"),
    ],
)
def test_sensing_matrix_validation(change, word):
    rng = np.random.default_rng(4)
    args = {
        "H": rng.standard_normal((256, 6)),
        "grid": recon.RoiGrid(2, 3),
        "n_tx": 2,
        "n_rx": 2,
        "n_samples": 64,
        "sample_rate": 200e3,
        "carrier_hz": 50e3,
    }
    args.update(change)
    with pytest.raises(ValueError, match=word):
        recon.SensingMatrix(**args)


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    for s in (_small(rng, provenance="measured", temperature_c=23.5), _small(rng).baseband(8)):
        path = tmp_path / f"{s.representation}.npz"
        s.save(path)
        t = recon.SensingMatrix.load(path)
        np.testing.assert_array_equal(t.H, s.H)
        assert t.H.dtype == s.H.dtype
        assert t.metadata() == s.metadata()
        assert t.grid == s.grid
        with pytest.raises(FileExistsError, match="overwrite=True"):
            s.save(path)
        s.save(path, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["baseband.npz", "raw.npz"]  # no temp


def _rewrite(path, H=None, meta_change=None, drop_meta=False):
    with np.load(path) as z:
        H0, meta = z["H"], json.loads(str(z["metadata"][()]))
    meta.update(meta_change or {})
    entries = {"H": H0 if H is None else H}
    if not drop_meta:
        entries["metadata"] = np.array(json.dumps(meta))
    np.savez(path, **entries)


def test_load_rejects_bad_files(tmp_path):
    s = _small(np.random.default_rng(6))
    good = tmp_path / "good.npz"
    s.save(good)
    data = good.read_bytes()

    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated or corrupt"):
        recon.SensingMatrix.load(truncated)

    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="truncated or corrupt"):
        recon.SensingMatrix.load(garbage)

    cases = {
        "version": ({"meta_change": {"format_version": 99}}, "format_version 99"),
        "nan": ({"H": np.where(np.arange(s.H.size).reshape(s.H.shape) == 5, np.nan, s.H)}, "NaN"),
        "shape": ({"H": s.H[:-1]}, "shape"),
        "shape_meta": ({"meta_change": {"shape": [1, 2]}}, "shape"),
        "dtype": ({"H": s.H.astype(np.float32)}, "dtype"),
        "no_meta": ({"drop_meta": True}, "expected exactly"),
        "no_field": ({"meta_change": {"n_tx": None}}, "inconsistent"),
        "format": ({"meta_change": {"format": "other"}}, "format"),
    }
    for name, (kwargs, word) in cases.items():
        p = tmp_path / f"{name}.npz"
        p.write_bytes(data)
        _rewrite(p, **kwargs)
        with pytest.raises(ValueError, match=word):
            recon.SensingMatrix.load(p)

    with pytest.raises(FileNotFoundError):
        recon.SensingMatrix.load(tmp_path / "missing.npz")


def test_save_is_atomic_on_failure(tmp_path, monkeypatch):
    s = _small(np.random.default_rng(7))
    path = tmp_path / "h.npz"
    s.save(path)
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        s.save(path, overwrite=True)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["h.npz"]
    assert zipfile.is_zipfile(path)


@pytest.mark.parametrize("model", ["analytic", "baseband"])
def test_solvers_transform_raw_measurements_themselves(paper_h, model):
    sm = paper_h.analytic() if model == "analytic" else paper_h.baseband(8)
    rng = np.random.default_rng(8)
    raw, _ = sparse_signals(paper_h.H, 2, rng)
    g_raw, g_model = raw[0], sm.transform(raw[0])
    for solver, kw in (
        (recon.omp, {}),
        (recon.ols, {}),
        (recon.pinv, {}),
        (recon.tikhonov, {"lam": 1e-3}),
        (recon.fista, {"lam": 1e-3, "max_iter": 20}),
    ):
        a = solver(sm, g_raw, **kw)
        b = solver(sm, g_model, **kw)
        np.testing.assert_allclose(a.coef, b.coef, atol=1e-10)
        assert a.image.shape == (5, 5)


def test_sensing_matrix_pickles_without_its_cache():
    import pickle

    s = _small(np.random.default_rng(9)).baseband(8)
    recon.omp(s, s.H[:, 1], max_atoms=3)
    assert s._cache
    t = pickle.loads(pickle.dumps(s))
    assert t._cache == {} and not t.H.flags.writeable
    np.testing.assert_array_equal(t.H, s.H)
    a, b = recon.omp(t, s.H[:, 1], max_atoms=3), recon.omp(s, s.H[:, 1], max_atoms=3)
    np.testing.assert_allclose(a.coef, b.coef)


# ---------------------------------------------------------------- integrity (issue 24)
def _h5_with_h(tmp_path, name="H.h5"):
    s = _small(np.random.default_rng(8))
    path = s.save(tmp_path / name)
    return s, path, bytearray(path.read_bytes())


def test_hdf5_bit_flips_inside_h_are_errors(tmp_path):
    s, _path, raw = _h5_with_h(tmp_path)
    off = bytes(raw).find(s.H.tobytes()[:64])
    assert off >= 0, "H is stored uncompressed"
    for k in range(20):
        flipped = bytearray(raw)
        flipped[off + (k * 997) % s.H.nbytes] ^= 1 << (k % 8)
        q = tmp_path / f"flip{k}.h5"
        q.write_bytes(bytes(flipped))
        with pytest.raises(ValueError, match="checksum"):
            recon.SensingMatrix.load(q)


def test_hdf5_bit_flip_in_the_metadata_is_an_error(tmp_path):
    s, path, raw = _h5_with_h(tmp_path)
    text = json.dumps(s.metadata()).encode()
    off = bytes(raw).find(text)
    assert off >= 0
    raw[off + text.find(b'"n_samples": ') + len('"n_samples": ')] ^= 0x01  # 64 -> 74
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="SHA-256"):
        recon.SensingMatrix.load(path)


def test_hdf5_written_before_checksums_loads_with_a_warning(tmp_path):
    import h5py

    s = _small(np.random.default_rng(9))
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:  # the layout SensingMatrix.save wrote before issue 24
        f.attrs["format"] = "sonar-env/sensing-matrix"
        f.attrs["metadata"] = json.dumps(s.metadata())
        f.create_dataset("H", data=s.H)
    with pytest.warns(recon.hdf5_checks.UnchecksummedDataWarning, match="re-save"):
        t = recon.SensingMatrix.load(old)
    np.testing.assert_array_equal(t.H, s.H)


def test_hdf5_declaring_more_than_it_stores_is_refused_without_allocating(tmp_path):
    import tracemalloc

    import h5py

    s = _small(np.random.default_rng(10))
    big = (16384, 16384)  # 2 GiB of float64, unallocated: read back as fill values
    meta = s.metadata() | {"shape": list(big)}
    crafted = tmp_path / "crafted.h5"
    with h5py.File(crafted, "w") as f:
        f.attrs["format"] = "sonar-env/sensing-matrix"
        f.attrs["metadata"] = json.dumps(meta)
        f.create_dataset("H", shape=big, dtype="<f8", chunks=(1024, 1024), fletcher32=True)
    assert crafted.stat().st_size < 64_000
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="declares"):
            recon.SensingMatrix.load(crafted)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, peak


def test_hdf5_h_of_another_kind_is_refused(tmp_path):
    import h5py

    s = _small(np.random.default_rng(11))
    p = tmp_path / "text.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = "sonar-env/sensing-matrix"
        f.attrs["metadata"] = json.dumps(s.metadata())
        f.create_dataset("H", data=np.zeros((3, 4, 5)))
    with pytest.raises(ValueError, match="2-D"):
        recon.SensingMatrix.load(p)


def test_npz_that_inflates_far_past_its_size_is_refused(tmp_path):
    s = _small(np.random.default_rng(12))
    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, H=np.zeros((2048, 1024)), metadata=np.array(json.dumps(s.metadata())))
    assert bomb.stat().st_size < 100_000
    with pytest.raises(ValueError, match="expand"):
        recon.SensingMatrix.load(bomb)


def test_recon_imports_no_h5py():
    import subprocess
    import sys

    code = "import sys, recon, recon.hdf5_checks; print('h5py' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
