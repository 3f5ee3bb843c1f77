"""The two-way pulse: the drive burst through the transducer's resonance twice."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sonar_env.acoustics.rig import Rig

#: Fine-grid oversampling of the pulse table: 1/32 sample is 1.4 deg of carrier at 50 kHz.
OVERSAMPLE = 32
# The resonator's ring-down is kept until exp(-t/tau) < 1e-3 (-60 dB) on each side.
_RING_TAUS = 7.0


def resonator_impulse_response(rig: Rig, dt: float) -> NDArray[np.float64]:
    """Impulse response of a second-order band-pass at f0 with quality factor Q.

    h(t) = exp(-t / tau) sin(w_d t), tau = 2Q / w0 = Q / (pi f0), w_d = w0 sqrt(1 - 1/(4Q^2));
    Kuc & Siegel (1987) model electrostatic transducers this way.
    """
    w0 = 2.0 * math.pi * rig.center_frequency_hz
    tau = rig.ring_time
    t = np.arange(0.0, _RING_TAUS * tau, dt)
    wd = w0 * math.sqrt(1.0 - 1.0 / (4.0 * rig.quality_factor**2))
    return np.exp(-t / tau) * np.sin(wd * t)


def two_way_pulse(rig: Rig, dt: float) -> NDArray[np.float64]:
    """The burst through the transmit and the receive resonance, sampled every ``dt``.

    Starts at t = 0 (the burst's onset) and is scaled so that its envelope peaks at 1.
    """
    n_burst = round(rig.burst_cycles / rig.center_frequency_hz / dt)
    t = np.arange(n_burst) * dt
    burst = np.sin(2.0 * math.pi * rig.center_frequency_hz * t)
    h = resonator_impulse_response(rig, dt)
    p = np.convolve(np.convolve(burst, h), h)
    spec = np.fft.fft(p, 2 * len(p))
    spec[len(p) + 1 :] = 0.0
    spec[1 : len(p)] *= 2.0
    envelope = np.abs(np.fft.ifft(spec)[: len(p)])
    return p / envelope.max()


def pulse_table(rig: Rig, oversample: int = OVERSAMPLE) -> NDArray[np.float64]:
    """The two-way pulse at every sub-sample phase, for gather-by-index synthesis.

    Row ``k`` holds ``p(j / fs + k / (oversample fs))`` for ``j = 0 .. L-1``: an echo whose
    delay is ``(n0 - k / oversample) / fs`` writes row ``k`` into samples ``n0 .. n0+L-1``.

    Returns:
        Array of shape (oversample, L).
    """
    ts = 1.0 / rig.sample_rate
    fine = two_way_pulse(rig, ts / oversample)
    n_taps = -(-len(fine) // oversample) + 1
    padded = np.zeros(n_taps * oversample + oversample)
    padded[: len(fine)] = fine
    j = np.arange(n_taps)
    k = np.arange(oversample)
    return padded[j[None, :] * oversample + k[:, None]]


def cached_pulse_table(rig: Rig, oversample: int = OVERSAMPLE) -> NDArray[np.float64]:
    """:func:`pulse_table`, computed once per pulse shape and returned as a new array.

    The pulse depends on the carrier, the burst length, the resonance's Q and the sample
    rate alone, not on the gains, noise or positions a randomised episode draws: its FFT and
    two convolutions ran for every randomised episode (issue 25), a tenth of a batched step.

    Returns:
        A writable copy (the kernels take writable arrays), equal to ``pulse_table(rig,
        oversample)`` element for element.
    """
    key = (
        float(rig.center_frequency_hz),
        int(rig.burst_cycles),
        float(rig.quality_factor),
        float(rig.sample_rate),
        int(oversample),
    )
    table = _TABLES.get(key)
    if table is None:
        if len(_TABLES) >= 16:
            _TABLES.clear()
        table = _TABLES[key] = pulse_table(rig, oversample)
    return table.copy()


# cached_pulse_table's tables by pulse shape (a dict, not lru_cache: the rig is not the key).
_TABLES: dict[tuple[float, int, float, float, int], NDArray[np.float64]] = {}


def _damped_frequency(rig: Rig) -> float:
    """w_d = w0 sqrt(1 - 1/(4 Q^2)), the resonance's ringing frequency, rad/s."""
    w0 = 2.0 * math.pi * rig.center_frequency_hz
    return w0 * math.sqrt(1.0 - 1.0 / (4.0 * rig.quality_factor**2))


def _resonator_autocorrelation(rig: Rig, lag: NDArray[np.float64]) -> NDArray[np.float64]:
    """R(t) = int h(s) h(s + |t|) ds of the resonance h(s) = exp(-a s) sin(w s), closed form."""
    a = 1.0 / rig.ring_time
    w = _damped_frequency(rig)
    t = np.abs(lag)
    cos, sin = np.cos(w * t), np.sin(w * t)
    return 0.5 * np.exp(-a * t) * (cos / (2.0 * a) - (a * cos - w * sin) / (2.0 * (a * a + w * w)))


def receive_band_filter(rig: Rig) -> NDArray[np.float64]:
    """The recursion that turns unit white noise at the ADC rate into receive-band noise.

    The analogue noise at the ADC is white noise that has passed the receive resonance
    (:func:`resonator_impulse_response`, the band every echo also passes on receive) and
    is then sampled. Sampled, that process is exactly an ARMA(2, 1) one:

        y[n] = a1 y[n-1] + a2 y[n-2] + b0 w[n] + b1 w[n-1],

    with the resonance's poles (a1 = 2 rho cos(w_d Ts), a2 = -rho^2, rho = exp(-Ts / tau))
    and the minimum-phase factor (b0, b1) of what the poles leave of the sampled
    autocorrelation ``R(k Ts)`` (two lags). Its spectrum is the sampled resonance's, the
    aliases of ``|H(f - k fs)|^2`` summed, peaking at f0 with a -3 dB width of about f0 / Q;
    ``b0, b1`` are scaled so that the stationary variance is 1.

    Returns:
        ``(b0, b1, a1, a2)``.
    """
    ts = 1.0 / rig.sample_rate
    rho = math.exp(-ts / rig.ring_time)
    theta = _damped_frequency(rig) * ts
    a1, a2 = 2.0 * rho * math.cos(theta), -rho * rho
    r = _resonator_autocorrelation(rig, np.arange(-3.0, 4.0) * ts)
    r /= r[3]
    # The moving-average part's autocorrelation: A(z) A(1/z) R(z), A = 1 - a1 z^-1 - a2 z^-2.
    taps = (1.0, -a1, -a2)
    c0, c1 = (
        sum(taps[i] * taps[j] * r[3 + k + i - j] for i in range(3) for j in range(3))
        for k in (0, 1)
    )
    # c0 + c1 (z + 1/z) = b0^2 (1 + beta z^-1)(1 + beta z), |beta| < 1 (minimum phase).
    gamma = c1 / c0
    beta = (1.0 - math.sqrt(1.0 - 4.0 * gamma * gamma)) / (2.0 * gamma) if gamma else 0.0
    b0 = math.sqrt(c0 / (1.0 + beta * beta))
    return np.array([b0, beta * b0, a1, a2])


def receive_band_warmup(rig: Rig) -> int:
    """Samples the band-noise recursion runs from rest before a channel's sample 0.

    Seven ring times (as the pulse's ring-down, -60 dB): the start-up transient's share of
    the variance is then exp(-14) ~ 1e-6, so the noise is stationary from the first sample.
    """
    return math.ceil(_RING_TAUS * rig.ring_time * rig.sample_rate)
