"""OMP and OLS: exact recovery, oracles, batching, the paper's stop rules, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import recon
from recon._textbook import textbook_omp


def _problem(rng, m=200, n=60, k=4, complex_=True):
    if complex_:
        H = (rng.standard_normal((m, n)) + 1j * rng.standard_normal((m, n))) / np.sqrt(2 * m)
    else:
        H = rng.standard_normal((m, n)) / np.sqrt(m)
    H = H * rng.uniform(0.5, 3.0, n)  # unequal column norms: the rescaling must be right
    support = np.sort(rng.choice(n, k, replace=False))
    f = np.zeros(n, H.dtype)
    amp = 1 + rng.random(k)
    f[support] = (
        amp * np.exp(2j * np.pi * rng.random(k)) if complex_ else amp * rng.choice([-1, 1], k)
    )
    return H, f, support


def _ols_oracle(H, g, k):
    """Brute-force OLS: admit the column whose least-squares fit leaves the least residual."""
    S: list[int] = []
    for _ in range(k):
        best, best_res = -1, np.inf
        for j in range(H.shape[1]):
            if j in S:
                continue
            A = H[:, [*S, j]]
            res = np.linalg.norm(g - A @ np.linalg.lstsq(A, g, rcond=None)[0])
            if res < best_res:
                best, best_res = j, res
        S.append(best)
    return np.sort(S)


@pytest.mark.parametrize("complex_", [False, True])
@pytest.mark.parametrize("solver", [recon.omp, recon.ols])
def test_exact_recovery(solver, complex_):
    rng = np.random.default_rng(1 + complex_)
    H, f, support = _problem(rng, complex_=complex_)
    rec = solver(H, H @ f, max_atoms=4, novelty=0)
    np.testing.assert_array_equal(rec.support, support)
    np.testing.assert_allclose(rec.coef, f, atol=1e-9)
    np.testing.assert_allclose(rec.image, np.abs(f), atol=1e-9)
    assert rec.lam is None


@pytest.mark.parametrize("complex_", [False, True])
@pytest.mark.parametrize("novelty", [0.0, 0.02, 0.1])
def test_omp_matches_textbook_on_noisy_data(complex_, novelty):
    rng = np.random.default_rng(7)
    H, f, _ = _problem(rng, complex_=complex_)
    for trial in range(5):
        g = H @ np.roll(f, trial) + 0.05 * rng.standard_normal(H.shape[0])
        rec = recon.omp(H, g, max_atoms=10, novelty=novelty)
        coef, support = textbook_omp(H, g, 10, novelty)
        np.testing.assert_array_equal(rec.support, support)
        np.testing.assert_allclose(rec.coef, coef, atol=1e-9)


@pytest.mark.parametrize("complex_", [False, True])
def test_ols_matches_brute_force(complex_):
    rng = np.random.default_rng(11)
    H, f, _ = _problem(rng, m=80, n=30, complex_=complex_)
    g = H @ f + 0.2 * rng.standard_normal(80)
    rec = recon.ols(H, g, max_atoms=6, novelty=0)
    np.testing.assert_array_equal(rec.support, _ols_oracle(H, g, 6))


def test_omp_matches_scikit_learn_on_real_data():
    sklearn_omp = pytest.importorskip("sklearn.linear_model").orthogonal_mp
    rng = np.random.default_rng(3)
    H, f, _ = _problem(rng, complex_=False)
    norms = np.linalg.norm(H, axis=0)
    g = H @ f + 0.05 * rng.standard_normal(H.shape[0])
    ref = sklearn_omp(H / norms, g, n_nonzero_coefs=7) / norms
    rec = recon.omp(H, g, max_atoms=7, novelty=0)
    np.testing.assert_allclose(rec.coef, ref, atol=1e-9)


@pytest.mark.parametrize("complex_", [False, True])
@pytest.mark.parametrize("cls", [recon.OMPSolver, recon.OLSSolver])
@pytest.mark.parametrize("novelty", [0.0, 0.05])
def test_single_and_batched_agree(cls, complex_, novelty):
    rng = np.random.default_rng(5)
    H, f, _ = _problem(rng, complex_=complex_)
    B = 17
    F = np.stack([np.roll(f, 3 * b) * (1 + b % 3) for b in range(B)], axis=1)
    G = H @ F + 0.03 * rng.standard_normal((H.shape[0], B))
    G[:, 4] = 0.0  # a silent capture: empty support
    G[:, 5] = H[:, 9]  # a single atom, explained exactly (stops on the zero residual)
    solver = cls(H, max_atoms=8, novelty=novelty)
    batch = solver.solve(G)
    assert batch.coef.shape == (H.shape[1], B)
    assert isinstance(batch.support, list) and len(batch.support) == B
    for b in range(B):
        one = solver.solve(G[:, b])
        np.testing.assert_array_equal(batch.support[b], one.support)
        np.testing.assert_allclose(batch.coef[:, b], one.coef, atol=1e-8)
        # Histories agree to the closed-form update's rounding floor (~1e-8 of ||g||).
        scale = max(one.residual_norms[0], 1.0)
        np.testing.assert_allclose(batch.residual_norms[b], one.residual_norms, atol=1e-7 * scale)
    assert batch.support[4].size == 0
    np.testing.assert_array_equal(batch.support[5], [9])


def test_novelty_keeps_the_low_novelty_atom_out():
    rng = np.random.default_rng(9)
    H, _, _ = _problem(rng, n=40, complex_=True)
    Hn = H / np.linalg.norm(H, axis=0)
    # Two strong atoms and a weak one that lowers the normalised residual by ~5% only.
    g = Hn[:, 3] * 1.0 + Hn[:, 17] * 0.8 + Hn[:, 25] * 0.07
    g = g + 0.0005 * rng.standard_normal(g.shape)
    full = recon.omp(H, g, max_atoms=10, novelty=0)
    assert {3, 17, 25} <= set(full.support.tolist())
    drops = -np.diff(full.residual_norms) / full.residual_norms[0]
    assert drops[0] > 0.1 and drops[1] > 0.1 and drops[2] < 0.1
    rec = recon.omp(H, g, max_atoms=10, novelty=0.1)
    np.testing.assert_array_equal(rec.support, [3, 17])
    # The history has ||g|| and one entry per kept atom: the refused one left no trace.
    np.testing.assert_allclose(rec.residual_norms, full.residual_norms[:3])
    for solver in (recon.OMPSolver(H, 10, 0.1), recon.OLSSolver(H, 10, 0.1)):
        batch = solver.solve(np.stack([g, g], axis=1))
        np.testing.assert_array_equal(batch.support[1], [3, 17])


def test_novelty_zero_runs_exactly_max_atoms():
    rng = np.random.default_rng(10)
    H, f, _ = _problem(rng, complex_=True)
    g = H @ f + 0.1 * rng.standard_normal(H.shape[0])
    for solver in (recon.omp, recon.ols):
        rec = solver(H, g, max_atoms=9, novelty=0)
        assert rec.support.size == 9
        assert rec.residual_norms.size == 10
        assert np.all(np.diff(rec.residual_norms) <= 1e-12)


def test_stop_on_zero_residual_with_novelty_zero():
    rng = np.random.default_rng(12)
    H, f, support = _problem(rng, k=2, complex_=False)
    rec = recon.omp(H, H @ f, max_atoms=10, novelty=0)
    np.testing.assert_array_equal(rec.support, support)


def test_residual_history_matches_explicit_residual():
    rng = np.random.default_rng(13)
    H, f, _ = _problem(rng, complex_=True)
    g = H @ f + 0.05 * rng.standard_normal(H.shape[0])
    rec = recon.omp(H, g, max_atoms=5, novelty=0)
    assert np.isclose(rec.residual_norms[0], np.linalg.norm(g))
    assert np.isclose(rec.residual_norms[-1], np.linalg.norm(g - H @ rec.coef), rtol=1e-6)


def test_omp_on_a_sensing_matrix_gives_a_grid_image():
    grid = recon.RoiGrid(3, 4)
    rng = np.random.default_rng(14)
    H = rng.standard_normal((2 * 2 * 16, 12))
    sm = recon.SensingMatrix(H, grid, n_tx=2, n_rx=2, n_samples=16, carrier_hz=None)
    rec = recon.omp(sm, H[:, 5] * 2.0, max_atoms=3, novelty=0.01)
    assert rec.image.shape == (3, 4)
    assert rec.image[1, 1] == pytest.approx(2.0)
    batch = recon.omp(sm, np.stack([H[:, 5], H[:, 6]], axis=1), max_atoms=3, novelty=0.01)
    assert batch.image.shape == (3, 4, 2)


def test_solver_cache_is_reused_and_sees_new_arrays():
    rng = np.random.default_rng(15)
    H, f, support = _problem(rng, complex_=True)
    g = H @ f
    a = recon.omp(H, g, max_atoms=4, novelty=0)
    b = recon.omp(H, g, max_atoms=4, novelty=0)
    np.testing.assert_array_equal(a.coef, b.coef)
    H2 = H.copy()
    H2[:, support[0]] = 0.001 * H[:, support[1]] + H[:, support[0]] * 2
    c = recon.omp(H2, g, max_atoms=4, novelty=0)
    assert not np.allclose(c.coef, a.coef)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"max_atoms": 0}, "max_atoms"),
        ({"max_atoms": 61}, "max_atoms"),
        ({"max_atoms": 2.5}, "max_atoms"),
        ({"novelty": -0.1}, "novelty"),
        ({"novelty": float("nan")}, "novelty"),
    ],
)
@pytest.mark.parametrize("solver", [recon.omp, recon.ols])
def test_bad_arguments_raise(solver, kwargs, word):
    rng = np.random.default_rng(16)
    H, f, _ = _problem(rng)
    with pytest.raises(ValueError, match=word):
        solver(H, H @ f, **kwargs)


@pytest.mark.parametrize("solver", [recon.omp, recon.ols])
def test_bad_signals_raise(solver):
    rng = np.random.default_rng(17)
    H, f, _ = _problem(rng)
    g = H @ f
    for bad in (np.nan, np.inf):
        g2 = g.copy()
        g2[3] = bad
        with pytest.raises(ValueError, match="g holds NaN or inf"):
            solver(H, g2)
        with pytest.raises(ValueError, match="NaN or inf"):
            solver(H, np.stack([g, g2], axis=1))
    with pytest.raises(ValueError, match="g must have shape"):
        solver(H, g[:-1])
    with pytest.raises(ValueError, match="g must have shape"):
        solver(H, g[:, None, None])


def test_bad_matrices_raise():
    rng = np.random.default_rng(18)
    H, f, _ = _problem(rng, complex_=False)
    g = H @ f
    Z = H.copy()
    Z[:, 7] = 0
    with pytest.raises(ValueError, match="zero columns"):
        recon.omp(Z, g)
    D = H.copy()
    D[:, 8] = -3 * D[:, 2]
    with pytest.raises(ValueError, match="duplicate"):
        recon.OMPSolver(D)
    N = H.copy()
    N[0, 0] = np.nan
    with pytest.raises(ValueError, match="H holds NaN"):
        recon.omp(N, g)
    with pytest.raises(ValueError, match="H must be a 2-D"):
        recon.omp(H[:, 0], g)
    with pytest.raises(ValueError, match="H is empty"):
        recon.omp(np.zeros((5, 0)), g[:5])


def test_cache_does_not_keep_plain_arrays_alive():
    import gc
    import weakref

    H = np.random.default_rng(19).standard_normal((50, 10))
    recon.omp(H, H[:, 1], max_atoms=2)
    recon.tikhonov(H, H[:, 1], lam=1.0)
    ref = weakref.ref(H)
    del H
    gc.collect()
    assert ref() is None


def test_scalar_and_odd_signals_raise_value_error():
    rng = np.random.default_rng(20)
    H, _, _ = _problem(rng)
    with pytest.raises(ValueError, match="g must have shape"):
        recon.omp(H, np.float64(1.0))
    with pytest.raises(ValueError, match="g must have shape"):
        recon.omp(H, np.zeros((H.shape[0], 0)))
