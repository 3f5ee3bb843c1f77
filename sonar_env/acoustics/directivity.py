"""Directivity of a baffled circular piston, the model of an electrostatic transducer."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import j1


def piston_directivity(ka: float, cos_theta: ArrayLike) -> NDArray[np.float64]:
    """Far-field pressure directivity D = 2 J1(ka sin t) / (ka sin t) of a baffled piston.

    Kinsler et al., Fundamentals of Acoustics, section 7.4. With ka = 17.4 (a 19 mm face at
    50 kHz) the first null is at 12.7 deg and the -6 dB full width 14.6 deg (BRIEF section 5).
    Directions behind the face (cos t <= 0) get 0: the baffle hides them.

    Args:
        ka: Wavenumber times aperture radius.
        cos_theta: Cosine of the angle off the acoustic axis.

    Returns:
        D, signed (the side lobes alternate in sign), same shape as ``cos_theta``.
    """
    c = np.asarray(cos_theta, dtype=float)
    # sin^2 = 1 - cos^2; x floored so that 2 J1(x)/x -> 1 on axis without a branch.
    x = np.maximum(ka * np.sqrt(np.maximum(1.0 - c * c, 0.0)), 1e-8)
    d = np.asarray(j1(x))
    d *= 2.0
    d /= x
    return d * (c > 0.0)
