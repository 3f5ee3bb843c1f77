"""PINV, Tikhonov (fixed, L-curve, GCV) and FISTA."""

from __future__ import annotations

import numpy as np
import pytest

import recon
from recon._matrix import unwrap


def _blur(n_rows=200, n_cols=100, width=0.03):
    """A smooth (ill-posed) blur operator: singular values decay fast, like a real H."""
    x = np.linspace(0, 1, n_rows)
    y = np.linspace(0, 1, n_cols)
    return np.exp(-((x[:, None] - y[None, :]) ** 2) / (2 * width**2))


@pytest.mark.parametrize("complex_", [False, True])
def test_pinv_and_tikhonov_solve_well_posed_systems(complex_):
    rng = np.random.default_rng(0)
    H = rng.standard_normal((120, 30))
    if complex_:
        H = H + 1j * rng.standard_normal((120, 30))
    f = rng.standard_normal(30) + (1j * rng.standard_normal(30) if complex_ else 0)
    g = H @ f
    np.testing.assert_allclose(recon.pinv(H, g).coef, f, atol=1e-10)
    t = recon.tikhonov(H, g, lam=1e-10)
    np.testing.assert_allclose(t.coef, f, atol=1e-8)
    assert t.lam == 1e-10
    # Batches: (m, B) in, (n, B) out, column by column the same.
    G = np.stack([g, 2 * g], axis=1)
    np.testing.assert_allclose(recon.pinv(H, G).coef[:, 1], 2 * f, atol=1e-9)
    lam = 0.3
    ref = np.linalg.solve(H.conj().T @ H + lam * np.eye(30), H.conj().T @ g)
    np.testing.assert_allclose(recon.tikhonov(H, G, lam=lam).coef[:, 0], ref, atol=1e-10)


def test_pinv_refuses_rank_deficient_h():
    rng = np.random.default_rng(1)
    H = rng.standard_normal((50, 10))
    H[:, 3] = H[:, 1] + H[:, 2]
    with pytest.raises(ValueError, match=r"rank-deficient.*tikhonov"):
        recon.pinv(H, H[:, 0])
    # Tikhonov still regularises it.
    assert np.all(np.isfinite(recon.tikhonov(H, H[:, 0], lam=0.1).coef))


def test_lcurve_picks_an_interior_maximum_curvature_corner():
    rng = np.random.default_rng(2)
    H = _blur()
    f = np.sin(3 * np.pi * np.linspace(0, 1, 100))
    g = H @ f + 1e-3 * rng.standard_normal(200)
    lc = recon.lcurve(H, g)
    i = int(np.flatnonzero(lc.lams == lc.lam)[0])
    assert 2 <= i <= lc.lams.size - 3  # not on the grid's edge (Spinach PR 191)
    assert lc.curvature[i] > 0 and lc.curvature[i] >= lc.curvature[i - 1]
    assert lc.curvature[i] >= lc.curvature[i + 1]
    # A maximum, not a minimum (DeerLab PR 340): the corner is the sharpest interior turn.
    interior = lc.curvature[2:-2]
    assert lc.curvature[i] == pytest.approx(interior.max())
    # The L-curve is monotone: residual up and solution norm down as lambda grows.
    assert np.all(np.diff(lc.residual_norms) >= -1e-12)
    assert np.all(np.diff(lc.solution_norms) <= 1e-12)
    rec = recon.tikhonov(H, g, lam="lcurve")
    assert rec.lam == pytest.approx(lc.lam)
    err = np.linalg.norm(rec.coef - f) / np.linalg.norm(f)
    assert err < 0.2


def test_lcurve_rejects_a_grid_without_a_corner():
    rng = np.random.default_rng(3)
    H = _blur()
    g = H @ np.ones(100) + 1e-3 * rng.standard_normal(200)
    with pytest.raises(ValueError, match="no interior corner"):
        recon.lcurve(H, g, lams=np.logspace(2, 4, 30))  # all far past the corner
    with pytest.raises(ValueError, match="lams"):
        recon.lcurve(H, g, lams=np.array([1.0, 0.5, 2.0, 3.0, 4.0]))


