"""PINV: the least-squares image f = pinv(H) g (paper, equation 3)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from recon._matrix import measurement, unwrap
from recon._svd import thin_svd
from recon._validate import as_signal
from recon.reconstruction import Reconstruction, make_reconstruction
from recon.sensing import SensingMatrix


def pinv(H: SensingMatrix | NDArray, g: NDArray) -> Reconstruction:
    """Reconstruct with the Moore-Penrose pseudo-inverse (SVD cached per H).

    Args:
        H: A :class:`SensingMatrix` or an (m, n) array.
        g: One signal (m,) or a batch (m, B).

    Returns:
        The reconstruction; ``residual_norms`` holds the final ``||g - H f||``.

    Raises:
        ValueError: On bad input, or a rank-deficient H (use :func:`recon.tikhonov`).
    """
    matrix, grid, cache = unwrap(H)
    g2, single = as_signal(measurement(H, g), matrix.shape[0])
    svd = thin_svd(cache, matrix)
    if svd.rank < min(svd.m, svd.n):
        raise ValueError(
            f"H is rank-deficient (numerical rank {svd.rank} < {min(svd.m, svd.n)}): the "
            "pseudo-inverse amplifies noise without bound; use recon.tikhonov(H, g, lam='lcurve')"
        )
    beta = svd.Uh @ g2
    coef = svd.Vh.conj().T @ (beta / svd.s[:, None])
    res = np.linalg.norm(g2 - matrix @ coef, axis=0)
    return make_reconstruction(coef, single, grid, [res[b : b + 1] for b in range(res.size)])
