"""Analytic signals per channel: the paper's complex model (section 2, the "-C" variants)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray


@lru_cache(maxsize=16)
def _hilbert_weights(n_samples: int) -> NDArray[np.float64]:
    # One-sided spectrum weights of scipy.signal.hilbert: DC and Nyquist once, positives twice.
    h = np.zeros(n_samples)
    h[0] = 1.0
    if n_samples % 2 == 0:
        h[n_samples // 2] = 1.0
        h[1 : n_samples // 2] = 2.0
    else:
        h[1 : (n_samples + 1) // 2] = 2.0
    h.setflags(write=False)
    return h


def analytic_signal(x: NDArray, n_samples: int, axis: int = -1) -> NDArray[np.complex128]:
    """Return the analytic signal of every channel of concatenated captures.

    The Hilbert transform runs along time within each channel, never across the
    concatenation, so one channel's end never leaks into the next one's start.

    Args:
        x: Real captures; along ``axis`` the channels are concatenated, each ``n_samples``
            long (so that axis has length ``n_channels * n_samples``). Shape ``(m,)``,
            ``(B, m)`` with the default ``axis=-1``, or ``(m, B)`` with ``axis=0``.
        n_samples: Samples per channel.
        axis: The concatenation axis.

    Returns:
        Complex array of the same shape as ``x``; its real part is ``x``.

    Raises:
        ValueError: If the axis length is not a multiple of ``n_samples``.
    """
    a = np.moveaxis(np.asarray(x), axis, -1)
    m = a.shape[-1]
    if n_samples < 1 or m % n_samples:
        raise ValueError(
            f"axis length {m} is not a whole number of channels of n_samples={n_samples}"
        )
    chans = a.reshape(*a.shape[:-1], m // n_samples, n_samples)
    spec = np.fft.fft(chans, axis=-1)
    spec *= _hilbert_weights(n_samples)
    out = np.fft.ifft(spec, axis=-1).reshape(a.shape)
    return np.moveaxis(out, -1, axis)
