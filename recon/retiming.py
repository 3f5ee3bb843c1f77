"""Re-timing echoes for another speed of sound: a band-limited resampling of the time axis.

A measured H goes stale with the air temperature (BRIEF section 5): an echo of a path of
length d arrives at d / c, so at 1 C warmer a 1.2 m round trip comes ~1.2 samples earlier.
Every delay scales by c_old / c_new, so the record of the new air is the old record read
at times t0 + (t - t0) c_new / c_old, t0 the emission time. The pulse shape stretches by
the same factor (0.17% per C), which a sub-sample resampling cannot avoid and does not
need to: it is far below a carrier period.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

#: Half-width of the interpolation kernel, samples: a Kaiser-windowed sinc of 2 x 16 taps
#: keeps a 50 kHz carrier sampled at 200 kHz to ~1e-4 of its amplitude.
KERNEL_HALF_WIDTH = 16
_KAISER_BETA = 8.0


def speed_of_sound_dry(temperature_c: float) -> float:
    """Speed of sound in dry air, the ideal-gas 331.3 sqrt(1 + T / 273.15) m/s (BRIEF 5)."""
    if not (math.isfinite(temperature_c) and temperature_c > -273.15):
        raise ValueError(f"temperature must be a finite number of degrees C, got {temperature_c}")
    return 331.3 * math.sqrt(1.0 + temperature_c / 273.15)


def resampling_matrix(n_samples: int, scale: float, origin: float = 0.0) -> NDArray[np.float64]:
    """The (n_samples, n_samples) matrix R with ``(R x)[k] = x(origin + (k - origin) scale)``.

    ``x`` is treated as band-limited and zero outside the record; each row holds a
    Kaiser-windowed sinc of :data:`KERNEL_HALF_WIDTH` taps on each side.

    Args:
        n_samples: Samples per channel.
        scale: Time scale: the new record at sample k reads the old one at sample
            ``origin + (k - origin) * scale``.
        origin: The sample that stays in place (the emission time), in samples.

    Returns:
        R, dense float64 (mostly zero: apply it to many channels at once).
    """
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"time scale must be a positive number, got {scale}")
    k = np.arange(n_samples, dtype=float)
    pos = origin + (k - origin) * scale
    j = np.arange(n_samples, dtype=float)
    d = pos[:, None] - j[None, :]
    inside = np.abs(d) < KERNEL_HALF_WIDTH
    window = np.where(
        inside,
        np.i0(_KAISER_BETA * np.sqrt(np.clip(1.0 - (d / KERNEL_HALF_WIDTH) ** 2, 0.0, 1.0)))
        / np.i0(_KAISER_BETA),
        0.0,
    )
    return np.sinc(d) * window


def retime_channels(x: NDArray, n_samples: int, scale: float, origin: float = 0.0) -> NDArray:
    """Resample every channel of the stacked columns ``x`` (m x n, m = channels x n_samples).

    Args:
        x: Columns with their channels concatenated along axis 0, real or complex.
        n_samples: Samples per channel.
        scale: See :func:`resampling_matrix`.
        origin: See :func:`resampling_matrix`.

    Returns:
        The resampled columns, same shape and dtype kind as ``x``.
    """
    from scipy.sparse import csr_matrix

    a = np.asarray(x)
    m, n = a.shape
    if m % n_samples:
        raise ValueError(f"{m} rows are not a whole number of {n_samples}-sample channels")
    R = csr_matrix(resampling_matrix(n_samples, scale, origin))
    channels = a.reshape(m // n_samples, n_samples, n)
    # (samples, channels * columns): one sparse product for every channel of every column.
    flat = np.moveaxis(channels, 1, 0).reshape(n_samples, -1)
    out = np.asarray(R @ flat).reshape(n_samples, m // n_samples, n)
    return np.ascontiguousarray(np.moveaxis(out, 0, 1).reshape(m, n))
