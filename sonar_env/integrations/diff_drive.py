"""A differential-drive robot carrying the bar in MuJoCo: its MJCF, wheel odometry, a controller.

Two hinge-driven wheels (velocity actuators) and a frictionless ball caster; the bar sits on
a mast ahead of the axle, its site ``sonar_bar`` at the rig's 20 cm. Poses given to and
returned by :class:`DiffDrive` are the *bar's*, so a v1 action's target
(``sonar_env.robot.target``) can be driven to as it is.

The controller turns towards the target, drives there (backwards when the target is
behind), then turns to the target heading; it closes the loop on wheel odometry, as a robot
without external localisation does, so wheel slip and contacts leave a real pose error. A
bumper (any contact of the robot with something other than the floor) stops a move, and
the robot backs off 1.5 cm (or turns back 5 degrees) so that the next move starts free.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sonar_env.geometry import Pose, wrap_angle

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    from gymnasium.error import DependencyNotInstalled

    raise DependencyNotInstalled(
        'the differential-drive robot needs MuJoCo: pip install "sonar-env[mujoco]"'
    ) from exc


@dataclass(frozen=True)
class DiffDriveConfig:
    """Geometry, limits and tolerances of the robot.

    Attributes:
        wheel_radius: Wheel radius, metres.
        track: Distance between the wheels' contact points, metres.
        bar_offset: The bar's centre ahead of the axle's midpoint, metres.
        bar_height: The bar's height above the floor, metres (the rig's 20 cm).
        max_speed: Top forward speed, m/s.
        max_turn_rate: Top turn rate in place, rad/s.
        position_tolerance: The base is at its target within this distance, metres.
        heading_tolerance: ... and this heading error, radians.
        motor_gain: Velocity actuator gain kv, N m s/rad.
        motor_torque: The motors' torque limit, N m (with the acceleration limits, what
            keeps the wheels from spinning on the floor).
        max_acceleration: Commanded forward acceleration limit, m/s^2.
        max_angular_acceleration: Commanded turn acceleration limit, rad/s^2.
        odometry_wheel_radius: The wheel radius the odometry uses, metres: the effective
            one, calibrated as on a real robot (Borenstein & Feng 1996, UMBmark). MuJoCo's
            soft contacts let a loaded wheel creep: 10 runs of this model give 0.0388 m.
        odometry_track: The effective track the odometry uses, metres (0.206 measured:
            the wide wheels turn about their outer edges).
        gyro: Take the heading from the robot's yaw rate (an ideal gyro, the freejoint's
            angular velocity) and the distance from the wheels ("gyrodometry", Borenstein &
            Feng 1996), as most small robots with an IMU do; False: wheels only.
    """

    wheel_radius: float = 0.04
    track: float = 0.20
    bar_offset: float = 0.10
    bar_height: float = 0.20
    max_speed: float = 0.25
    max_turn_rate: float = 1.5
    position_tolerance: float = 0.004
    heading_tolerance: float = math.radians(0.75)
    motor_gain: float = 1.0
    motor_torque: float = 0.3
    max_acceleration: float = 1.0
    max_angular_acceleration: float = 8.0
    odometry_wheel_radius: float = 0.0388
    odometry_track: float = 0.206
    gyro: bool = True

    def __post_init__(self) -> None:
        for name in (
            "wheel_radius",
            "track",
            "bar_height",
            "max_speed",
            "max_turn_rate",
            "position_tolerance",
            "heading_tolerance",
            "motor_gain",
            "motor_torque",
            "max_acceleration",
            "max_angular_acceleration",
            "odometry_wheel_radius",
            "odometry_track",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(
                    f"DiffDriveConfig.{name} must be positive, got {getattr(self, name)}"
                )
        if not self.bar_offset >= 0:
            raise ValueError(f"DiffDriveConfig.bar_offset must be >= 0, got {self.bar_offset}")

    def base_of(self, bar: Pose) -> Pose:
        """The axle midpoint's pose when the bar is at ``bar``."""
        return bar.compose(-self.bar_offset, 0.0, 0.0)

    def bar_of(self, base: Pose) -> Pose:
        """The bar's pose when the axle midpoint is at ``base``."""
        return base.compose(self.bar_offset, 0.0, 0.0)


