"""BASELINE ONLY: textbook OMP, the way it is usually written (and a test oracle).

Per call: normalise H's columns, then each iteration correlate the residual with every
column and re-solve least squares on the support with ``np.linalg.lstsq``. Same stop rules
as :class:`recon.OMPSolver`. Do not use it for real work: it is here to be beaten.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def textbook_omp(
    H: NDArray, g: NDArray, max_atoms: int = 10, novelty: float = 0.1
) -> tuple[NDArray, NDArray]:
    """Return (coef, sorted support) for one signal g (m,) by textbook OMP."""
    norms = np.linalg.norm(H, axis=0)
    Hn = H / norms
    gnorm = np.linalg.norm(g)
    coef = np.zeros(H.shape[1], np.result_type(H, g))
    if gnorm == 0:
        return coef, np.zeros(0, np.int64)
    r = g
    S: list[int] = []
    sol = np.zeros(0, coef.dtype)
    prev = 1.0
    for _ in range(max_atoms):
        c = np.abs(Hn.conj().T @ r)
        c[S] = -1.0
        trial = [*S, int(np.argmax(c))]
        f, *_ = np.linalg.lstsq(Hn[:, trial], g, rcond=None)
        r_new = g - Hn[:, trial] @ f
        norm = float(np.linalg.norm(r_new) / gnorm)
        if prev - norm < novelty:
            break
        S, sol, r, prev = trial, f, r_new, norm
        if norm <= 1e-12:
            break
    idx = np.asarray(S, np.int64)
    coef[idx] = sol / norms[idx]
    return coef, np.sort(idx)
