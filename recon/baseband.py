"""Complex baseband: I/Q demodulation at the carrier, a boxcar low-pass, decimation.

The burst's band is about +-3 kHz around 50 kHz (brief, section 2), so a decimation by 8
(200 kHz -> 25 kHz) keeps it and cuts the rows of H eightfold. The low-pass is a
length-``decimation`` boxcar applied polyphase ("reshape-sum"): each block of
``decimation`` samples is multiplied by a tiny (decimation x 2) real matrix that folds the
mixer and the taps together, so one conversion is one real matmul and a view. The boxcar's
nulls sit on every multiple of ``sample_rate / decimation``; with 50 kHz, 200 kHz and D = 8
the mixer's image at twice the carrier (100 kHz) lands on a null. Being linear, the same
conversion is applied to H's columns and to measurements, so maps cannot be mismatched.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray


@lru_cache(maxsize=16)
def _polyphase(
    n_samples: int, sample_rate: float, carrier_hz: float, decimation: int
) -> tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128] | None]:
    """Folded mixer+boxcar taps as real (D, 2) and complex (D,), and block phases or None."""
    d = decimation
    w = 2.0 * np.pi * carrier_hz / sample_rate
    # Gain 2/D: unit DC gain, times 2 because x cos(wt) demodulates to x/2; the result then
    # has the analytic signal's amplitude.
    folded = (2.0 / d) * np.exp(-1j * w * np.arange(d))
    real = np.stack([folded.real, folded.imag], axis=1)
    # The mixer's phase at the start of each block; all ones when the carrier has a whole
    # number of periods per block (50 kHz, 200 kHz, D = 8), so that multiply is skipped.
    phase = np.exp(-1j * w * d * np.arange(n_samples // d))
    phase_or_none = None if np.allclose(phase, 1.0, atol=1e-12) else phase
    for arr in (real, folded, phase):
        arr.setflags(write=False)
    return real, folded, phase_or_none


def to_baseband(
    x: NDArray,
    n_samples: int,
    sample_rate: float,
    carrier_hz: float,
    decimation: int = 8,
    axis: int = -1,
) -> NDArray[np.complex128]:
    """Demodulate concatenated raw captures to complex baseband at a reduced rate.

    Each channel is mixed with ``exp(-2j pi carrier_hz t)`` (t from the channel's first
    sample), averaged over blocks of ``decimation`` samples and kept once per block, so
    output sample ``k`` of a channel covers input samples ``k*D .. k*D + D - 1``. Channels
    never mix.

    Args:
        x: Raw real (or complex) captures, channels concatenated along ``axis``; shape
            ``(m,)``, ``(B, m)`` with ``axis=-1`` (the default and the fast layout: the
            env's), or ``(m, B)`` with ``axis=0`` (the solvers' layout, also H's columns).
        n_samples: Raw samples per channel; must be a multiple of ``decimation``.
        sample_rate: Raw sample rate, Hz.
        carrier_hz: Demodulation frequency, Hz.
        decimation: Decimation factor D; the concatenation axis becomes ``m / D`` long.
        axis: The concatenation axis.

    Returns:
        Complex baseband array, the concatenation axis shortened by ``decimation``.

    Raises:
        ValueError: On a bad layout, rate, carrier or decimation.
    """
    if int(decimation) != decimation or decimation < 1:
        raise ValueError(f"decimation must be a positive integer, got {decimation}")
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be a positive number of Hz, got {sample_rate}")
    if carrier_hz is None or not (np.isfinite(carrier_hz) and 0 < carrier_hz < sample_rate / 2):
        raise ValueError(
            f"carrier_hz must lie in (0, sample_rate/2) = (0, {sample_rate / 2}), got {carrier_hz}"
        )
    d = int(decimation)
    if n_samples < 1 or n_samples % d:
        raise ValueError(f"n_samples={n_samples} must be a positive multiple of decimation={d}")
    return baseband_unchecked(x, int(n_samples), float(sample_rate), float(carrier_hz), d, axis)


def baseband_unchecked(
    x: NDArray, n_samples: int, sample_rate: float, carrier_hz: float, decimation: int, axis: int
) -> NDArray[np.complex128]:
    """:func:`to_baseband` without the parameter checks (for callers that made them once)."""
    d = decimation
    a = np.asarray(x)
    last = axis in (-1, a.ndim - 1)
    if not last:
        a = np.moveaxis(a, axis, -1)
    m = a.shape[-1]
    if m % n_samples:
        raise ValueError(
            f"axis length {m} is not a whole number of channels of n_samples={n_samples}"
        )
    real, folded, phase = _polyphase(n_samples, sample_rate, carrier_hz, d)
    lead = a.shape[:-1]
    if np.iscomplexobj(a):
        out = a.reshape(-1, d) @ folded
    else:
        # One real matmul whose (re, im) column pairs are then viewed as complex numbers.
        out = (a.reshape(-1, d) @ real).view(np.complex128)[:, 0]
    if phase is not None:
        out = (out.reshape(-1, n_samples // d) * phase).ravel()
    out = out.reshape(*lead, m // d)
    return out if last else np.moveaxis(out, -1, axis)
