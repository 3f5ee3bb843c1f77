"""The robot that carries the sensor bar: its action set, motion steps and limits."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from sonar_env.deprecation import deprecated_aliases
from sonar_env.geometry import Pose, WorldGrid, wrap_angle
from sonar_env.scene import Scene


class Action(IntEnum):
    """The discrete action set. Every action but STOP ends with a fresh acquisition."""

    STOP = 0
    ACQUIRE = 1
    FORWARD = 2
    BACKWARD = 3
    LEFT = 4
    RIGHT = 5
    TURN_LEFT = 6
    TURN_RIGHT = 7
    ORBIT_LEFT = 8
    ORBIT_RIGHT = 9


#: Actions that move the bar (STOP and ACQUIRE leave it where it is).
MOVES = frozenset(set(Action) - {Action.STOP, Action.ACQUIRE})


@dataclass(frozen=True)
class MotionConfig:
    """Step sizes and limits of the robot.

    Attributes:
        step: Translation of FORWARD/BACKWARD/LEFT/RIGHT, metres (bar frame).
        turn: Rotation of TURN_LEFT/TURN_RIGHT, radians.
        orbit: Rotation of ORBIT_LEFT/ORBIT_RIGHT about the point ``orbit_radius`` ahead,
            radians; an orbit keeps what the bar looks at in view while the viewing angle
            changes, which is what uncovers a shadowed obstacle.
        orbit_radius: Distance ahead of the bar of the orbit's pivot, metres (the ROI centre).
        max_translation: Scale of the continuous action's dx and dy, metres.
        max_turn: Scale of the continuous action's dheading, radians.
        workspace_margin: The bar centre stays this far inside the arena, metres.
        min_obstacle_distance: The bar centre never comes closer to an obstacle, metres; also
            keeps targets beyond the crosstalk-dominated start of the record.
        pose_noise_xy: Std of the executed translation error per move, metres (0: exact).
        pose_noise_heading: Std of the executed heading error per move, radians.
    """

    step: float = 0.05
    turn: float = math.radians(10.0)
    orbit: float = math.radians(15.0)
    orbit_radius: float = 0.60
    max_translation: float = 0.10
    max_turn: float = math.radians(20.0)
    workspace_margin: float = 0.0
    min_obstacle_distance: float = 0.30
    pose_noise_xy: float = 0.0
    pose_noise_heading: float = 0.0

    def __post_init__(self) -> None:
        for name in ("step", "turn", "orbit", "orbit_radius", "max_translation", "max_turn"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MotionConfig.{name} must be positive, got {getattr(self, name)}")
        for name in (
            "workspace_margin",
            "min_obstacle_distance",
            "pose_noise_xy",
            "pose_noise_heading",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"MotionConfig.{name} must be >= 0, got {getattr(self, name)}")


class Robot:
    """Turns actions into poses and checks them against the workspace and the obstacles."""

    def __init__(self, config: MotionConfig | None = None) -> None:
        self.config = c = config or MotionConfig()
        # (dx, dy, dheading) in the bar's frame of each translation and turn, looked up
        # once per step rather than rebuilt.
        self._moves = {
            Action.FORWARD: (c.step, 0.0, 0.0),
            Action.BACKWARD: (-c.step, 0.0, 0.0),
            Action.LEFT: (0.0, c.step, 0.0),
            Action.RIGHT: (0.0, -c.step, 0.0),
            Action.TURN_LEFT: (0.0, 0.0, c.turn),
            Action.TURN_RIGHT: (0.0, 0.0, -c.turn),
        }

    def target(self, pose: Pose, action: int) -> Pose:
        """The pose a discrete action commands from ``pose``.

        Raises:
            ValueError: If ``action`` is not an :class:`Action`.
        """
        a = Action(int(action))
        if a is Action.STOP or a is Action.ACQUIRE:
            return pose
        c = self.config
        if a is Action.ORBIT_LEFT or a is Action.ORBIT_RIGHT:
            return orbit(pose, c.orbit if a is Action.ORBIT_LEFT else -c.orbit, c.orbit_radius)
        return pose.compose(*self._moves[a])

    def target_continuous(self, pose: Pose, action: NDArray[np.floating]) -> Pose:
        """The pose a continuous action (dx, dy, dheading) in [-1, 1] commands."""
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"continuous action must be 3 finite numbers (dx, dy, dheading), got {action!r}"
            )
        c = self.config
        return pose.compose(a[0] * c.max_translation, a[1] * c.max_translation, a[2] * c.max_turn)

    def allowed(self, pose: Pose, scene: Scene, world: WorldGrid) -> bool:
        """Whether the bar may stand at ``pose``: inside the arena and clear of obstacles."""
        c = self.config
        m, (x0, y0) = c.workspace_margin, world.origin
        if not (
            x0 + m <= pose.x <= x0 + world.width - m and y0 + m <= pose.y <= y0 + world.height - m
        ):
            return False
        # A handful of poles: scalar arithmetic beats numpy's per-call overhead.
        return all(
            math.hypot(o.x - pose.x, o.y - pose.y) >= c.min_obstacle_distance
            for o in scene.cylinders
        )

    def execute(self, target: Pose, rng: np.random.Generator) -> Pose:
        """The pose actually reached when ``target`` is commanded (odometry error if set)."""
        c = self.config
        if c.pose_noise_xy == 0 and c.pose_noise_heading == 0:
            return target
        e = rng.standard_normal(3)
        return Pose(
            target.x + c.pose_noise_xy * e[0],
            target.y + c.pose_noise_xy * e[1],
            wrap_angle(target.heading + c.pose_noise_heading * e[2]),
        )


def orbit(pose: Pose, angle: float, radius: float) -> Pose:
    """Rotate the bar by ``angle`` about the point ``radius`` ahead of it."""
    px = pose.x + radius * math.cos(pose.heading)
    py = pose.y + radius * math.sin(pose.heading)
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = pose.x - px, pose.y - py
    return Pose(px + c * dx - s * dy, py + s * dx + c * dy, wrap_angle(pose.heading + angle))


def motion_cost(before: Pose, after: Pose, turn_weight: float = 0.1) -> float:
    """Metres travelled plus ``turn_weight`` metres per radian turned."""
    d = math.hypot(after.x - before.x, after.y - before.y)
    return d + turn_weight * abs(wrap_angle(after.heading - before.heading))


class Command(IntEnum):
    """The discrete action set of SonarMapping-v1. Every action but STOP ends with an acquisition.

    The three orbit pairs pivot about points 0.45, 0.60 and 0.75 m ahead: the agent picks the
    one that matches the range of what it found, so no action encodes where obstacles are.
    """

    STOP = 0
    ACQUIRE = 1
    FORWARD = 2
    BACKWARD = 3
    LEFT = 4
    RIGHT = 5
    TURN_LEFT = 6
    TURN_RIGHT = 7
    ORBIT_LEFT_NEAR = 8
    ORBIT_RIGHT_NEAR = 9
    ORBIT_LEFT_MID = 10
    ORBIT_RIGHT_MID = 11
    ORBIT_LEFT_FAR = 12
    ORBIT_RIGHT_FAR = 13


#: v1 step sizes: translation (m), turn (rad), orbit angle (rad) and the orbit pivots (m).
V1_STEP = 0.10
V1_TURN = math.radians(15.0)
V1_ORBIT = math.radians(15.0)
V1_PIVOTS = (0.45, 0.60, 0.75)

_V1_MOVES: dict[int, tuple[float, float, float]] = {
    Command.FORWARD: (V1_STEP, 0.0, 0.0),
    Command.BACKWARD: (-V1_STEP, 0.0, 0.0),
    Command.LEFT: (0.0, V1_STEP, 0.0),
    Command.RIGHT: (0.0, -V1_STEP, 0.0),
    Command.TURN_LEFT: (0.0, 0.0, V1_TURN),
    Command.TURN_RIGHT: (0.0, 0.0, -V1_TURN),
}


def target_pose(pose: Pose, action: int) -> Pose:
    """The pose a v1 discrete action commands from ``pose``.

    Raises:
        ValueError: If ``action`` is not an :class:`Command`.
    """
    a = int(action)
    if not 0 <= a < len(Command):
        raise ValueError(f"a v1 action is an integer in [0, {len(Command) - 1}], got {action!r}")
    if a <= Command.ACQUIRE:
        return pose
    if a in _V1_MOVES:
        return pose.compose(*_V1_MOVES[a])
    k = a - Command.ORBIT_LEFT_NEAR
    return orbit(pose, V1_ORBIT if k % 2 == 0 else -V1_ORBIT, V1_PIVOTS[k // 2])


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(__name__, {"ActionV1": "Command", "target_v1": "target_pose"})
