"""The board's clock: when a capture's shots fire and when its reading is ready.

:class:`SensorTiming` models one full-matrix capture as the board makes it (BRIEF
section 6), for every loop that runs the sonar on simulated time: the MuJoCo sensor
(:mod:`sonar_env.integrations.mujoco`) and the replay along a recorded path
(``sonar-env replay-path``)::

    shots_s, transfer_s, period_s = SensorTiming().schedule(sensor)  # 7.1 readings a second

It needs nothing beyond numpy, so a loop without MuJoCo keeps the same clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sonar_env.perception.sensor import SonarSensor


@dataclass(frozen=True)
class SensorTiming:
    """When the board's acquisitions happen and when their reconstructions are ready.

    One cycle: the transmitters fire in turn, each followed by its listening window
    (``shots * listen_s``); the samples then cross the serial link (start bit, 8 data bits,
    stop bit per byte at ``baud``); the host reconstructs. The host asks for the next
    capture as soon as the transfer ends and reconstructs while the board listens
    (``overlap_reconstruction``), so the wire sets the rate (BRIEF section 6).

    At the defaults and the MuJoCo sensor's default ROI
    (:data:`sonar_env.integrations.mujoco.DEFAULT_ROI`) the gated window is samples
    560-903 of each channel: 16 x 344 int16 = 11.0 kB, 0.119 s at 921,600 baud; with the
    20.5 ms of listening a capture completes every 0.140 s (7.1 per second), each reading 5 ms
    after its transfer. The v1 ROI's gate (samples 424-1023) takes 0.208 s (4.4 per second);
    the whole record (``window="full"``, 32 KiB) 0.356 s.

    Attributes:
        shots: Transmitters fired per capture (each one shot).
        listen_s: Listening window per shot, seconds (1024 samples at 200 kHz).
        baud: Serial line rate, bits per second (the board's 921,600).
        bits_per_byte: Bits on the wire per byte (8N1: 10).
        bytes_per_sample: Bytes per sample on the wire (little-endian int16: 2).
        window: "gated": only the samples between the range gate's first and last of every
            channel cross the wire (a CONFIGURE of the sample window); "full": the record.
        reconstruction_s: Host time from the last byte to the reading, seconds.
        overlap_reconstruction: The next capture starts when a transfer ends (True) or when
            its reconstruction ends (False).
    """

    shots: int = 4
    listen_s: float = 5.12e-3
    baud: float = 921_600.0
    bits_per_byte: int = 10
    bytes_per_sample: float = 2.0
    window: Literal["gated", "full"] = "gated"
    reconstruction_s: float = 5e-3
    overlap_reconstruction: bool = True

    def __post_init__(self) -> None:
        if int(self.shots) != self.shots or self.shots < 1:
            raise ValueError(f"SensorTiming.shots must be a positive integer, got {self.shots}")
        for name in ("listen_s", "baud", "bits_per_byte", "bytes_per_sample"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(
                    f"SensorTiming.{name} must be a positive number, got {getattr(self, name)}"
                )
        if not (math.isfinite(self.reconstruction_s) and self.reconstruction_s >= 0):
            raise ValueError(
                f"SensorTiming.reconstruction_s must be >= 0 seconds, got {self.reconstruction_s}"
            )
        if self.window not in ("gated", "full"):
            raise ValueError(f"SensorTiming.window must be 'gated' or 'full', got {self.window!r}")

    def transfer_s(self, samples: int) -> float:
        """Seconds on the wire for ``samples`` samples (all channels together)."""
        return samples * self.bytes_per_sample * self.bits_per_byte / self.baud

    def wire_samples(self, sensor: SonarSensor) -> int:
        """Samples one capture sends for ``sensor``: the gated window or the whole record."""
        H = sensor.sensing_matrix
        channels, n = H.n_tx * H.n_rx, H.n_samples
        picked = sensor.samples
        if self.window == "full" or picked is None:
            return channels * n
        within = np.asarray(picked) % n
        return channels * int(within.max() - within.min() + 1)

    def schedule(self, sensor: SonarSensor) -> tuple[float, float, float]:
        """``(shots_s, transfer_s, period_s)`` of one capture for ``sensor``."""
        shots = self.shots * self.listen_s
        transfer = self.transfer_s(self.wire_samples(sensor))
        period = shots + transfer + (0.0 if self.overlap_reconstruction else self.reconstruction_s)
        return shots, transfer, period
