"""The sensor bar: transducer layout, pulse, receive chain and ADC of a full-matrix sonar."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Rig:
    """A bar of transducers that each fire in turn while all of them record.

    Positions are in the bar frame (x forward, y left; every transducer faces +x). Amplitudes
    are in ADC counts: ``source_counts`` is what a pressure of p0 (the source's pressure at
    1 m) reads on axis through a unit-gain channel, so a 2.5 cm pole at 60 cm, whose echo is
    p0 / (2 r) sqrt(a / (r + a)) ~ 0.09 p0, reads about 0.09 x ``source_counts``.

    Attributes:
        positions: Transducer centres (x, y) in the bar frame, metres, shape (n, 2).
        center_frequency_hz: Resonance of the transducers and frequency of the burst.
        burst_cycles: Cycles in each transmitted burst.
        quality_factor: Q of the transducer's band-pass resonance (applied on transmit and on
            receive); ring time Q / (pi f0).
        aperture_radius: Radius of the transducer face, metres (piston directivity).
        sample_rate: ADC samples per second.
        n_samples: Samples recorded per channel.
        adc_bits: ADC resolution; counts are signed around mid-scale.
        source_counts: ADC counts of a p0 wave on axis through a unit-gain channel.
        noise_lsb: Analogue noise at the ADC input, LSB rms.
        tx_gain_db: Fixed transmit-efficiency spread per transducer, dB, shape (n,).
        rx_gain_db: Fixed receive-sensitivity spread per transducer, dB, shape (n,).
        crosstalk_level: Direct tx -> rx coupling of two neighbouring transducers, as a
            fraction of ADC full scale (falls as 1 / distance for farther pairs).
        feedthrough_level: Drive feedthrough into the firing transducer's own receive
            channel, as a fraction of full scale (above 1 it clips, as on real boards).
        height: Height of the bar above the floor, metres (recorded, the model is planar).
    """

    positions: tuple[tuple[float, float], ...] = (
        (0.0, -0.075),
        (0.0, -0.025),
        (0.0, 0.025),
        (0.0, 0.075),
    )
    center_frequency_hz: float = 50e3
    burst_cycles: int = 16
    quality_factor: float = 3.0
    aperture_radius: float = 0.019
    sample_rate: float = 200e3
    n_samples: int = 1024
    adc_bits: int = 14
    source_counts: float = 6000.0
    noise_lsb: float = 3.0
    tx_gain_db: tuple[float, ...] | None = None
    rx_gain_db: tuple[float, ...] | None = None
    crosstalk_level: float = 0.05
    feedthrough_level: float = 1.5
    height: float = 0.20

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1 or not np.all(np.isfinite(pos)):
            raise ValueError(
                f"Rig.positions must be a list of finite (x, y) pairs, got shape {pos.shape}"
            )
        if len({tuple(p) for p in pos.tolist()}) != len(pos):
            raise ValueError("Rig.positions has two transducers at the same place")
        object.__setattr__(self, "positions", tuple((float(x), float(y)) for x, y in pos))
        n = len(pos)
        for name in ("tx_gain_db", "rx_gain_db"):
            value = getattr(self, name)
            gains = np.zeros(n) if value is None else np.asarray(value, dtype=float)
            if gains.shape != (n,) or not np.all(np.isfinite(gains)):
                raise ValueError(f"Rig.{name} needs one finite dB value per transducer ({n})")
            object.__setattr__(self, name, tuple(float(g) for g in gains))
        positive = {
            "center_frequency_hz": self.center_frequency_hz,
            "aperture_radius": self.aperture_radius,
            "sample_rate": self.sample_rate,
            "source_counts": self.source_counts,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Rig.{name} must be a positive number, got {value}")
        if int(self.burst_cycles) != self.burst_cycles or self.burst_cycles < 1:
            raise ValueError(
                f"Rig.burst_cycles must be a positive integer, got {self.burst_cycles}"
            )
        if int(self.n_samples) != self.n_samples or self.n_samples < 16:
            raise ValueError(f"Rig.n_samples must be an integer >= 16, got {self.n_samples}")
        if int(self.adc_bits) != self.adc_bits or not 4 <= self.adc_bits <= 24:
            raise ValueError(f"Rig.adc_bits must be an integer in 4..24, got {self.adc_bits}")
        if not (math.isfinite(self.quality_factor) and 0.5 < self.quality_factor <= 100):
            raise ValueError(
                f"Rig.quality_factor must be a band-pass Q in (0.5, 100], got {self.quality_factor}"
            )
        if self.sample_rate <= 2 * self.center_frequency_hz:
            raise ValueError(
                f"Rig.sample_rate {self.sample_rate:g} Hz is below twice the centre frequency "
                f"{self.center_frequency_hz:g} Hz: the echoes would alias"
            )
        for name in ("noise_lsb", "crosstalk_level", "feedthrough_level", "height"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Rig.{name} must be a non-negative number, got {value}")
        object.__setattr__(self, "burst_cycles", int(self.burst_cycles))
        object.__setattr__(self, "n_samples", int(self.n_samples))
        object.__setattr__(self, "adc_bits", int(self.adc_bits))

    @classmethod
    def paper(cls, **overrides: object) -> Rig:
        """The paper's bar (section 3.1-3.2): four 50 kHz transducers 5 cm apart, 20 cm high.

        Centred on the bar, 16-cycle bursts, 200 kHz, 1024 samples, the MSP432's 14-bit ADC.
        The gain spread (+-1 dB) is illustrative of electrostatic transducers' sensitivity
        tolerance; it is fixed per rig, like a real bar's.
        """
        kwargs: dict[str, object] = {
            "tx_gain_db": (0.4, -0.6, 0.0, 0.8),
            "rx_gain_db": (-0.3, 0.5, -0.9, 0.2),
        }
        kwargs.update(overrides)
        return cls(**kwargs)  # type: ignore[arg-type]

    @property
    def n_transducers(self) -> int:
        """Transducers on the bar (each is a transmitter and a receiver)."""
        return len(self.positions)

    @property
    def n_tx(self) -> int:
        """Transmitters (every transducer fires in turn)."""
        return len(self.positions)

    @property
    def n_rx(self) -> int:
        """Receivers (every transducer records)."""
        return len(self.positions)

    @property
    def position_array(self) -> NDArray[np.float64]:
        """``positions`` as an (n, 2) array."""
        return np.asarray(self.positions, dtype=float)

    @property
    def full_scale(self) -> int:
        """Largest magnitude of a signed ADC count, 2 ** (bits - 1)."""
        return 1 << (self.adc_bits - 1)

    @property
    def channel_gains(self) -> NDArray[np.float64]:
        """Linear gain of each (tx, rx) channel, shape (n_tx, n_rx)."""
        tx = 10.0 ** (np.asarray(self.tx_gain_db) / 20.0)
        rx = 10.0 ** (np.asarray(self.rx_gain_db) / 20.0)
        return tx[:, None] * rx[None, :]

    @property
    def ring_time(self) -> float:
        """Amplitude decay time of the transducer resonance, Q / (pi f0), seconds."""
        return self.quality_factor / (math.pi * self.center_frequency_hz)
