"""The motion backend interface: what moves the sensor bar, and where it says the bar is.

The env, the calibration and the recorder command poses; a motion backend carries the bar
there (simulated kinematics, a person following prompts, a GRBL XY + rotary stage) and
reports the pose it reached, which is what a recording stores as the measured pose.
"""

from __future__ import annotations

import abc

from sonar_env.errors import SonarEnvError
from sonar_env.geometry import Pose


class MotionError(SonarEnvError, RuntimeError):
    """A motion backend could not carry out a command."""


class MotionTimeout(MotionError):
    """The stage did not answer, or did not come to rest, in time."""


class MotionAlarm(MotionError):
    """The stage raised an alarm (limit switch, soft limit, failed homing): it stopped."""


class MotionCommandError(MotionError):
    """The stage refused a command (a GRBL ``error:N``)."""


class MotionBackend(abc.ABC):
    """Something that moves the bar to commanded poses (world frame, metres and radians)."""

    #: Short name used in recordings and messages ("sim", "operator", "grbl").
    name: str = "motion"

    @abc.abstractmethod
    def move_to(self, pose: Pose) -> Pose:
        """Carry the bar to ``pose`` and block until it is there.

        Returns:
            The pose reached, as measured (or as commanded when nothing measures it).

        Raises:
            MotionError: If the move fails (alarm, refusal, timeout, operator gone).
        """

    @abc.abstractmethod
    def pose(self) -> Pose:
        """Where the bar is now (as last measured)."""

    def home(self) -> Pose:
        """Bring the bar to its reference pose (for a stage: run the homing cycle)."""
        return self.move_to(Pose())

    def close(self) -> None:  # noqa: B027 (optional hook)
        """Release the port or the terminal."""

    def __enter__(self) -> MotionBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
