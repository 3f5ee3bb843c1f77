"""Orthogonal matching pursuit (Tropp & Gilbert 2007), the paper's Algorithm 1, as Batch-OMP."""

from __future__ import annotations

from numpy.typing import NDArray

from recon._greedy import GreedySolver, cached_solver
from recon.reconstruction import Reconstruction
from recon.sensing import SensingMatrix


class OMPSolver(GreedySolver):
    """Reusable OMP for one H: the Gram matrix is computed once, then ``solve(g)`` is cheap.

    Stop rules (paper, Algorithm 1): at most ``max_atoms`` atoms; and, with g and the
    columns normalised, stop when the residual norm drops by less than ``novelty`` from
    one iteration to the next; the atom that brought too little novelty is not kept.
    ``novelty=0`` runs exactly ``max_atoms`` iterations, except that it also stops once the
    residual is below 1e-6 of ||g|| (nothing is left to explain, and the closed-form
    residual update cannot resolve less) or when the next atom is linearly dependent on
    the support (G_SS would be singular).

    Args:
        H: A :class:`SensingMatrix` or an (m, n) real or complex array.
        max_atoms: Most atoms admitted, 1..n (the paper: 10).
        novelty: Least drop of the normalised residual norm, >= 0 (paper: 0.03 real,
            0.1 complex).

    Raises:
        ValueError: On bad arguments, or a zero or duplicate column in H.
    """

    def __init__(
        self, H: SensingMatrix | NDArray, max_atoms: int = 10, novelty: float = 0.1
    ) -> None:
        super().__init__(H, max_atoms, novelty, "omp")


def omp(
    H: SensingMatrix | NDArray, g: NDArray, max_atoms: int = 10, novelty: float = 0.1
) -> Reconstruction:
    """Reconstruct with OMP; see :class:`OMPSolver` for the stop rules.

    The solver (its Gram matrix) is cached on H, so repeated calls cost one correlation
    and a few small operations per signal.

    Args:
        H: A :class:`SensingMatrix` or an (m, n) array.
        g: One signal (m,) or a batch (m, B); a raw real g given with an analytic or
            baseband SensingMatrix is transformed first.
        max_atoms: Most atoms admitted, 1..n.
        novelty: Least drop of the normalised residual norm, >= 0.

    Returns:
        The reconstruction; ``coef`` solves the original (unnormalised) H.

    Raises:
        ValueError: On bad input (shapes, NaN or inf, arguments, zero/duplicate columns).
    """
    return cached_solver(H, max_atoms, novelty, "omp").solve(g)
