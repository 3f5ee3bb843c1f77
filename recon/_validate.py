"""Argument checks shared by the solvers: one place that says what is wrong and how to fix it."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def as_matrix(H: object, name: str = "H") -> NDArray:
    """Return ``H`` as a finite, non-empty 2-D float or complex array.

    Raises:
        ValueError: If ``H`` is not 2-D, is empty, or holds NaN or inf.
    """
    a = np.asarray(H)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix (m x n), got an array of shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape}); it needs at least one row and column")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.complexfloating)):
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"{name} must hold real or complex numbers, got dtype {a.dtype}")
        a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise ValueError(
            f"{name} holds NaN or inf; every entry of the sensing matrix must be finite"
        )
    return a


def as_signal(g: object, m: int, name: str = "g") -> tuple[NDArray, bool]:
    """Return ``g`` as a finite (m, B) array and whether it was a single (m,) signal.

    Raises:
        ValueError: If ``g`` has the wrong shape or holds NaN or inf.
    """
    a = np.asarray(g)
    if a.ndim not in (1, 2) or a.shape[0] != m:
        raise ValueError(
            f"{name} must have shape ({m},) or ({m}, B) to match H's {m} rows, got {a.shape}"
        )
    if a.ndim == 2 and a.shape[1] == 0:
        raise ValueError(f"{name} is an empty batch (shape {a.shape}); give at least one column")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.complexfloating)):
        a = a.astype(np.float64)
    if not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1))
        raise ValueError(
            f"{name} holds NaN or inf (first bad row {int(bad[0])}); clean the capture"
        )
    single = a.ndim == 1
    return (a[:, None] if single else a), single


def check_max_atoms(max_atoms: int, n: int) -> int:
    """Validate ``max_atoms`` against the number of columns ``n``."""
    if int(max_atoms) != max_atoms or not 1 <= max_atoms <= n:
        raise ValueError(
            f"max_atoms must be an integer in [1, {n}] (H has {n} columns), got {max_atoms}"
        )
    return int(max_atoms)


def check_novelty(novelty: float) -> float:
    """Validate the novelty threshold (a drop of the normalised residual norm)."""
    if not (np.isfinite(novelty) and novelty >= 0):
        raise ValueError(f"novelty must be a finite number >= 0, got {novelty}")
    return float(novelty)


def check_positive(value: float, name: str) -> float:
    """Validate a strictly positive finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v