def diff_drive_mjcf(
    start: Pose, config: DiffDriveConfig | None = None, name: str = "robot"
) -> tuple[str, str]:
    """The robot's MJCF, for ``scene_to_mjcf(..., bodies=, actuators=)``.

    Needs ``<compiler angle="radian"/>`` (``scene_to_mjcf`` writes it).

    Args:
        start: The bar's starting pose.
        config: The robot's geometry.
        name: Its body name (wheel joints ``<name>_left`` and ``<name>_right``).

    Returns:
        ``(body, actuators)``: the worldbody MJCF and the actuator MJCF.
    """
    c = config or DiffDriveConfig()
    base = c.base_of(start)
    r, half = c.wheel_radius, c.track / 2
    mast = c.bar_height - r
    body = f"""<body name="{name}" pos="{base.x!r} {base.y!r} {r!r}" euler="0 0 {base.heading!r}">
      <freejoint name="{name}_free"/>
      <geom name="{name}_chassis" type="box" size="0.07 {half - 0.025!r} 0.02" pos="-0.03 0 0.01"
            mass="2.0" rgba="0.2 0.4 0.8 1"/>
      <geom name="{name}_mast" type="box" size="0.01 0.01 {mast / 2!r}"
            pos="{c.bar_offset!r} 0 {mast / 2!r}" mass="0.1" rgba="0.3 0.3 0.3 1"/>
      <geom name="{name}_bar" type="box" size="0.015 0.1 0.012" pos="{c.bar_offset!r} 0 {mast!r}"
            mass="0.2" rgba="0.9 0.6 0.1 1"/>
      <site name="sonar_bar" pos="{c.bar_offset!r} 0 {mast!r}" size="0.01"/>
      <geom name="{name}_caster" type="sphere" size="0.015" pos="-0.09 0 {0.015 - r!r}"
            condim="1" mass="0.05" rgba="0.2 0.2 0.2 1"/>
      <body name="{name}_left_wheel" pos="0 {half!r} 0">
        <joint name="{name}_left" type="hinge" axis="0 1 0" armature="0.002"/>
        <geom type="cylinder" size="{r!r} 0.006" euler="{math.pi / 2!r} 0 0" mass="0.2"
              friction="1.2 0.01 0.001" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="{name}_right_wheel" pos="0 {-half!r} 0">
        <joint name="{name}_right" type="hinge" axis="0 1 0" armature="0.002"/>
        <geom type="cylinder" size="{r!r} 0.006" euler="{math.pi / 2!r} 0 0" mass="0.2"
              friction="1.2 0.01 0.001" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>"""
    limit = 1.5 * c.max_speed / r
    torque = f'forcerange="{-c.motor_torque!r} {c.motor_torque!r}"'
    actuators = "\n    ".join(
        f'<velocity name="{name}_{side}_motor" joint="{name}_{side}" kv="{c.motor_gain!r}"'
        f' ctrlrange="{-limit!r} {limit!r}" {torque}/>'
        for side in ("left", "right")
    )
    return body, actuators


