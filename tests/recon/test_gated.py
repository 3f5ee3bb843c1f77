"""GatedTransform: bit-identical to transform(raw - background)[rows].astype(dtype)."""

from __future__ import annotations

import numpy as np
import pytest

import recon


def _matrix(representation, carrier_hz=50e3, n_samples=64):
    rng = np.random.default_rng(3)
    raw = recon.SensingMatrix(
        rng.standard_normal((2 * 2 * n_samples, 6)),
        recon.RoiGrid(2, 3),
        n_tx=2,
        n_rx=2,
        n_samples=n_samples,
        sample_rate=200e3,
        carrier_hz=carrier_hz,
    )
    if representation == "analytic":
        return raw.analytic()
    if representation == "baseband":
        return raw.baseband(8)
    return raw


def _literal(H, raw, rows, background, dtype):
    g = H.transform(raw if background is None else raw - background.reshape(-1))
    if rows is not None:
        g = g[rows]
    return g if dtype is None else g.astype(dtype)


def _same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("representation", ["raw", "analytic", "baseband"])
@pytest.mark.parametrize("carrier_hz", [50e3, 45e3])  # 45 kHz: blocks start at other phases
@pytest.mark.parametrize("gated", [False, True])
@pytest.mark.parametrize("background", ["none", "zero-in-gate", "everywhere"])
@pytest.mark.parametrize("dtype", [None, np.complex64, np.complex128])
def test_matches_the_literal_chain_bit_for_bit(
    representation, carrier_hz, gated, background, dtype
):
    if representation == "raw" and dtype is not None:
        dtype = np.float32 if dtype == np.complex64 else np.float64
    H = _matrix(representation, carrier_hz)
    rng = np.random.default_rng(0)
    m = H.shape[0]
    rows = None
    if gated:
        rows = np.zeros(m, bool)
        per_channel = m // 4
        for c in range(4):  # a window per channel, of different lengths
            rows[c * per_channel + 2 + c : c * per_channel + per_channel - 1] = True
    bg = None
    if background != "none":
        bg = np.round(rng.standard_normal((2, 2, H.n_samples)) * 30)
        if background == "zero-in-gate":
            bg[..., H.n_samples // 4 :] = 0.0  # crosstalk only early, before the gate
    f = H.gated_transform(rows, bg, dtype)
    for raw in (
        np.round(rng.standard_normal(H.raw_length) * 100),
        rng.standard_normal(H.raw_length).astype(np.float32),
        rng.integers(-500, 500, H.raw_length),
        -np.zeros(H.raw_length),  # signed zeros survive as the literal chain leaves them
    ):
        expected = _literal(H, raw, rows, bg, dtype)
        assert _same(f(raw), expected)
        if gated and representation != "analytic":  # a backend's acquire_samples route
            picked = raw[f.samples]
            assert _same(f.from_samples(picked), expected)
            assert np.array_equal(picked, raw[f.samples])  # not written to
        else:
            assert f.samples is None
    raw = np.round(rng.standard_normal(H.raw_length) * 100)
    before = raw.copy()
    f(raw)
    assert np.array_equal(raw, before)  # the capture is never written to


def test_checks_shapes():
    H = _matrix("baseband")
    with pytest.raises(ValueError, match="rows"):
        H.gated_transform(np.ones(3, bool))
    with pytest.raises(ValueError, match="background"):
        H.gated_transform(None, np.zeros(5))
    with pytest.raises(ValueError, match="raw capture"):
        H.gated_transform()(np.zeros(H.raw_length + 1))
    with pytest.raises(ValueError, match="whole captures"):
        H.gated_transform().from_samples(np.zeros(8))
    gated = H.gated_transform(np.arange(H.shape[0]) < 5)
    assert gated.samples is not None and gated.samples.shape == (5 * 8,)
    with pytest.raises(ValueError, match="gated samples"):
        gated.from_samples(np.zeros(39))


def test_solvers_direct_path_keeps_the_checks():
    # solve() takes a signal of H's dtype straight to the solver; a raw capture is still
    # transformed, and bad signals are still refused.
    H = _matrix("baseband")
    solver = recon.OMPSolver(H, max_atoms=3, novelty=0.0)
    raw = np.random.default_rng(1).standard_normal(H.raw_length)
    via_raw, direct = solver.solve(raw), solver.solve(H.transform(raw))
    for name in ("image", "support", "coef", "residual_norms"):
        assert _same(np.asarray(getattr(via_raw, name)), np.asarray(getattr(direct, name)))
    with pytest.raises(ValueError, match="NaN"):
        solver.solve(np.full(H.shape[0], np.nan, complex))
    with pytest.raises(ValueError, match="shape"):
        solver.solve(np.zeros(H.shape[0] + 1, complex))
