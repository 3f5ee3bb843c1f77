"""SonarMapping-v1 with the bar on a differential-drive robot in MuJoCo physics."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.envs.active_mapping import (
    EGO_CELLS,
    MIN_WALL_DISTANCE,
    ActiveMappingEnv,
    _ego_scalars,
    egocentric,
)
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap
from sonar_env.robot import target_pose
from sonar_env.scene import Scene
from sonar_env.tasks.layouts import Layout, box_walls

#: Physics time step of the episode's model, seconds.
TIMESTEP = 0.002
#: Simulated seconds the robot rests after it is placed, before the first acquisition.
SETTLE_S = 0.2


def layout_mjcf(
    layout: Layout, robot: Any = None, timestep: float = TIMESTEP, floor: Any = None
) -> str:
    """The MJCF of a v1 layout with the differential-drive robot at its start pose.

    Poles are cylinders, the room's walls thin boxes, the boxes solid boxes (so the sonar
    hears only their faces that look at it), on a floor plane the size of ``floor``.

    Args:
        layout: The episode's world (``sonar_env.tasks.layouts.Layout``).
        robot: The robot's ``DiffDriveConfig`` (default geometry when None).
        timestep: Physics time step, seconds.
        floor: The map's ``WorldGrid`` (None: the layout's bounds plus 1 m).
    """
    from sonar_env.integrations.diff_drive import diff_drive_mjcf
    from sonar_env.integrations.mujoco import scene_to_mjcf

    boxes = set(layout.boxes)
    room = [w for w in layout.scene.walls if not any(_on_box(w, b) for b in boxes)]
    body, actuators = diff_drive_mjcf(layout.start, robot)
    return scene_to_mjcf(
        Scene(layout.scene.cylinders, walls=room),
        floor=floor,
        boxes=tuple(layout.boxes),
        bodies=body,
        actuators=actuators,
        timestep=timestep,
    )


def _on_box(wall: Any, box: tuple[float, float, float, float]) -> bool:
    return any(w == wall for w in box_walls(box))


def v1_observation(occupancy_map: OccupancyMap, pose: Pose) -> dict[str, NDArray[Any]]:
    """The v1 observation (egocentric occupancy and views, scaled pose) of a map at ``pose``.

    What ``SonarMapping-v1`` returns, computed from any :class:`OccupancyMap` (a
    ``MujocoSonar``'s, say), so its policies can drive another loop.
    """
    world = occupancy_map.world
    occupancy = np.empty((1, EGO_CELLS, EGO_CELLS), np.uint8)
    observed = np.empty((1, EGO_CELLS, EGO_CELLS), np.uint8)
    egocentric(
        occupancy_map.log_odds.reshape(-1),
        occupancy_map.views.reshape(-1),
        pose.x,
        pose.y,
        math.cos(pose.heading),
        math.sin(pose.heading),
        _ego_scalars(world),
        occupancy.reshape(-1),
        observed.reshape(-1),
    )
    x0, y0 = world.origin
    scaled = np.array(
        [
            min(max(2.0 * (pose.x - x0) / world.width - 1.0, -1.0), 1.0),
            min(max(2.0 * (pose.y - y0) / world.height - 1.0, -1.0), 1.0),
            math.cos(pose.heading),
            math.sin(pose.heading),
        ],
        dtype=np.float32,
    )
    return {"occupancy": occupancy, "observed": observed, "pose": scaled}


class MujocoMappingEnv(ActiveMappingEnv):
    """## Description

    ``SonarMapping-v1`` (see :class:`~sonar_env.envs.active_mapping.ActiveMappingEnv`) with
    the bar on a differential-drive robot simulated in MuJoCo: two hinge-driven wheels, a
    ball caster, the bar on a mast 10 cm ahead of the axle
    (:mod:`sonar_env.integrations.diff_drive`). An action's target pose
    (``sonar_env.robot.target``) is driven to by a controller on wheel odometry; the
    acquisition that ends every action is a :class:`~sonar_env.integrations.mujoco.MujocoSonar`
    capture on the board's clock, each shot from the pose the bar has when it fires.

    What changes from the kinematic v1: the robot slips, so its believed pose (wheel and
    gyro odometry) drifts from the truth; poles, walls and boxes stop it by contact instead
    of refusing the move (the robot's bumper stops a move that touches one and backs off:
    the move is *blocked*, as is one not reached in ``move_timeout_s``); only a target off
    the floor of an open arena is refused. Boxes echo only from their faces that look at
    the bar.

    ## Action Space, Observation Space, Rewards, Episode End

    As ``SonarMapping-v1``: ``Discrete(14)``, the egocentric ``Dict``, the same rewards
    (``motion`` cost on the odometry's path) and limits.

    ## Starting State

    A v1 layout drawn from ``self.np_random``; the robot is placed with its bar at the
    start pose, rests ``0.2 s``, and acquires once.

    ## Info

    Everything of ``SonarMapping-v1``, and ``sim_time`` (simulated seconds of the episode)
    and ``pose_error`` (metres between the believed and the true bar position).

    ## Arguments

    ```python
    gymnasium.make("sonar_env/SonarMappingMujoco-v1", task="cluster", split="train",
                   reward="shadow", robot=None, timing=None, move_timeout_s=8.0)
    ```

    Every argument of ``SonarMapping-v1`` except ``backend`` (the simulator only), plus
    ``robot`` (a ``DiffDriveConfig``), ``timing`` (a ``SensorTiming``),
    ``move_timeout_s`` (simulated seconds a move may take before it counts as blocked) and
    ``align_odometry`` (correct the odometry by scan-to-map alignment; default False: the
    robot's gyro-aided odometry drifts by millimetres over an episode, less than the
    alignment's own error).
    Needs ``pip install "sonar-env[mujoco]"``.

    ## Version History

    * v1: initial version, on SonarMapping-v1.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        robot: Any = None,
        timing: Any = None,
        move_timeout_s: float = 8.0,
        align_odometry: bool = False,
        **kwargs: Any,
    ) -> None:
        # Imported here: the env registers without MuJoCo and fails only when made.
        from sonar_env.integrations.diff_drive import DiffDriveConfig
        from sonar_env.integrations.mujoco import SensorTiming

        if kwargs.get("backend") is not None:
            raise ValueError(
                "SonarMappingMujoco-v1 simulates its captures in MuJoCo: it takes no backend "
                "(use SonarMapping-v1 for a board or a recording)"
            )
        if not (math.isfinite(move_timeout_s) and move_timeout_s > 0):
            raise ValueError(
                f"move_timeout_s must be a positive number of seconds, got {move_timeout_s}"
            )
        super().__init__(render_mode, **kwargs)
        self.robot = robot if robot is not None else DiffDriveConfig()
        self.timing = timing if timing is not None else SensorTiming()
        self.move_timeout_s = float(move_timeout_s)
        self.align_odometry = bool(align_odometry)
        self.model: Any = None
        self.data: Any = None
        self.drive: Any = None
        self.sonar: Any = None

    # ------------------------------------------------------------------ template methods
    def begin_episode(self, options: dict[str, Any]) -> None:
        """Draw the layout (as v1), then build its MuJoCo model and place the robot."""
        import mujoco

        from sonar_env.integrations.diff_drive import DiffDrive
        from sonar_env.integrations.mujoco import MujocoSonar

        super().begin_episode(options)
        assert self.layout is not None
        self.model = mujoco.MjModel.from_xml_string(
            layout_mjcf(self.layout, self.robot, floor=self.world)
        )
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.drive = DiffDrive(self.model, self.data, self.robot)
        self.sonar = MujocoSonar(
            self.model,
            self.data,
            sensor=self.sensor,
            timing=self.timing,
            world=self.world,
            rng=self.np_random,
            fuse=False,
            continuous=False,
        )
        self.drive.settle(self.data, SETTLE_S)
        # The robot starts where it was put: its odometry is the start pose.
        self.drive.reset_odometry(self.data, self.layout.start)
        self.pose = self.layout.start
        self.true_pose = self._true_pose()
        # The physics makes the odometry error, not the drawn noise: wheel and gyro odometry
        # errs by far less than a millimetre a move, so the alignment gets its narrowest
        # prior (``PointAlignmentConfig.min_scale`` of the defaults).
        self._alignment = self.alignment.for_odometry(0.0, 0.0)

    def _true_pose(self) -> Pose:
        from sonar_env.integrations.mujoco import site_pose

        return site_pose(self.data, self.sonar.site_id)

    def _move(self, action: int) -> None:
        target = target_pose(self.pose, action)
        if target == self.pose:
            self._blocked = False
            return
        x0, y0, x1, y1 = self.bounds
        m = MIN_WALL_DISTANCE
        if self.config.layout.kind != "room" and not (
            x0 + m <= target.x <= x1 - m and y0 + m <= target.y <= y1 - m
        ):
            # An open arena has no wall to stop the robot: off the floor is refused.
            self._blocked = True
            return
        before = self.pose
        reached = self.drive.drive_to(self.data, target, timeout_s=self.move_timeout_s)
        self.pose = self.drive.odometry
        self.true_pose = self._true_pose()
        self._blocked = not reached
        self._path += math.hypot(self.pose.x - before.x, self.pose.y - before.y)
        if reached:
            self._moves += 1

    def _acquire_and_fuse(self) -> None:
        import mujoco

        self.sonar.trigger()
        steps = math.ceil(self.sonar.latency / self.model.opt.timestep) + 2
        reading = None
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)
            self.drive.update_odometry(self.data)
            reading = self.sonar.update(self.data)
            if reading is not None:
                break
        if reading is None:  # pragma: no cover - the schedule above always completes
            raise RuntimeError("the MuJoCo sonar produced no reading within its latency")
        self.pose = self.drive.odometry
        self.true_pose = self._true_pose()
        self._fuse(self.roi.centers[reading.detected])
        self.last_reading = reading

    def aligned(self, pose: Pose, detections: NDArray[np.float64]) -> Pose:
        """The reading's pose: the odometry, aligned with earlier readings if ``align_odometry``.

        The episode's drawn odometry noise plays no part here (the physics makes the error),
        so the alignment follows ``align_odometry`` alone; a corrected pose resets the
        odometry.
        """
        if self.align_odometry and self._moves > 0:
            pose = self.align_with_map(pose, detections)
            self.drive.reset_odometry(self.data, pose)
        if len(detections):
            self._points = np.concatenate([self._points, pose.to_world(detections)])
        return pose

    def _info(self) -> dict[str, Any]:
        info = super()._info()
        info["sim_time"] = float(self.data.time)
        info["pose_error"] = math.hypot(
            self.pose.x - self.true_pose.x, self.pose.y - self.true_pose.y
        )
        return info