class DiffDrive:
    """Wheel odometry and a go-to-pose controller for the robot of :func:`diff_drive_mjcf`.

    Args:
        model: The compiled model holding the robot.
        data: Its data (``mj_forward`` is run on it, to read where the robot starts).
        config: The robot's geometry (as given to :func:`diff_drive_mjcf`).
        name: The robot's body name.

    Raises:
        ValueError: If the model has no such robot.
    """

    def __init__(
        self, model: Any, data: Any, config: DiffDriveConfig | None = None, name: str = "robot"
    ) -> None:
        self.model = model
        self.config = config or DiffDriveConfig()
        ids = {}
        for kind, obj, key in (
            ("body", mujoco.mjtObj.mjOBJ_BODY, name),
            ("left", mujoco.mjtObj.mjOBJ_JOINT, f"{name}_left"),
            ("right", mujoco.mjtObj.mjOBJ_JOINT, f"{name}_right"),
            ("left_motor", mujoco.mjtObj.mjOBJ_ACTUATOR, f"{name}_left_motor"),
            ("right_motor", mujoco.mjtObj.mjOBJ_ACTUATOR, f"{name}_right_motor"),
        ):
            ids[kind] = mujoco.mj_name2id(model, obj, key)
            if ids[kind] < 0:
                raise ValueError(
                    f"the model has no {key!r} ({kind}): build it with "
                    f"diff_drive_mjcf(name={name!r})"
                )
        self._body = ids["body"]
        # The bumper: contacts between the robot and anything but a floor plane.
        root = model.body_rootid[self._body]
        plane = int(mujoco.mjtGeom.mjGEOM_PLANE)
        self._own = {
            g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == root
        }
        self._floor = {g for g in range(model.ngeom) if model.geom_type[g] == plane}
        free = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}_free")
        # A free joint's qvel: linear velocity (world frame), then angular (body frame).
        self._yaw_rate = int(model.jnt_dofadr[free]) + 5 if free >= 0 else None
        self._qadr = (model.jnt_qposadr[ids["left"]], model.jnt_qposadr[ids["right"]])
        self._act = (ids["left_motor"], ids["right_motor"])
        self._phase = "turn"
        self._twist = (0.0, 0.0)
        # Derived quantities only (body poses): the state is left as it is.
        mujoco.mj_forward(model, data)
        self.reset_odometry(data)

    def true_pose(self, data: Any) -> Pose:
        """The bar's pose from the simulator (ground truth)."""
        x, y = (float(v) for v in data.xpos[self._body][:2])
        m = data.xmat[self._body]
        return self.config.bar_of(Pose(x, y, math.atan2(float(m[3]), float(m[0]))))

    def reset_odometry(self, data: Any, pose: Pose | None = None) -> None:
        """Set the odometry to ``pose`` (the bar's true pose by default)."""
        self.odometry = pose if pose is not None else self.true_pose(data)
        self._wheels = (float(data.qpos[self._qadr[0]]), float(data.qpos[self._qadr[1]]))
        self._time = float(data.time)

    def bumped(self, data: Any) -> bool:
        """Whether the robot touches an obstacle (its bumper: any contact but the floor's)."""
        for i in range(data.ncon):
            g1, g2 = int(data.contact.geom1[i]), int(data.contact.geom2[i])
            mine1, mine2 = g1 in self._own, g2 in self._own
            if mine1 != mine2 and (g2 if mine1 else g1) not in self._floor:
                return True
        return False

    def update_odometry(self, data: Any) -> Pose:
        """Integrate the wheel encoders since the last call; returns the bar's believed pose.

        Call it after every physics step: the gyro's yaw rate is integrated over the time
        since the last call.
        """
        left, right = float(data.qpos[self._qadr[0]]), float(data.qpos[self._qadr[1]])
        c = self.config
        dl = (left - self._wheels[0]) * c.odometry_wheel_radius
        dr = (right - self._wheels[1]) * c.odometry_wheel_radius
        self._wheels = (left, right)
        ds, dth = (dl + dr) / 2, (dr - dl) / c.odometry_track
        t = float(data.time)
        if c.gyro and self._yaw_rate is not None:
            dth = float(data.qvel[self._yaw_rate]) * max(t - self._time, 0.0)
        self._time = t
        base = c.base_of(self.odometry)
        # Midpoint integration: exact for a constant-curvature arc to second order.
        mid = base.heading + dth / 2
        base = Pose(
            base.x + ds * math.cos(mid), base.y + ds * math.sin(mid), wrap_angle(base.heading + dth)
        )
        self.odometry = c.bar_of(base)
        return self.odometry

    def command(self, data: Any, target: Pose) -> bool:
        """Set the wheel speeds that take the believed pose towards ``target``.

        Returns:
            True when the robot is at ``target`` within tolerance (the wheels are then
            commanded to stop).
        """
        c = self.config
        base, goal = c.base_of(self.odometry), c.base_of(target)
        dx, dy, _ = base.relative(goal)
        dist = math.hypot(dx, dy)
        v = w = 0.0
        if self._phase == "turn" and dist > c.position_tolerance:
            self._phase = "drive"
        if self._phase == "drive":
            if dist <= c.position_tolerance:
                self._phase = "align"
            else:
                backwards = dx < 0
                err = wrap_angle(math.atan2(dy, dx) + (math.pi if backwards else 0.0))
                if abs(err) > 0.25 and dist > 2 * c.position_tolerance:
                    w = _clip(4.0 * err, c.max_turn_rate)
                else:
                    v = _clip(3.0 * dist * math.cos(err), c.max_speed) * (-1 if backwards else 1)
                    w = _clip(4.0 * err, c.max_turn_rate)
        if self._phase == "align":
            if dist > 3 * c.position_tolerance:
                self._phase = "drive"
                return self.command(data, target)
            err = wrap_angle(goal.heading - base.heading)
            if abs(err) <= c.heading_tolerance:
                self._phase = "turn"
                self._stop(data)
                return True
            w = _clip(4.0 * err, c.max_turn_rate)
            w = math.copysign(max(abs(w), 0.1), w)
        # Ramp the twist: a step in wheel speed would spin the wheels on the floor.
        dt = self.model.opt.timestep
        v0, w0 = self._twist
        v = v0 + _clip(v - v0, c.max_acceleration * dt)
        w = w0 + _clip(w - w0, c.max_angular_acceleration * dt)
        self._twist = (v, w)
        data.ctrl[self._act[0]] = (v - w * c.track / 2) / c.wheel_radius
        data.ctrl[self._act[1]] = (v + w * c.track / 2) / c.wheel_radius
        return False

    def drive_to(
        self,
        data: Any,
        target: Pose,
        *,
        timeout_s: float = 6.0,
        on_step: Callable[[Any], object] | None = None,
    ) -> bool:
        """Step the physics until the robot believes it is at ``target``, or time runs out.

        Args:
            data: The simulation state, stepped in place.
            target: The bar's target pose.
            timeout_s: Simulated seconds before giving up (blocked by a contact, say).
            on_step: Called with ``data`` after every physics step (a sensor's update).

        Returns:
            Whether the target was reached; the wheels are stopped either way, and at once
            when the bumper touches an obstacle (the move then counts as not reached).
        """
        self._phase = "turn"
        # A step count, not data.time: MuJoCo resets the time when the physics diverges.
        steps = math.ceil(timeout_s / self.model.opt.timestep)
        reached = False
        for _ in range(steps):
            self.update_odometry(data)
            if self.command(data, target):
                reached = True
                break
            mujoco.mj_step(self.model, data)
            if on_step is not None:
                on_step(data)
            if self.bumped(data):
                self._back_off(data, on_step)
                break
        self._stop(data)
        return reached

    def _back_off(self, data: Any, on_step: Callable[[Any], object] | None) -> None:
        """The bumper reflex: undo the last 0.3 s of the twist, at a crawl, then stop."""
        c = self.config
        v, w = self._twist
        v = -math.copysign(0.05, v) if abs(v) > 1e-3 else 0.0
        w = -math.copysign(0.3, w) if abs(w) > 1e-3 and v == 0.0 else 0.0
        for _ in range(math.ceil(0.3 / self.model.opt.timestep)):
            data.ctrl[self._act[0]] = (v - w * c.track / 2) / c.wheel_radius
            data.ctrl[self._act[1]] = (v + w * c.track / 2) / c.wheel_radius
            mujoco.mj_step(self.model, data)
            self.update_odometry(data)
            if on_step is not None:
                on_step(data)

    def settle(
        self, data: Any, seconds: float, on_step: Callable[[Any], object] | None = None
    ) -> None:
        """Step the physics with the wheels stopped (a pause, an acquisition)."""
        self._stop(data)
        for _ in range(math.ceil(seconds / self.model.opt.timestep)):
            mujoco.mj_step(self.model, data)
            self.update_odometry(data)
            if on_step is not None:
                on_step(data)

    def _stop(self, data: Any) -> None:
        data.ctrl[self._act[0]] = data.ctrl[self._act[1]] = 0.0
        self._twist = (0.0, 0.0)


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
