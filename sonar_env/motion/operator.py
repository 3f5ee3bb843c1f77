"""Operator-guided motion: the program says where to put the bar and waits for Enter.

For a rig moved by hand. Each move prints the target (and how far it is from the last
pose) and blocks until the operator presses Enter; typing ``x y heading_deg`` instead
reports where the bar really went (metres, degrees), which becomes the measured pose.
"""

from __future__ import annotations

import math
import sys
from typing import TextIO

from sonar_env.geometry import Pose, wrap_angle
from sonar_env.motion.base import MotionBackend, MotionError


class OperatorMotion(MotionBackend):
    """Prompt a person to move the bar; the env's step blocks until they confirm.

    Args:
        input: Where the confirmations are read (default stdin).
        output: Where the prompts go (default stderr, so stdout stays machine-readable).
        start: The pose the bar starts at.
    """

    name = "operator"

    def __init__(
        self,
        input: TextIO | None = None,
        output: TextIO | None = None,
        start: Pose | None = None,
    ) -> None:
        self.input = input if input is not None else sys.stdin
        self.output = output if output is not None else sys.stderr
        self._pose = start or Pose()

    def move_to(self, pose: Pose) -> Pose:
        """Ask for the bar at ``pose``; return it, or the pose the operator typed.

        Raises:
            MotionError: If the input ends (no operator) or a typed pose is unreadable
                three times.
        """
        if pose == self._pose:
            return self._pose
        dx, dy = pose.x - self._pose.x, pose.y - self._pose.y
        turn = math.degrees(wrap_angle(pose.heading - self._pose.heading))
        self.prompt(
            f"Move the bar to x={pose.x:.3f} m, y={pose.y:.3f} m, heading="
            f"{math.degrees(pose.heading):.1f} deg (dx={dx:+.3f} m, dy={dy:+.3f} m, "
            f"turn {turn:+.1f} deg)."
        )
        self._pose = self.confirm(pose)
        return self._pose

    def home(self) -> Pose:
        """Ask for the bar at the reference pose (x=0, y=0, heading 0)."""
        self.prompt("Put the bar at its reference pose (x=0, y=0, facing +x).")
        self._pose = self.confirm(Pose())
        return self._pose

    def pose(self) -> Pose:
        """The pose last confirmed."""
        return self._pose

    def prompt(self, text: str) -> None:
        """Print one instruction line to the operator."""
        print(text, file=self.output, flush=True)

    def confirm(self, target: Pose) -> Pose:
        """Wait for the operator's Enter (or measured pose) for ``target``; the pose."""
        for _ in range(3):
            print(
                "  Press Enter when it is there (or type the measured 'x y heading_deg'): ",
                end="",
                file=self.output,
                flush=True,
            )
            line = self.input.readline()
            if line == "":
                raise MotionError(
                    "operator motion: the input closed while waiting for the bar to be moved; "
                    "run interactively, or use --motion sim / grbl:URL"
                )
            text = line.strip()
            if not text:
                return target
            try:
                x, y, h = (float(v) for v in text.replace(",", " ").split())
                return Pose(x, y, math.radians(h))
            except ValueError:
                print(
                    f"  could not read {text!r}: type three numbers, x y in metres and the "
                    "heading in degrees, or just press Enter",
                    file=self.output,
                    flush=True,
                )
        raise MotionError("operator motion: no readable confirmation after three tries")
