"""FISTA (Beck & Teboulle 2009) for the l1-regularised least squares behind equation 7.

The paper states the problem as min ||f||_1 subject to ||g - H f|| <= eps; FISTA solves its
Lagrangian form min_f 0.5 ||g - H f||^2 + lam ||f||_1, for real or complex f.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from recon._matrix import measurement, unwrap
from recon._svd import thin_svd
from recon._validate import as_signal, check_positive
from recon.reconstruction import Reconstruction, make_reconstruction
from recon.sensing import SensingMatrix


def soft_threshold(x: NDArray, t: float) -> NDArray:
    """Shrink magnitudes by ``t`` keeping phases: complex-safe ``sign(x) max(|x| - t, 0)``."""
    mag = np.abs(x)
    return x * (np.maximum(mag - t, 0.0) / np.where(mag > 0, mag, 1.0))


def fista(
    H: SensingMatrix | NDArray,
    g: NDArray,
    lam: float = 0.1,
    max_iter: int = 500,
    tol: float = 1e-6,
) -> Reconstruction:
    """Solve min_f 0.5 ||g - H f||^2 + lam ||f||_1 by FISTA with a fixed 1/L step.

    Args:
        H: A :class:`SensingMatrix` or an (m, n) array.
        g: One signal (m,) or a batch (m, B) (the batch iterates together).
        lam: The l1 weight, > 0.
        max_iter: Most iterations.
        tol: Stop when ``||f_k - f_{k-1}|| <= tol * max(||f_k||, 1e-30)`` for every column.

    Returns:
        The reconstruction; ``residual_norms`` is the per-iteration history.

    Raises:
        ValueError: On bad input or non-positive lam, max_iter or tol.
    """
    matrix, grid, cache = unwrap(H)
    g2, single = as_signal(measurement(H, g), matrix.shape[0])
    lam = check_positive(lam, "lam")
    tol = check_positive(tol, "tol")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter}")
    step = 1.0 / float(thin_svd(cache, matrix).s[0]) ** 2  # 1 / Lipschitz constant of the gradient
    Hh = matrix.conj().T
    dtype = np.result_type(matrix, g2)
    f = np.zeros((matrix.shape[1], g2.shape[1]), dtype)
    y, t = f, 1.0
    hist = [np.linalg.norm(g2, axis=0)]
    for _ in range(int(max_iter)):
        f_new = soft_threshold(y - step * (Hh @ (matrix @ y - g2)), step * lam)
        t_new = (1.0 + np.sqrt(1.0 + 4.0 * t * t)) / 2.0
        y = f_new + ((t - 1.0) / t_new) * (f_new - f)
        change = np.linalg.norm(f_new - f, axis=0)
        f, t = f_new, t_new
        hist.append(np.linalg.norm(g2 - matrix @ f, axis=0))
        if np.all(change <= tol * np.maximum(np.linalg.norm(f, axis=0), 1e-30)):
            break
    h = np.stack(hist, axis=1)
    return make_reconstruction(f, single, grid, [h[b] for b in range(h.shape[0])], lam=lam)
