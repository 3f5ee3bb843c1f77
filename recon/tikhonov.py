"""TIKH: f = (H^H H + lam I)^-1 H^H g (paper, equation 6), lam fixed, by L-curve or by GCV.

Everything works from the thin SVD of H (cached per H), where the filter factors are
phi_i = s_i^2 / (s_i^2 + lam); the residual and solution norms of every lambda then cost
O(n), so sweeps are cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from recon._matrix import measurement, unwrap
from recon._svd import ThinSVD, thin_svd
from recon._validate import as_signal, check_positive
from recon.reconstruction import Reconstruction, make_reconstruction
from recon.sensing import SensingMatrix

#: Points of the default log-spaced lambda grid.
_N_LAMS = 200


@dataclass(frozen=True, eq=False)
class LCurve:
    """An L-curve sampled on a lambda grid (Hansen's corner criterion).

    Attributes:
        lams: The lambda grid, increasing.
        residual_norms: ``||H f_lam - g||`` per lambda.
        solution_norms: ``||f_lam||`` per lambda.
        curvature: Signed curvature of (log residual norm, log solution norm) per lambda;
            the corner is its largest interior local maximum.
        lam: The chosen lambda.
    """

    lams: NDArray[np.float64]
    residual_norms: NDArray[np.float64]
    solution_norms: NDArray[np.float64]
    curvature: NDArray[np.float64]
    lam: float


def default_lams(svd: ThinSVD, n: int = _N_LAMS) -> NDArray[np.float64]:
    """A log-spaced grid spanning H's squared singular values, with margin each side."""
    s2 = svd.s[svd.s > svd.rank_tolerance] ** 2
    lo = max(float(s2[-1]) * 1e-3, float(s2[0]) * 1e-14)
    return np.logspace(np.log10(lo), np.log10(float(s2[0]) * 1e2), n)


def _lams(svd: ThinSVD, lams: NDArray | None) -> NDArray[np.float64]:
    if lams is None:
        return default_lams(svd)
    out = np.asarray(lams, dtype=float)
    if out.ndim != 1 or out.size < 5 or not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise ValueError("lams must be a 1-D grid of at least 5 positive finite numbers")
    if np.any(np.diff(out) <= 0):
        raise ValueError("lams must be strictly increasing")
    return out


def _norms(
    svd: ThinSVD, beta: NDArray, perp2: float, lams: NDArray
) -> tuple[NDArray, NDArray, NDArray]:
    """Residual norms, solution norms and filter factors (lams x r) for one signal."""
    s2 = svd.s**2
    phi = s2 / (s2 + lams[:, None])
    b2 = beta.real**2 + beta.imag**2
    res2 = ((1.0 - phi) ** 2 * b2).sum(axis=1) + perp2
    sol2 = (phi**2 * b2 / np.where(svd.s > 0, s2, np.inf)).sum(axis=1)
    return np.sqrt(res2), np.sqrt(sol2), phi


def _project(svd: ThinSVD, g: NDArray) -> tuple[NDArray, float]:
    beta = svd.Uh @ g
    perp2 = max(float(np.vdot(g, g).real - np.vdot(beta, beta).real), 0.0)
    return beta, perp2


def _lcurve(svd: ThinSVD, g: NDArray, lams: NDArray) -> LCurve:
    beta, perp2 = _project(svd, g)
    rho, eta, _ = _norms(svd, beta, perp2, lams)
    if np.any(rho <= 0) or np.any(eta <= 0):
        raise ValueError("the L-curve is degenerate (zero residual or zero solution on the grid)")
    t = np.log(lams)
    x, y = np.log(rho), np.log(eta)
    dx, dy = np.gradient(x, t), np.gradient(y, t)
    ddx, ddy = np.gradient(dx, t), np.gradient(dy, t)
    # Positive at the corner: the curve turns counter-clockwise from its steep to its flat
    # branch as lambda grows. We MAXIMISE it (DeerLab PR 340 minimised it by mistake).
    kappa = (dx * ddy - ddx * dy) / np.maximum((dx**2 + dy**2) ** 1.5, np.finfo(float).tiny)
    inner = np.arange(2, lams.size - 2)  # gradients are one-sided at the ends: skip them
    peaks = inner[
        (kappa[inner] > kappa[inner - 1]) & (kappa[inner] >= kappa[inner + 1]) & (kappa[inner] > 0)
    ]
    if peaks.size == 0:
        # A "corner" on the grid's edge is no corner (Spinach PR 191): refuse it.
        raise ValueError(
            "the L-curve has no interior corner on this lambda grid; widen lams, or use lam='gcv' "
            "or a fixed lam (noise-free data often has no corner)"
        )
    best = peaks[np.argmax(kappa[peaks])]
    return LCurve(lams, rho, eta, kappa, float(lams[best]))


def lcurve(H: SensingMatrix | NDArray, g: NDArray, lams: NDArray | None = None) -> LCurve:
    """Sample the Tikhonov L-curve of one signal and pick its corner by maximum curvature.

    Args:
        H: A :class:`SensingMatrix` or an (m, n) array.
        g: One signal (m,).
        lams: Increasing positive lambda grid (log-spaced is best); default spans H's
            squared singular values.

    Returns:
        The sampled :class:`LCurve` with the chosen lambda.

    Raises:
        ValueError: On bad input, or when the curvature has no interior maximum.
    """
    svd, g1 = _one_signal(H, g, "lcurve")
    return _lcurve(svd, g1, _lams(svd, lams))


def _one_signal(H: SensingMatrix | NDArray, g: NDArray, name: str) -> tuple[ThinSVD, NDArray]:
    """H's cached thin SVD and one signal g (m,), for the lambda-choosing rules."""
    matrix, _, cache = unwrap(H)
    g2, single = as_signal(measurement(H, g), matrix.shape[0])
    if not single:
        raise ValueError(
            f"g must be one signal of shape ({matrix.shape[0]},) for {name}, got {g2.shape}"
        )
    return thin_svd(cache, matrix), g2[:, 0]


def gcv(
    H: SensingMatrix | NDArray, g: NDArray, lams: NDArray | None = None
) -> tuple[NDArray, float]:
    """Generalised cross-validation G(lam) = ||H f - g||^2 / (m - sum phi_i)^2 of one signal.

    Returns:
        ``(G values on the grid, the minimising lambda)``.

    A minimum on the grid's lower edge means the data need (almost) no regularisation
    (a well-conditioned H); it is returned as is, unlike an L-curve corner on the edge.

    Raises:
        ValueError: On bad input.
    """
    svd, g1 = _one_signal(H, g, "gcv")
    grid = _lams(svd, lams)
    beta, perp2 = _project(svd, g1)
    rho, _, phi = _norms(svd, beta, perp2, grid)
    values = rho**2 / (svd.m - phi.sum(axis=1)) ** 2
    return values, float(grid[int(np.argmin(values))])


def tikhonov(
    H: SensingMatrix | NDArray,
    g: NDArray,
    lam: float | Literal["lcurve", "gcv"] = "lcurve",
    lams: NDArray | None = None,
) -> Reconstruction:
    """Reconstruct with Tikhonov regularisation.

    Args:
        H: A :class:`SensingMatrix` or an (m, n) array.
        g: One signal (m,) or a batch (m, B).
        lam: A positive number, "lcurve" (maximum curvature) or "gcv"; for a batch the
            rule picks one lambda per column.
        lams: The grid searched by "lcurve"/"gcv" (default: spans H's squared singular
            values).

    Returns:
        The reconstruction with ``lam`` set (an array of shape (B,) for a chosen batch).

    Raises:
        ValueError: On bad input or a non-positive lambda.
    """
    matrix, grid, cache = unwrap(H)
    g2, single = as_signal(measurement(H, g), matrix.shape[0])
    svd = thin_svd(cache, matrix)
    B = g2.shape[1]
    if isinstance(lam, str):
        if lam not in ("lcurve", "gcv"):
            raise ValueError(f"lam must be a positive number, 'lcurve' or 'gcv', got {lam!r}")
        lam_grid = _lams(svd, lams)
        chosen = np.empty(B)
        for b in range(B):  # one corner search per signal: each is O(len(lams) * n)
            if lam == "lcurve":
                chosen[b] = _lcurve(svd, g2[:, b], lam_grid).lam
            else:
                chosen[b] = gcv(matrix, g2[:, b], lam_grid)[1]
    else:
        chosen = np.full(B, check_positive(lam, "lam"))
    beta = svd.Uh @ g2
    filt = svd.s[:, None] / (svd.s[:, None] ** 2 + chosen[None, :])
    coef = svd.Vh.conj().T @ (filt * beta)
    res = np.linalg.norm(g2 - matrix @ coef, axis=0)
    lam_out: float | NDArray[np.float64] = (
        float(chosen[0]) if single or not isinstance(lam, str) else chosen
    )
    return make_reconstruction(coef, single, grid, [res[b : b + 1] for b in range(B)], lam=lam_out)
