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
