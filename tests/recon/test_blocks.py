"""ColumnBlocks: the correlation Hn^H g that skips H's all-zero rows per block of columns."""

from __future__ import annotations

import numpy as np
import pytest

import recon
from recon._blocks import ColumnBlocks
from recon._textbook import textbook_omp


def _banded(dtype=np.complex64, channels=4, rows=40, band=8, cells=60, seed=0):
    """An H like a sonar's: per channel, each column is non-zero on ``band`` rows only."""
    rng = np.random.default_rng(seed)
    H = np.zeros((channels * rows, cells), dtype)
    for j in range(cells):
        start = int(rng.integers(0, rows - band))  # a cell's delay, per channel about equal
        for c in range(channels):
            s = c * rows + min(max(start + int(rng.integers(-2, 3)), 0), rows - band)
            values = rng.standard_normal(band)
            if np.iscomplexobj(H):
                values = values + 1j * rng.standard_normal(band)
            H[s : s + band, j] = values
    return H


def _dense_from(blocks: ColumnBlocks) -> np.ndarray:
    """H^H rebuilt from the stacked blocks: every non-zero must be in them, once."""
    n, m = blocks.Hc.shape
    out = np.zeros((n, m), blocks.Hc.dtype)
    width = blocks.blocks.shape[1]
    for j in range(n):
        b, c = divmod(int(blocks.slots[j]), width)
        np.add.at(out[j], blocks.rows[b], blocks.blocks[b, c])
    return out


@pytest.mark.parametrize("dtype", [np.complex64, np.complex128, np.float32, np.float64])
def test_blocks_skip_only_zeros_and_match_the_dense_product(dtype):
    Hc = np.ascontiguousarray(_banded(dtype).conj().T)
    blocks = ColumnBlocks(Hc)
    assert blocks.blocks is not None and len(blocks.blocks) > 1 and blocks.fraction < 0.6
    # Every column has its own slot, and every non-zero of H is kept (padding adds zeros).
    assert len(set(blocks.slots.tolist())) == Hc.shape[0]
    assert np.array_equal(_dense_from(blocks), Hc)
    rng = np.random.default_rng(1)
    g = rng.standard_normal(Hc.shape[1]).astype(dtype)
    if np.iscomplexobj(g):
        g = g + 1j * rng.standard_normal(Hc.shape[1]).astype(dtype)
    tol = 1e-5 if np.finfo(dtype).bits == 32 else 1e-12
    expected = Hc @ g
    got = blocks(g)
    assert got.dtype == expected.dtype and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=tol, atol=tol * np.abs(expected).max())
    A = np.stack([g, 2 * g, -g])
    np.testing.assert_allclose(
        blocks.batch(A), A @ Hc.T, rtol=tol, atol=tol * np.abs(expected).max() * 2
    )


def test_a_wider_signal_promotes_as_the_dense_product_does():
    Hc = np.ascontiguousarray(_banded(np.complex64).conj().T)
    g = np.random.default_rng(2).standard_normal(Hc.shape[1]) + 0j  # complex128
    got = ColumnBlocks(Hc)(g)
    assert got.dtype == (Hc @ g).dtype == np.complex128
    np.testing.assert_allclose(got, Hc @ g, rtol=1e-6, atol=1e-6)


def test_a_dense_h_keeps_the_dense_product_bit_for_bit():
    rng = np.random.default_rng(3)
    Hc = rng.standard_normal((30, 80)) + 1j * rng.standard_normal((30, 80))
    blocks = ColumnBlocks(Hc)
    assert blocks.blocks is None and blocks.fraction == 1.0
    g = rng.standard_normal(80) + 0j
    assert blocks(g).tobytes() == (Hc @ g).tobytes()
    A = rng.standard_normal((4, 80)) + 0j
    assert blocks.batch(A).tobytes() == (A @ Hc.T).tobytes()


def test_the_default_envs_h_is_read_at_about_half():
    import gymnasium as gym

    from sonar_env.envs import ENV_ID, register_envs

    register_envs()
    env = gym.make(ENV_ID)
    solver = env.unwrapped.sensor._solve.__self__  # the sensor's bound OMPSolver.solve
    assert 0.3 < solver.model.correlate.fraction < 0.55
    env.close()


@pytest.mark.parametrize("complex_", [False, True])
@pytest.mark.parametrize("atoms", [1, 2, 3, 6])  # 1 and 2 take the solver's scalar paths
def test_omp_on_a_banded_h_matches_the_textbook(complex_, atoms):
    H = _banded(np.complex128 if complex_ else np.float64, seed=4)
    rng = np.random.default_rng(5)
    f = np.zeros(H.shape[1], H.dtype)
    f[[3, 17, 41]] = [1.0, -0.7, 0.5]
    g = H @ f + 0.01 * rng.standard_normal(H.shape[0])
    solver = recon.OMPSolver(H, max_atoms=atoms, novelty=0.0)
    assert solver.model.correlate.blocks is not None  # the blocked path is under test
    got = solver.solve(g)
    coef, support = textbook_omp(H, g, max_atoms=atoms, novelty=0.0)
    assert got.support.size == atoms and np.array_equal(got.support, support)
    np.testing.assert_allclose(got.coef, coef, rtol=1e-9, atol=1e-12)
    batch = solver.solve(np.stack([g, 2 * g], axis=1))
    np.testing.assert_allclose(batch.coef[:, 0], got.coef, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("atoms", [1, 2, 3])
def test_single_precision_small_supports_match_the_textbook(atoms):
    # The sensor's case: complex64 H and signal, one to three atoms.
    H = _banded(np.complex64, seed=6)
    rng = np.random.default_rng(7)
    f = np.zeros(H.shape[1], np.complex64)
    f[[5, 22, 40]] = [1.0, 0.8j, -0.6]
    g = (H @ f + 0.01 * rng.standard_normal(H.shape[0])).astype(np.complex64)
    got = recon.OMPSolver(H, max_atoms=atoms, novelty=0.0).solve(g)
    coef, support = textbook_omp(H.astype(np.complex128), g.astype(np.complex128), atoms, 0.0)
    assert np.array_equal(got.support, support)
    np.testing.assert_allclose(got.coef, coef, rtol=1e-4, atol=1e-5)
