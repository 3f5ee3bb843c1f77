"""The thin SVD of H, cached per matrix: every Tikhonov lambda then costs O(n)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


class ThinSVD:
    """H = U diag(s) V^H with U (m, r), s (r,), V^H (r, n), r = min(m, n)."""

    def __init__(self, H: NDArray) -> None:
        U, s, Vh = np.linalg.svd(H, full_matrices=False)
        self.U, self.s, self.Vh = U, s, Vh
        self.Uh = np.ascontiguousarray(U.conj().T)
        self.m, self.n = H.shape

    @property
    def rank_tolerance(self) -> float:
        """Numpy's default pinv/matrix_rank cut-off."""
        return float(self.s[0] * max(self.m, self.n) * np.finfo(self.s.dtype).eps)

    @property
    def rank(self) -> int:
        """Numerical rank of H."""
        return int(np.count_nonzero(self.s > self.rank_tolerance))


def thin_svd(cache: dict[str, Any], H: NDArray) -> ThinSVD:
    """The cached :class:`ThinSVD` of H."""
    svd = cache.get("svd")
    if svd is None:
        svd = cache["svd"] = ThinSVD(H)
    return svd
