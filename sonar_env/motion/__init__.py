"""Motion backends: what carries the sensor bar to the poses the env commands.

* ``sim``: the robot's kinematics (:class:`SimulatedMotion`);
* ``operator``: a person moves the bar when prompted (:class:`OperatorMotion`);
* ``grbl:URL``: a GRBL XY + rotary A stage over serial (:class:`GrblMotion`).

:func:`motion_from_spec` builds one from those strings (the CLI's ``--motion``);
:class:`PositionedBackend` puts one under an acquisition backend.
"""

from __future__ import annotations

from typing import Any

from sonar_env.motion.base import (
    MotionAlarm,
    MotionBackend,
    MotionCommandError,
    MotionError,
    MotionTimeout,
)
from sonar_env.motion.operator import OperatorMotion
from sonar_env.motion.positioned import PositionedBackend
from sonar_env.motion.simulated import SimulatedMotion

__all__ = [
    "MOTION_SPECS",
    "MotionAlarm",
    "MotionBackend",
    "MotionCommandError",
    "MotionError",
    "MotionTimeout",
    "OperatorMotion",
    "PositionedBackend",
    "SimulatedMotion",
    "motion_from_spec",
]

#: The forms ``--motion`` takes.
MOTION_SPECS = ("sim", "operator", "grbl:URL")


def motion_from_spec(spec: str, **kwargs: Any) -> MotionBackend:
    """A motion backend from ``"sim"``, ``"operator"`` or ``"grbl:URL"``.

    Args:
        spec: Which backend (see :data:`MOTION_SPECS`).
        **kwargs: Passed to its constructor (``start=``, ``config=``, ``timeout=``, ...).

    Raises:
        ValueError: For any other spec.
    """
    if spec == "sim":
        return SimulatedMotion(**kwargs)
    if spec == "operator":
        return OperatorMotion(**kwargs)
    if spec.startswith("grbl:") and len(spec) > len("grbl:"):
        from sonar_env.motion.grbl import GrblMotion

        return GrblMotion(spec[len("grbl:") :], **kwargs)
    raise ValueError(
        f"--motion must be 'sim', 'operator' or 'grbl:URL' (e.g. grbl:/dev/ttyUSB0), got {spec!r}"
    )
