"""Unwrap a SensingMatrix or plain array H, and a per-matrix cache for factorisations."""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

from recon._validate import as_matrix
from recon.grid import RoiGrid
from recon.sensing import SensingMatrix

# Plain arrays: id -> (weakref to the array, fingerprint, cache). The weakref proves the id
# was not recycled; the fingerprint catches most in-place edits (a SensingMatrix's H is
# read-only, so it needs neither).
_ARRAY_CACHES: dict[int, tuple[weakref.ref[Any], tuple[Any, ...], dict[str, Any]]] = {}
_MAX_ARRAYS = 32


def _fingerprint(a: NDArray) -> tuple[Any, ...]:
    flat = a.reshape(-1, order="A")  # a view: only contiguous arrays are cached
    sample = flat[:: max(1, flat.size // 61)]
    return (a.shape, a.dtype.str, a.ctypes.data, sample.tobytes())


def unwrap(H: SensingMatrix | NDArray) -> tuple[NDArray, RoiGrid | None, dict[str, Any]]:
    """Return (matrix, grid or None, cache dict) for a SensingMatrix or a plain array.

    Raises:
        ValueError: If a plain H is not a finite, non-empty 2-D matrix.
    """
    if isinstance(H, SensingMatrix):
        return H.H, H.grid, H.cache
    cacheable = isinstance(H, np.ndarray) and (H.flags.c_contiguous or H.flags.f_contiguous)
    if cacheable:
        hit = _ARRAY_CACHES.get(id(H))
        # A hit was validated when it was stored: skip the O(m n) finiteness check.
        if hit is not None and hit[0]() is H and hit[1] == _fingerprint(H):
            return H, None, hit[2]
    a = as_matrix(H)
    if not cacheable or a is not H:  # a converted copy cannot be recognised later
        return a, None, {}
    if len(_ARRAY_CACHES) >= _MAX_ARRAYS:
        del _ARRAY_CACHES[next(iter(_ARRAY_CACHES))]  # the oldest entry
    cache: dict[str, Any] = {}
    key = id(a)

    def forget(ref: weakref.ref[Any]) -> None:
        # Free the factorisations with the array; the id may already serve a new array.
        entry = _ARRAY_CACHES.get(key)
        if entry is not None and entry[0] is ref:
            del _ARRAY_CACHES[key]

    _ARRAY_CACHES[key] = (weakref.ref(a, forget), _fingerprint(a), cache)
    return a, None, cache


def measurement(H: SensingMatrix | NDArray, g: object) -> object:
    """Pass raw measurements through ``H.transform`` when H is a transformed SensingMatrix.

    An analytic or baseband measurement is always complex, so a real ``g`` given with a
    complex-represented H must be raw; its row count must then be the raw length.
    """
    if isinstance(H, SensingMatrix) and H.representation != "raw":
        a = np.asarray(g)
        if not np.iscomplexobj(a) and a.ndim in (1, 2) and a.shape[0] == H.raw_length:
            return H.transform(a)
    return g
