"""The result every solver returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from recon.grid import RoiGrid


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A reconstructed image f of g = H f + e.

    Attributes:
        image: ``|coef|`` on the grid, shape (rows, cols) or (rows, cols, B) for a batch;
            (n,) or (n, B) when the solver was given a plain array H.
        support: Sorted indices of the nonzero coefficients (a list of them for a batch).
        coef: Coefficients solving the original (unnormalised) H, shape (n,) or (n, B).
        residual_norms: ``||g - H coef||`` history: one entry per iteration for greedy and
            iterative solvers (entry 0 is ``||g||``), a single final value otherwise; for a
            batch a list of per-column histories.
        lam: The regularisation parameter used (chosen, for "lcurve"/"gcv"), or None;
            for a batch with a per-column choice, an array of shape (B,).
    """

    image: NDArray[np.float64]
    support: NDArray[np.int64] | list[NDArray[np.int64]]
    coef: NDArray
    residual_norms: NDArray[np.float64] | list[NDArray[np.float64]]
    lam: float | NDArray[np.float64] | None = None


def make_reconstruction(
    coef: NDArray,
    single: bool,
    grid: RoiGrid | None,
    residual_norms: list[NDArray[np.float64]],
    support: list[NDArray[np.int64]] | None = None,
    lam: float | NDArray[np.float64] | None = None,
) -> Reconstruction:
    """Package an (n, B) coefficient array as a :class:`Reconstruction`."""
    if support is None:
        support = [np.flatnonzero(coef[:, b]) for b in range(coef.shape[1])]
    image = np.abs(coef)
    if grid is not None:
        image = image.reshape(grid.rows, grid.cols, coef.shape[1])
    if single:
        return Reconstruction(image[..., 0], support[0], coef[:, 0], residual_norms[0], lam)
    return Reconstruction(image, support, coef, residual_norms, lam)
