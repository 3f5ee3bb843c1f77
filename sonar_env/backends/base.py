"""The acquisition backend interface: what the simulator, a recording and the board share.

A backend turns "fire the bar now" into one full-matrix capture. The env, the calibration
routine and a user's own sim loop talk to this interface only, so the real board (serial),
a replayed HDF5 recording and the simulator are interchangeable.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.geometry import Pose


@dataclass(frozen=True)
class Acquisition:
    """One full-matrix capture.

    Attributes:
        echoes: Raw samples, shape (n_tx, n_rx, n_samples), in ADC counts (float64).
        sample_rate: Samples per second.
        pose: The bar pose the capture was taken at, if known.
        temperature_c: Air temperature at capture time, if known (H goes stale with it).
        timestamp: Seconds since the epoch (or since the recording started).
        meta: Backend-specific extras (sequence number, board id, ...).
    """

    echoes: NDArray[np.float64]
    sample_rate: float
    pose: Pose | None = None
    temperature_c: float | None = None
    timestamp: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)


class AcquisitionBackend(abc.ABC):
    """A source of full-matrix captures.

    Subclasses implement :meth:`acquire`. A backend that cannot move the bar itself (the
    board on a hand-moved rig) accepts the commanded pose for bookkeeping only.

    Attributes:
        n_tx: Transmitters on the bar.
        n_rx: Receivers on the bar.
        n_samples: Samples per channel.
        sample_rate: Samples per second.
        nondeterministic: True for hardware, where the same seed cannot give the same echoes.
    """

    n_tx: int
    n_rx: int
    n_samples: int
    sample_rate: float
    nondeterministic: bool = False

    @abc.abstractmethod
    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """Fire every transmitter in turn and record on every receiver, with the bar at ``pose``.

        Args:
            pose: Where the bar is in the world.
            rng: Source of randomness for simulated noise; hardware ignores it.

        Returns:
            The capture.
        """

    def acquire_samples(
        self, pose: Pose, samples: NDArray[np.int64], rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """Only some samples of a capture: ``acquire(pose, rng).echoes.reshape(-1)[samples]``.

        A reconstruction reads only the samples of its range gate (about a third of a
        capture for the default ROI). A backend that can produce just those more cheaply
        (the simulator skips the noise of the rest; a board whose firmware sends a window)
        overrides this; the default takes a whole capture and picks them, so every backend
        supports it.

        Args:
            pose: Where the bar is in the world.
            samples: Flat indices into a capture, ``(tx * n_rx + rx) * n_samples + sample``.
            rng: Source of randomness for simulated noise; hardware ignores it.

        Returns:
            The picked samples in ADC counts, shape ``(len(samples),)``.
        """
        return self.acquire(pose, rng).echoes.reshape(-1)[samples]

    def close(self) -> None:  # noqa: B027  (optional hook, most backends hold nothing)
        """Release ports, files or worker processes."""

    def __enter__(self) -> AcquisitionBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
