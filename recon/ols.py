"""Orthogonal least squares (Chen, Billings & Luo 1989): the paper's future work."""

from __future__ import annotations

from numpy.typing import NDArray

from recon._greedy import GreedySolver, cached_solver
from recon.reconstruction import Reconstruction
from recon.sensing import SensingMatrix


class OLSSolver(GreedySolver):
    """Reusable OLS for one H, with OMP's stop rules (see :class:`recon.OMPSolver`).

    OLS admits the atom that lowers the residual most: the largest
    ``|h_j^H r|^2 / ||P_S^perp h_j||^2``, the squared projection norms kept up to date from
    G's rows, so it runs on the same Gram/Cholesky machinery as Batch-OMP.

    Args:
        H: A :class:`SensingMatrix` or an (m, n) array.
        max_atoms: Most atoms admitted, 1..n.
        novelty: Least drop of the normalised residual norm, >= 0.

    Raises:
        ValueError: On bad arguments, or a zero or duplicate column in H.
    """

    def __init__(
        self, H: SensingMatrix | NDArray, max_atoms: int = 10, novelty: float = 0.1
    ) -> None:
        super().__init__(H, max_atoms, novelty, "ols")


def ols(
    H: SensingMatrix | NDArray, g: NDArray, max_atoms: int = 10, novelty: float = 0.1
) -> Reconstruction:
    """Reconstruct with orthogonal least squares; g is (m,) or (m, B).

    Raises:
        ValueError: On bad input (shapes, NaN or inf, arguments, zero/duplicate columns).
    """
    return cached_solver(H, max_atoms, novelty, "ols").solve(g)
