"""Soft shadows: Fresnel diffraction of a sound path around the poles it passes near.

Each other cylinder near a leg (transducer -> reflection point) is an opaque strip of width
2a across the leg; the leg's amplitude is the Fresnel-Kirchhoff strip diffraction (Born &
Wolf, Principles of Optics, section 8.7; the knife-edge form of ITU-R P.526 section 4.1):

    |E / E0| = |1 - (1 + j)/2 ([C(v2) - C(v1)] - j [S(v2) - S(v1)])|,
    v = u sqrt(2 (d1 + d2) / (lambda d1 d2)),

u the signed clearance of each strip edge from the leg, d1 and d2 the distances along the
leg before and after the strip. A strip far off the leg gives 1, a wide centred one ~0, and
a 2.5 cm pole 2.5-5 cm before the target, whose Fresnel half-width sqrt(lambda d1 d2 / L) is
1.3-1.8 cm, passes 0.3-0.4 of the amplitude: a soft, partial shadow (BRIEF section 5).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import fresnel


def strip_transmission(v1: NDArray[np.float64], v2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Amplitude behind an opaque strip spanning Fresnel parameters ``v1 < v2``.

    Args:
        v1: Fresnel parameter of one edge (signed clearance scaled by the Fresnel factor).
        v2: Fresnel parameter of the other edge.

    Returns:
        |E / E0|; 1 for a strip far off the path, -> 0 for a wide strip across it. The
        bright fringe just outside the geometric shadow (up to +1.7 dB) is clipped at 1, so
        that the result is a loss, as :class:`Occlusion` reports it.
    """
    s, c = fresnel(np.stack([v1, v2]))
    dc = c[1] - c[0]
    ds = s[1] - s[0]
    # (1+j)/2 (dc - j ds) = ((dc + ds) + j (dc - ds)) / 2
    re = 1.0 - 0.5 * (dc + ds)
    im = 0.5 * (dc - ds)
    return np.minimum(np.sqrt(re * re + im * im), 1.0)


def leg_transmission(
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    centers: NDArray[np.float64],
    radii: NDArray[np.float64],
    wavelength: float,
    exclude: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """Amplitude transmission of straight legs past cylinders, multiplied over cylinders.

    Args:
        start: Leg start points, shape (..., 2).
        end: Leg end points, same shape.
        centers: Cylinder centres, shape (m, 2).
        radii: Cylinder radii, shape (m,).
        wavelength: Acoustic wavelength, metres.
        exclude: Optional (..., m) mask of cylinders that cannot shadow a leg (its own target).

    Returns:
        Transmission in [0, 1], shape (...).
    """
    lead = start.shape[:-1]
    if centers.shape[0] == 0:
        return np.ones(lead)
    ax = end[..., 0] - start[..., 0]
    ay = end[..., 1] - start[..., 1]
    length = np.hypot(ax, ay)
    inv = 1.0 / np.maximum(length, 1e-12)
    ux = (ax * inv)[..., None]
    uy = (ay * inv)[..., None]
    wx = centers[:, 0] - start[..., 0, None]  # (..., m)
    wy = centers[:, 1] - start[..., 1, None]
    d1 = ux * wx + uy * wy
    d2 = length[..., None] - d1
    between = (d1 > 0.0) & (d2 > 0.0)
    if exclude is not None:
        between &= ~exclude
    idx = np.flatnonzero(between)
    if idx.size == 0:
        return np.ones(lead)
    d1b = d1.ravel()[idx]
    d2b = d2.ravel()[idx]
    hb = (ux * wy - uy * wx).ravel()[idx]
    ab = radii[idx % len(radii)]
    scale = np.sqrt((d1b + d2b) / (d1b * d2b) * (2.0 / wavelength))
    t = np.ones(d1.size)
    t[idx] = strip_transmission((hb - ab) * scale, (hb + ab) * scale)
    return t.reshape(d1.shape).prod(axis=-1)


def segments_cross(
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    seg_a: NDArray[np.float64],
    seg_b: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Whether each leg crosses any wall segment (walls are opaque: metres, not millimetres).

    Args:
        start: Leg starts, shape (..., 2).
        end: Leg ends, shape (..., 2).
        seg_a: Wall starts, shape (w, 2).
        seg_b: Wall ends, shape (w, 2).

    Returns:
        Bool array of shape (...).
    """
    if seg_a.shape[0] == 0:
        return np.zeros(start.shape[:-1], dtype=bool)
    p = start[..., None, :]
    r = (end - start)[..., None, :]
    q = seg_a
    s = seg_b - seg_a
    rxs = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qp = q - p
    denom = np.where(np.abs(rxs) < 1e-15, np.inf, rxs)
    t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / denom
    u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / denom
    # Strictly inside the leg: a wall's own specular point (t = 1) does not block its echo.
    hit = (t > 1e-9) & (t < 1.0 - 1e-9) & (u >= 0.0) & (u <= 1.0)
    return np.any(hit, axis=-1)
