"""Simulated motion: the robot's own kinematics (:class:`sonar_env.robot.Robot`)."""

from __future__ import annotations

import numpy as np

from sonar_env.geometry import Pose
from sonar_env.motion.base import MotionBackend
from sonar_env.robot import MotionConfig, Robot


class SimulatedMotion(MotionBackend):
    """Reaches the commanded pose, with the odometry error of ``config`` if it has any.

    Args:
        config: Step sizes and pose noise (exact moves by default).
        rng: Source of the pose noise (needed only when ``config`` has some).
        start: The initial pose.
    """

    name = "sim"

    def __init__(
        self,
        config: MotionConfig | None = None,
        rng: np.random.Generator | None = None,
        start: Pose | None = None,
    ) -> None:
        self.robot = Robot(config)
        noisy = self.robot.config.pose_noise_xy > 0 or self.robot.config.pose_noise_heading > 0
        if noisy and rng is None:
            raise ValueError(
                "SimulatedMotion with pose noise needs rng=np.random.Generator(...) "
                "(every random number comes from a seeded generator)"
            )
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._pose = start or Pose()

    def move_to(self, pose: Pose) -> Pose:
        """The pose reached when ``pose`` is commanded (odometry error if configured)."""
        if pose != self._pose:
            self._pose = self.robot.execute(pose, self.rng)
        return self._pose

    def pose(self) -> Pose:
        """The pose last reached."""
        return self._pose
