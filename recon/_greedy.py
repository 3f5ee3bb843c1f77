"""Batch-OMP core shared by OMP and OLS (Rubinstein, Zibulevsky & Elad 2008).

Columns are normalised once and G = Hn^H Hn precomputed. Per signal there is one
correlation alpha0 = Hn^H g (by column blocks that skip H's zero rows: recon._blocks); each
iteration then works on rows of G. With G_SS = L L^H,
we keep W = L^-1 G[S, :] (one new row per admitted atom: the Cholesky update; W[:, S] is
L^H itself). The new atom k has w = W[:, k], d^2 = 1 - ||w||^2 and z_t = alpha_k / d,
where alpha = Hn^H r = alpha0 - W^H z. The squared residual norm is ||g||^2 - ||z||^2, so
each admission lowers it by |z_t|^2 and the novelty rule costs nothing; the coefficients
come once at the end from L^H gamma = z.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import get_lapack_funcs

from recon._blocks import ColumnBlocks
from recon._matrix import unwrap
from recon._validate import check_max_atoms, check_novelty
from recon.grid import RoiGrid
from recon.reconstruction import Reconstruction, make_reconstruction
from recon.sensing import SensingMatrix

Criterion = Literal["omp", "ols"]

#: An atom whose component orthogonal to the support has a squared norm below this (of 1)
#: is numerically dependent on it: admitting it would make G_SS singular, so we stop.
DEPENDENT_ATOM = 1e-10
#: A normalised residual norm below this counts as zero: nothing is left to explain. The
#: closed-form ||g||^2 - ||z||^2 loses digits to cancellation (its floor is ~1e-8), so the
#: cut sits well above that floor and well below any real measurement's noise.
ZERO_RESIDUAL = 1e-6
#: Two unit columns with |<h_i, h_j>| above this are duplicates (or one is a multiple).
DUPLICATE_COLUMNS = 1.0 - 1e-10


class GramModel:
    """Normalised columns and their Gram matrix, computed once per H.

    Raises:
        ValueError: If H has a zero column or two collinear (duplicate) columns.
    """

    def __init__(self, H: NDArray) -> None:
        norms = np.linalg.norm(H, axis=0)
        zero = np.flatnonzero(norms == 0)
        if zero.size:
            raise ValueError(
                f"H has {zero.size} zero columns (first {zero[:5].tolist()}): cells H cannot "
                "see; shrink the ROI to what the rig hears, or drop those columns"
            )
        Hn = H / norms
        self.norms = norms
        self.n = H.shape[1]
        # (n, m): the correlation is one matrix product; conjugate once, here.
        self.Hc = np.ascontiguousarray(Hn.conj().T)
        G = self.Hc @ Hn
        G[np.diag_indices(self.n)] = 1.0
        off = np.abs(G) - np.eye(self.n)
        dup = np.argwhere(np.triu(off, 1) > DUPLICATE_COLUMNS)
        if dup.size:
            raise ValueError(
                f"H has duplicate (collinear) columns {dup[:5].tolist()}: H is rank-deficient and "
                "greedy solvers cannot tell those cells apart; merge or drop one of each pair"
            )
        self.G = G
        # alpha0 = Hn^H g, reading only the rows each block of columns is non-zero on.
        self.correlate = ColumnBlocks(self.Hc)


def gram_model(cache: dict[str, Any], H: NDArray) -> GramModel:
    """The cached :class:`GramModel` of H."""
    model = cache.get("gram")
    if model is None:
        model = cache["gram"] = GramModel(H)
    return model


#: The component dtype of each complex dtype (by its type character).
_COMPONENT: dict[str, np.dtype[Any]] = {
    "F": np.dtype(np.float32),
    "D": np.dtype(np.float64),
    "G": np.dtype(np.longdouble),
}


@lru_cache(maxsize=4)
def _trtrs(dtype: np.dtype) -> Any:
    return get_lapack_funcs("trtrs", dtype=dtype)


def _sq_norms(g: NDArray) -> NDArray[np.float64]:
    """Squared norm of every column of an (m, B) array."""
    gt = g.T
    if gt.flags.c_contiguous:
        # The env's (B, m) batch seen as (m, B): one contiguous pass over (re, im) pairs.
        flat = gt.view(gt.real.dtype) if g.dtype.kind == "c" else gt
        return np.einsum("ij,ij->i", flat, flat)
    if g.dtype.kind == "c":
        gr = g.real
        gi = g.imag
        return np.einsum("ij,ij->j", gr, gr) + np.einsum("ij,ij->j", gi, gi)
    return np.einsum("ij,ij->j", g, g)


class GreedySolver:
    """Greedy sparse solver (OMP or OLS) with the paper's two stop rules.

    Args:
        H: The sensing matrix (a :class:`SensingMatrix` or an (m, n) array).
        max_atoms: Most atoms admitted (the paper: 10).
        novelty: Stop when the normalised residual norm drops by less than this; the atom
            that brought too little novelty is not kept. 0 runs ``max_atoms`` iterations.
        criterion: "omp" (largest correlation) or "ols" (largest residual reduction).

    Raises:
        ValueError: On bad arguments or a zero or duplicate column in H.
    """

    def __init__(
        self,
        H: SensingMatrix | NDArray,
        max_atoms: int = 10,
        novelty: float = 0.1,
        criterion: Criterion = "omp",
    ) -> None:
        # Only a SensingMatrix is kept (for transform): a plain array must stay collectable,
        # or its cache entry (which holds this solver) would keep it alive forever.
        self._sensing = H if isinstance(H, SensingMatrix) else None
        matrix, grid, cache = unwrap(H)
        self.m, self.n = matrix.shape
        self.max_atoms = check_max_atoms(max_atoms, self.n)
        self.novelty = check_novelty(novelty)
        if criterion not in ("omp", "ols"):
            raise ValueError(f"criterion must be 'omp' or 'ols', got {criterion!r}")
        self.criterion: Criterion = criterion
        self.grid: RoiGrid | None = grid
        self.model = gram_model(cache, matrix)
        # Raw length of a transformed SensingMatrix (0 otherwise): see recon._matrix.measurement.
        self._raw_length = (
            H.raw_length if self._sensing is not None and H.representation != "raw" else 0  # type: ignore[union-attr]
        )
        # solve() takes a signal of H's own dtype as it is, unless that dtype could also be
        # a raw capture's: a real H that is transformed (analytic and baseband H never are).
        self._dtype = self.model.Hc.dtype
        self._direct = not self._raw_length or self._dtype.kind == "c"

    def solve(self, g: NDArray) -> Reconstruction:
        """Reconstruct one signal (m,) or a batch (m, B), vectorised over the batch.

        A real ``g`` given with an analytic or baseband :class:`SensingMatrix` is taken as
        raw and passed through ``H.transform`` first.

        Raises:
            ValueError: If ``g`` has the wrong shape or holds NaN or inf.
        """
        a = g if isinstance(g, np.ndarray) else np.asarray(g)
        if a.ndim == 1 and self._direct and a.dtype == self._dtype and a.shape[0] == self.m:
            # A sensor's every-step call: one signal already in H's precision. That dtype
            # can never be a raw capture (see __init__), so the checks below would pass.
            return self._solve_signal(a)
        if self._sensing is not None and self._raw_length and a.ndim in (1, 2):
            if a.dtype.kind != "c" and a.shape[0] == self._raw_length:
                a = self._sensing.transform(a)
        if a.ndim not in (1, 2) or a.shape[0] != self.m or (a.ndim == 2 and a.shape[1] == 0):
            raise ValueError(
                f"g must have shape ({self.m},) or ({self.m}, B) to match H, got {a.shape}"
            )
        if a.dtype.kind not in "fc":
            a = a.astype(np.float64)
        if a.ndim == 1:
            return self._solve_signal(a)
        gg_b = _sq_norms(a)
        if not np.isfinite(gg_b).all():
            bad = np.flatnonzero(~np.isfinite(gg_b)).tolist()[:5]
            raise ValueError(
                f"g holds NaN or inf in batch columns {bad}; every sample must be finite"
            )
        coef, supports, hists = self._solve_batch(self.model.correlate.batch(a.T), gg_b)
        return make_reconstruction(coef, False, self.grid, hists, supports)

    def _solve_signal(self, a: NDArray) -> Reconstruction:
        """:meth:`solve` for one (m,) float or complex signal whose shape is checked."""
        gg = float(np.vdot(a, a).real)
        if not math.isfinite(gg):  # NaN or inf anywhere in g makes its norm non-finite
            raise ValueError(
                "g holds NaN or inf (or values whose squares overflow); every sample of "
                "the measurement must be finite"
            )
        coef, support, hist = self._solve_one(self.model.correlate(a), gg)
        # What make_reconstruction builds for a batch of one, without the (n, 1) detour.
        image = np.abs(coef)
        if self.grid is not None:
            image = image.reshape(self.grid.rows, self.grid.cols)
        return Reconstruction(image, support, coef, hist)

    def _solve_one(self, alpha0: NDArray, gg: float) -> tuple[NDArray, NDArray, NDArray]:
        """Batch-OMP/OLS of one signal from its correlation ``alpha0`` (updated in place)."""
        n, K, G = self.n, self.max_atoms, self.model.G
        dtype = G.dtype if alpha0.dtype == G.dtype else np.result_type(alpha0.dtype, G.dtype)
        if gg == 0.0:
            return np.zeros(n, dtype), np.zeros(0, np.int64), np.zeros(1)
        ols = self.criterion == "ols"
        novelty = self.novelty
        gnorm = gg**0.5
        # Rows/entries below t are the only ones ever read, so they need no zeroing; one
        # allocation holds both (K <= n).
        buf = np.empty((K + 1, n), dtype)
        W = buf[:K]  # W = Linv G[S, :]; W[:, S] is L^H
        z = buf[K, :K]
        S: list[int] = []
        hist = [gnorm]
        # H^H r, kept as alpha0 - W^H z; alpha0 is this call's own array (see callers).
        alpha = alpha0 if alpha0.dtype == dtype else alpha0.astype(dtype)
        rr, prev = gg, 1.0
        proj = np.zeros(n) if ols else None  # OLS: ||P_S h_j||^2 = column norms of W
        real = _COMPONENT.get(dtype.char)  # None for a real dtype
        for t in range(K):
            if proj is not None:
                score = (alpha.real**2 + alpha.imag**2) / np.maximum(1.0 - proj, DEPENDENT_ATOM)
                score[S] = -1.0
            else:
                # No mask needed: r is orthogonal to the support, so alpha[S] is ~0 and a
                # chosen atom could win again only with r ~ 0, which the d2 test stops.
                score = np.abs(alpha)
            k = int(score.argmax())
            if t == 1:
                # w = Linv G[S, k] has one entry: a scalar, not a slice and a vdot.
                w1 = W[0, k]
                d2 = 1.0 - float(w1.real * w1.real + w1.imag * w1.imag)
                if d2 <= DEPENDENT_ATOM:
                    break
                d = d2**0.5
            elif t:
                w = W[:t, k]  # Linv G[S, k]
                d2 = 1.0 - float(np.vdot(w, w).real)
                if d2 <= DEPENDENT_ATOM:
                    break
                d = d2**0.5
            else:
                d = 1.0  # the first atom is a unit column: d2 = 1 - 0 exactly
            zt = alpha.item(k) / d  # q_t^H g = h_k^H r / d (Gram-Schmidt)
            rr_new = rr - (zt.real**2 + zt.imag**2)
            norm_new = max(rr_new, 0.0) ** 0.5 / gnorm
            if prev - norm_new < novelty:
                break  # paper, Algorithm 1: the low-novelty atom is not kept
            if t:
                wt = W[t]
                # wt = (G[k] - w^H W[:t]) / d, written straight into W's row t.
                if t == 1:
                    np.multiply(W[0], w1.conjugate(), out=wt)
                else:
                    np.matmul(w.conj(), W[:t], out=wt)
                np.subtract(G[k], wt, out=wt)
                if real is None:
                    np.divide(wt, d, out=wt)
                else:
                    # numpy divides a complex by a real d as (re + im * 0) * (1 / d), with
                    # 1 / d rounded to the component precision (Smith's method with a zero
                    # imaginary part): scaling both components by that reciprocal gives the
                    # same numbers (an exact zero may keep its sign where numpy's would be
                    # +0, which nothing downstream can see) at a third of the loop's cost.
                    wf = wt.view(real)
                    np.multiply(wf, real.type(1.0) / real.type(d), out=wf)
            else:
                # G[k] / 1.0 is G[k] bit for bit; wt stays in G's dtype, as the update of
                # alpha below must be when alpha0 is wider (a complex128 g with complex64 H).
                wt = G[k]
                W[0] = wt
            z[t] = zt
            S.append(k)
            rr, prev = rr_new, norm_new
            hist.append(max(rr_new, 0.0) ** 0.5)
            if norm_new <= ZERO_RESIDUAL:
                break  # nothing left to explain (and the next drop would divide 0 by 0)
            step = np.conjugate(wt)  # a new array (wt.conj() of a real wt is wt itself)
            step *= zt
            alpha -= step
            alpha[k] = 0.0  # exactly, rather than to rounding
            if proj is not None:
                proj += wt.real**2 + wt.imag**2
        t = len(S)
        coef = np.zeros(n, dtype)
        if t == 1:
            # L^H = [W[0, k]] = [G[k, k]] = [1] exactly, so gamma = z[0] (what trtrs returns
            # too); numpy's scalar division rounds as its array loop does.
            coef[S[0]] = z[0] / self.model.norms[S[0]]
            return coef, np.array(S, np.int64), np.asarray(hist)
        if not t:
            return coef, np.zeros(0, np.int64), np.asarray(hist)
        if t == 2:
            # Back substitution of the 2 x 2 L^H in the solver's precision (scalars, as the
            # batch does it), not a LAPACK call: two atoms is the sensor's commonest case.
            k0, k1 = S
            g1 = z[1] / W[1, k1]
            g0 = (z[0] - W[0, k1] * g1) / W[0, k0]
            norms = self.model.norms
            coef[k0] = g0 / norms[k0]
            coef[k1] = g1 / norms[k1]
            return coef, np.array(sorted(S), np.int64), np.asarray(hist)
        idx = np.array(S, np.int64)
        # L^H gamma = z with L^H = W[:t, S] upper triangular: LAPACK trtrs, no overhead.
        gamma, info = _trtrs(W.dtype)(W[:t, idx], z[:t], lower=0)
        if info != 0:
            raise ValueError(f"the selected atoms {S} of H are numerically singular")
        coef[idx] = gamma / self.model.norms[idx]
        return coef, np.array(sorted(S), np.int64), np.asarray(hist)

    def _solve_batch(
        self, alpha0: NDArray, gg: NDArray[np.float64]
    ) -> tuple[NDArray, list[NDArray], list[NDArray]]:
        # Every active column admits one atom per iteration, so all share the count t;
        # stopped columns simply leave the active index set.
        B, n, K = alpha0.shape[0], self.n, self.max_atoms
        G = self.model.G
        dtype = np.result_type(alpha0.dtype, G.dtype)
        ols = self.criterion == "ols"
        gnorm = np.sqrt(gg)
        W = np.zeros((B, K, n), dtype)
        z = np.zeros((B, K), dtype)
        S = np.zeros((B, K), np.int64)
        count = np.zeros(B, np.int64)
        hist = np.zeros((B, K + 1))
        hist[:, 0] = gnorm
        rr = gg.copy()
        prev = np.ones(B)
        alpha = alpha0.astype(dtype, copy=True)
        proj = np.zeros((B, n))
        taken = np.zeros((B, n), bool)
        active = np.flatnonzero(gg > 0)
        for t in range(K):
            if active.size == 0:
                break
            ar = np.arange(active.size)
            a_alpha = alpha[active]
            if ols:
                score = (a_alpha.real**2 + a_alpha.imag**2) / np.maximum(
                    1.0 - proj[active], DEPENDENT_ATOM
                )
            else:
                score = np.abs(a_alpha)
            score[taken[active]] = -1.0
            k = score.argmax(axis=1)
            Wa = W[active, :t]  # (A, t, n)
            w = Wa[ar, :, k]  # (A, t): Linv G[S, k]
            d2 = 1.0 - (w.real**2 + w.imag**2).sum(axis=1)
            ok = d2 > DEPENDENT_ATOM
            d = np.sqrt(np.where(ok, d2, 1.0))
            zt = a_alpha[ar, k] / d
            rr_new = rr[active] - (zt.real**2 + zt.imag**2)
            norm_new = np.sqrt(np.maximum(rr_new, 0.0)) / gnorm[active]
            keep = ok & (prev[active] - norm_new >= self.novelty)
            kept = active[keep]
            kk, dk, zk = k[keep], d[keep], zt[keep]
            wt = (G[kk] - np.einsum("ai,ain->an", w[keep].conj(), Wa[keep])) / dk[:, None]
            W[kept, t] = wt
            z[kept, t] = zk
            S[kept, t] = kk
            taken[kept, kk] = True
            count[kept] = t + 1
            rr[kept] = rr_new[keep]
            prev[kept] = norm_new[keep]
            hist[kept, t + 1] = np.sqrt(np.maximum(rr_new[keep], 0.0))
            alpha[kept] = a_alpha[keep] - wt.conj() * zk[:, None]
            if ols:
                proj[kept] += wt.real**2 + wt.imag**2
            active = kept[norm_new[keep] > ZERO_RESIDUAL]
        # L^H gamma = z with L^H = W[:, S] upper triangular: back substitution vectorised
        # over the batch; unused atoms have z = 0 and a unit diagonal, so gamma = 0 there.
        used = np.arange(K) < count[:, None]
        n_used = int(count.max(initial=0))
        gamma = np.zeros((B, K), dtype)
        rows_b = np.arange(B)
        for i in range(n_used - 1, -1, -1):
            Ui = W[rows_b[:, None], i, S[:, i + 1 : n_used]]  # (B, n_used - i - 1)
            acc = z[:, i] - np.einsum("bj,bj->b", Ui, gamma[:, i + 1 : n_used])
            diag = W[rows_b, i, S[:, i]]
            gamma[:, i] = np.where(used[:, i], acc / np.where(used[:, i], diag, 1.0), 0.0)
        coefT = np.zeros((B, n), dtype)
        rows = np.broadcast_to(np.arange(B)[:, None], (B, K))
        coefT[rows[used], S[used]] = gamma[used] / self.model.norms[S[used]]
        ordered = np.sort(np.where(used, S, n), axis=1)
        supports = [ordered[b, : count[b]] for b in range(B)]
        hists = [hist[b, : count[b] + 1] for b in range(B)]
        return coefT.T, supports, hists


def cached_solver(
    H: SensingMatrix | NDArray, max_atoms: int, novelty: float, criterion: Criterion
) -> GreedySolver:
    """A solver for H from H's cache, built on first use (the Gram matrix is shared)."""
    _, _, cache = unwrap(H)
    key = f"greedy:{criterion}:{max_atoms}:{novelty!r}"
    solver = cache.get(key)
    if solver is None:  # the cache belongs to this very H, so a hit is this H's solver
        solver = cache[key] = GreedySolver(H, max_atoms, novelty, criterion)
    return solver