def test_gcv_finds_a_good_lambda():
    rng = np.random.default_rng(4)
    H = _blur()
    f = np.sin(3 * np.pi * np.linspace(0, 1, 100))
    g = H @ f + 1e-3 * rng.standard_normal(200)
    values, lam = recon.gcv(H, g)
    assert np.all(values > 0)
    rec = recon.tikhonov(H, g, lam="gcv")
    assert rec.lam == pytest.approx(lam)
    # GCV's lambda is near the best one on the grid (errors within a factor of 2).
    lams = np.logspace(-8, 2, 60)
    errors = [np.linalg.norm(recon.tikhonov(H, g, lam=x).coef - f) for x in lams]
    assert np.linalg.norm(rec.coef - f) <= 2 * min(errors)
    # A batch picks one lambda per column.
    batch = recon.tikhonov(H, np.stack([g, 3 * g], axis=1), lam="gcv")
    assert batch.lam.shape == (2,)


def test_factorisations_are_cached_per_matrix():
    rng = np.random.default_rng(5)
    H = rng.standard_normal((60, 10))
    recon.tikhonov(H, H[:, 0], lam=1.0)
    svd = unwrap(H)[2]["svd"]
    recon.tikhonov(H, H[:, 1], lam=2.0)
    assert unwrap(H)[2]["svd"] is svd
    sm = recon.SensingMatrix(H, recon.RoiGrid(2, 5), n_tx=1, n_rx=1, n_samples=60, carrier_hz=None)
    recon.pinv(sm, H[:, 0])
    assert "svd" in sm._cache


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "median"])
def test_tikhonov_rejects_bad_lambda(bad):
    H = np.random.default_rng(6).standard_normal((30, 5))
    with pytest.raises(ValueError, match="lam"):
        recon.tikhonov(H, H[:, 0], lam=bad)


def test_linear_solvers_reject_bad_signals():
    H = np.random.default_rng(7).standard_normal((30, 5))
    g = H[:, 0].copy()
    g[2] = np.nan
    for solver in (recon.pinv, recon.tikhonov, recon.fista):
        with pytest.raises(ValueError, match="g holds NaN"):
            solver(H, g)
        with pytest.raises(ValueError, match="g must have shape"):
            solver(H, np.zeros(29))


@pytest.mark.parametrize("complex_", [False, True])
def test_fista_converges_to_the_lasso_solution(complex_):
    rng = np.random.default_rng(8)
    m, n = 60, 30
    H = rng.standard_normal((m, n)) + (1j * rng.standard_normal((m, n)) if complex_ else 0)
    f = np.zeros(n, H.dtype)
    f[[2, 11, 20]] = [3.0, -2.0, 1.5]
    g = H @ f + 0.1 * rng.standard_normal(m)
    lam = 2.0
    rec = recon.fista(H, g, lam=lam, max_iter=5000, tol=1e-12)
    x = rec.coef
    # KKT of 0.5||g - Hx||^2 + lam ||x||_1: H^H (g - Hx) = lam x/|x| on the support and
    # |H^H (g - Hx)| <= lam off it.
    c = H.conj().T @ (g - H @ x)
    on = np.abs(x) > 1e-8
    assert on.any()
    np.testing.assert_allclose(c[on], lam * x[on] / np.abs(x[on]), atol=1e-5)
    assert np.all(np.abs(c[~on]) <= lam + 1e-5)
    assert set(np.flatnonzero(on)) >= {2, 11, 20}
    # Batched FISTA: the same answer per column.
    both = recon.fista(H, np.stack([g, g], axis=1), lam=lam, max_iter=5000, tol=1e-12)
    np.testing.assert_allclose(both.coef[:, 1], x, atol=1e-8)


def test_fista_rejects_bad_arguments():
    H = np.random.default_rng(9).standard_normal((20, 5))
    with pytest.raises(ValueError, match="lam"):
        recon.fista(H, H[:, 0], lam=0)
    with pytest.raises(ValueError, match="max_iter"):
        recon.fista(H, H[:, 0], max_iter=0)
    with pytest.raises(ValueError, match="tol"):
        recon.fista(H, H[:, 0], tol=-1)


def test_soft_threshold_is_complex_safe():
    x = np.array([3 + 4j, 0.1j, 0.0, -2.0])
    y = recon.soft_threshold(x, 1.0)
    np.testing.assert_allclose(y, [(3 + 4j) * 0.8, 0, 0, -1.0])
