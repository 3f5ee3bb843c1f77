"""An acquisition backend carried by a motion backend: move the bar, then fire it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.geometry import Pose
from sonar_env.motion.base import MotionBackend


class PositionedBackend(AcquisitionBackend):
    """``acquire(pose)``: ``motion.move_to(pose)``, then the wrapped backend fires there.

    The env keeps its interface (it asks a backend for a capture at a pose) while the bar
    is moved by a person, a stage or the simulated kinematics; the env's step blocks for as
    long as the move takes. The capture is tagged with the pose reached (the measured
    pose), and its ``meta`` keeps both poses. An emulated board is given the reached pose,
    so simulated motion drives the emulated bar.

    Args:
        backend: What captures (the board, an emulator, the simulator).
        motion: What moves the bar.
    """

    def __init__(self, backend: AcquisitionBackend, motion: MotionBackend) -> None:
        self.backend = backend
        self.motion = motion
        self.n_tx, self.n_rx = backend.n_tx, backend.n_rx
        self.n_samples, self.sample_rate = backend.n_samples, backend.sample_rate
        self.nondeterministic = backend.nondeterministic

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """Move to ``pose``, capture at the pose reached."""
        reached = self.motion.move_to(pose)
        acq = self.backend.acquire(reached, rng)
        meta = {
            **acq.meta,
            "motion": self.motion.name,
            "commanded_pose": [pose.x, pose.y, pose.heading],
            "measured_pose": [reached.x, reached.y, reached.heading],
        }
        return replace(acq, pose=reached, meta=meta)

    def close(self) -> None:
        """Close the motion backend and the wrapped backend."""
        try:
            self.motion.close()
        finally:
            self.backend.close()
