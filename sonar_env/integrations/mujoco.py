"""The sonar bar as a MuJoCo sensor: the world read from the model, the board's clock.

The obstacles come from the model's geoms (vertical cylinders and capsules are poles, upright
boxes are walls or box footprints, planes are the floor), the bar's pose from a site (its x
axis is the bar's forward direction), and acquisitions run on a model of the real board's
clock (:class:`SensorTiming`): four shots, the transfer at the serial link's baud rate, then
the reconstruction. Each shot is simulated from the pose the bar had when it fired, so a
moving robot smears its capture as the real one does::

    sonar = MujocoSonar(model, data, site="sonar_bar")
    while data.time < 10.0:
        mujoco.mj_step(model, data)
        reading = sonar.update(data)  # a MujocoReading when an acquisition completes
        if reading is not None:
            print(reading.stamp, reading.points)  # world-frame detections
    grid = sonar.map.to_occupancy_grid()  # nav_msgs/msg/OccupancyGrid, nested

``MujocoSonar(..., rosbag="run_bag")`` also writes a ROS 2 bag (the ``.[ros2]`` extra);
``fuse_at="estimate"`` fuses at the odometry given to ``update`` instead of the truth.

Needs the ``mujoco`` package: ``pip install "sonar-env[mujoco]"``.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from gymnasium.error import DependencyNotInstalled
from numpy.typing import NDArray

from recon import RoiGrid, SensingMatrix
from sonar_env.acoustics import Medium, Rig
from sonar_env.backends.base import Acquisition
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.geometry import Pose, wrap_angle
from sonar_env.integrations.timing import SensorTiming
from sonar_env.perception import matching
from sonar_env.perception.alignment import PointAlignmentConfig, align_points
from sonar_env.perception.mapping import OccupancyMap, WorldGrid
from sonar_env.perception.sensor import Reading, SonarSensor
from sonar_env.scene import Cylinder, Scene, Wall
from sonar_env.sensing.model import ARENA_ROI, default_sensing_matrix, simulated_background

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise DependencyNotInstalled(
        'MujocoSonar needs MuJoCo: pip install "sonar-env[mujoco]"'
    ) from exc

#: Geom types read as poles when their axis is vertical.
POLE_TYPES = frozenset({int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE)})
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
#: An axis within 10 degrees of vertical counts as vertical.
_VERTICAL = math.cos(math.radians(10.0))
#: Cell size of the map built over a model's floor (the v1 observation's 2.5 cm), metres.
MAP_RESOLUTION = 0.025
#: The sensor's default field of view, v0's ROI (the "arena" geometry of SonarMapping-v0):
#: 18 x 18 cells of 1.25 cm centred 0.60 m ahead (0.49 to 0.71 m ahead, +-11 cm). Its
#: range gate is 344 samples of each channel's 1024 (the third of BRIEF section 6), so the
#: board delivers 7.1 readings a second at 921,600 baud. The v1 field of view
#: (``roi=V1_ROI``, 0.375 to 0.825 m) runs its gate to the end of the record, 600 samples:
#: 4.4 readings a second. Depth of field costs rate on the wire.
DEFAULT_ROI: RoiGrid = ARENA_ROI


@dataclass(frozen=True)
class MujocoReading(Reading):
    """A :class:`~sonar_env.perception.sensor.Reading` with its times and its world-frame points.

    ``pose`` is the pose the reading is fused at: ``true_pose`` (the mean of
    ``shot_poses``) with ``fuse_at="truth"``, the estimate with ``fuse_at="estimate"``.

    Attributes:
        stamp: Simulated time the reading became available, seconds.
        shot_times: Simulated time of each shot, seconds.
        shot_poses: The bar's true pose at each shot (each shot is simulated from it).
        points: The detections in the world frame at ``pose``, shape (k, 2), metres.
        true_pose: The mean of ``shot_poses``.
        odometry: The mean of the odometry poses given to ``update`` at the shots (None
            when none was given).
    """

    stamp: float = 0.0
    shot_times: tuple[float, ...] = ()
    shot_poses: tuple[Pose, ...] = ()
    points: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    true_pose: Pose | None = None
    odometry: Pose | None = None


@dataclass(frozen=True)
class WorldGeoms:
    """The geoms of a model that the sonar sees, by kind.

    Attributes:
        poles: Vertical cylinder and capsule geoms: one pole each.
        walls: Upright boxes thinner than the wall thickness: one wall along each's midline.
        boxes: Other upright boxes: their four faces.
        floor: The horizontal plane the map covers, if any.
    """

    poles: tuple[int, ...]
    walls: tuple[int, ...]
    boxes: tuple[int, ...]
    floor: int | None


def classify_geoms(
    model: Any,
    data: Any,
    *,
    height: float = 0.20,
    margin: float = 0.05,
    exclude_root: int | None = None,
    wall_thickness: float = 0.03,
) -> WorldGeoms:
    """Sort a model's geoms into poles, walls, boxes and the floor.

    A geom counts when its vertical extent reaches ``height`` (the bar's) within
    ``margin``; spheres, meshes and tilted geoms are not seen (warned once for tilted
    boxes and cylinders).

    Args:
        model: The ``mujoco.MjModel``.
        data: An ``mujoco.MjData`` whose geom poses are current (after ``mj_kinematics``).
        height: Height of the bar above z = 0, metres.
        margin: Vertical tolerance of "reaches the bar's height", metres.
        exclude_root: Skip the geoms of the kinematic tree with this root body (the robot).
        wall_thickness: Boxes at most this thick are walls (one segment), metres.
    """
    poles: list[int] = []
    walls: list[int] = []
    boxes: list[int] = []
    floor: int | None = None
    tilted: list[int] = []
    for g in range(model.ngeom):
        if exclude_root is not None and model.body_rootid[model.geom_bodyid[g]] == exclude_root:
            continue
        kind = int(model.geom_type[g])
        axis = np.asarray(data.geom_xmat[g]).reshape(3, 3)[:, 2]
        size = model.geom_size[g]
        z = float(data.geom_xpos[g][2])
        if kind == _PLANE:
            if abs(axis[2]) >= _VERTICAL and floor is None:
                floor = g
            continue
        if kind not in POLE_TYPES and kind != _BOX:
            continue
        if abs(axis[2]) < _VERTICAL:
            tilted.append(g)
            continue
        half = float(size[1] + (size[0] if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE) else 0.0))
        if kind == _BOX:
            half = float(size[2])
        if not z - half - margin <= height <= z + half + margin:
            continue
        if kind in POLE_TYPES:
            poles.append(g)
        elif min(size[0], size[1]) <= wall_thickness / 2:
            walls.append(g)
        else:
            boxes.append(g)
    if tilted:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}" for g in tilted]
        warnings.warn(
            f"geoms {names[:5]} are tilted cylinders or boxes: the sonar (a planar model) "
            "ignores them",
            stacklevel=2,
        )
    return WorldGeoms(tuple(poles), tuple(walls), tuple(boxes), floor)


def _pole(model: Any, data: Any, g: int) -> Cylinder:
    x, y = data.geom_xpos[g][:2]
    return Cylinder(float(x), float(y), float(model.geom_size[g][0]))


def _thin_wall(model: Any, data: Any, g: int) -> Wall:
    R = np.asarray(data.geom_xmat[g]).reshape(3, 3)
    sx, sy = model.geom_size[g][:2]
    axis, half = (R[:2, 0], sx) if sx >= sy else (R[:2, 1], sy)
    c = np.asarray(data.geom_xpos[g][:2], dtype=float)
    a, b = c - half * axis, c + half * axis
    return Wall((float(a[0]), float(a[1])), (float(b[0]), float(b[1])))


def _box_faces(model: Any, data: Any, g: int) -> list[tuple[Wall, NDArray[np.float64]]]:
    """The four faces of a box footprint, counter-clockwise, each with its outward normal."""
    R = np.asarray(data.geom_xmat[g]).reshape(3, 3)
    sx, sy = model.geom_size[g][:2]
    c = np.asarray(data.geom_xpos[g][:2], dtype=float)
    ex, ey = R[:2, 0] * sx, R[:2, 1] * sy
    corners = [c + ex + ey, c - ex + ey, c - ex - ey, c + ex - ey]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:  # an upside-down box mirrors the footprint
        corners.reverse()
    faces = []
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        d = b - a
        normal = np.array([d[1], -d[0]]) / math.hypot(d[0], d[1])
        faces.append((Wall((float(a[0]), float(a[1])), (float(b[0]), float(b[1]))), normal))
    return faces


def _kinematics(model: Any, data: Any | None) -> Any:
    """A scratch MjData with ``data``'s joint positions and current geom and site poses."""
    scratch = mujoco.MjData(model)
    if data is not None:
        scratch.qpos[:] = data.qpos
        scratch.mocap_pos[:] = data.mocap_pos
        scratch.mocap_quat[:] = data.mocap_quat
    mujoco.mj_kinematics(model, scratch)
    return scratch


def mjcf_to_scene(
    model: Any,
    data: Any | None = None,
    *,
    height: float = 0.20,
    exclude_body: str | None = None,
    wall_thickness: float = 0.03,
) -> Scene:
    """The :class:`~sonar_env.scene.Scene` a model holds, at ``data``'s joint positions.

    Vertical cylinders and capsules become poles; upright boxes thinner than
    ``wall_thickness`` become one wall along their midline, thicker ones their four faces;
    planes, spheres and meshes are ignored.

    Args:
        model: The ``mujoco.MjModel``.
        data: Its ``MjData`` (None: the model's reference configuration ``qpos0``).
        height: Only geoms reaching this height count (the bar's, 20 cm by default), metres.
        exclude_body: Leave out the kinematic tree of this body (the robot carrying the bar).
        wall_thickness: Thickness below which a box is a wall, metres.

    Raises:
        ValueError: If ``exclude_body`` names no body.
    """
    root = None
    if exclude_body is not None:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, exclude_body)
        if body < 0:
            raise ValueError(f"exclude_body {exclude_body!r} is not a body of the model")
        root = int(model.body_rootid[body])
    d = _kinematics(model, data)
    geoms = classify_geoms(
        model, d, height=height, exclude_root=root, wall_thickness=wall_thickness
    )
    walls = [_thin_wall(model, d, g) for g in geoms.walls]
    walls += [w for g in geoms.boxes for w, _ in _box_faces(model, d, g)]
    return Scene([_pole(model, d, g) for g in geoms.poles], walls=walls)


def scene_to_mjcf(
    scene: Scene,
    *,
    floor: WorldGrid | None = None,
    boxes: Sequence[tuple[float, float, float, float]] = (),
    pole_height: float = 0.25,
    wall_height: float = 0.30,
    wall_thickness: float = 0.01,
    bodies: str = "",
    actuators: str = "",
    timestep: float = 0.002,
) -> str:
    """An MJCF document of ``scene``: poles as cylinders, walls as thin boxes, on a floor.

    ``mjcf_to_scene`` of the compiled document gives ``scene`` back (to float rounding).
    Geoms are named ``pole_<i>`` and ``wall_<i>`` in the scene's order.

    Args:
        scene: The poles and walls.
        floor: The floor plane's extent (None: the scene's bounding box plus 1 m a side).
        boxes: Solid box obstacles as axis-aligned footprints (x0, y0, x1, y1), named
            ``box_<i>``; ``mjcf_to_scene`` reads each back as its four faces.
        pole_height: Height of the poles (the paper's 25 cm), metres.
        wall_height: Height of the walls, metres.
        wall_thickness: Thickness of the wall boxes, metres.
        bodies: MJCF to add to the worldbody (a robot carrying the bar, say).
        actuators: MJCF to put inside ``<actuator>``.
        timestep: The physics time step, seconds.

    Returns:
        The document, to pass to ``mujoco.MjModel.from_xml_string``.
    """
    if floor is None:
        pts = [(c.x, c.y) for c in scene.cylinders]
        pts += [p for w in scene.walls for p in (w.start, w.end)]
        pts += [p for b in boxes for p in ((b[0], b[1]), (b[2], b[3]))]
        arr = np.array(pts or [(0.0, 0.0)], dtype=float)
        lo, hi = arr.min(axis=0) - 1.0, arr.max(axis=0) + 1.0
        floor = WorldGrid(
            float(np.ceil((hi[0] - lo[0]) / MAP_RESOLUTION) * MAP_RESOLUTION),
            float(np.ceil((hi[1] - lo[1]) / MAP_RESOLUTION) * MAP_RESOLUTION),
            MAP_RESOLUTION,
            (float(lo[0]), float(lo[1])),
        )
    hw, hh = floor.width / 2, floor.height / 2
    cx, cy = floor.origin[0] + hw, floor.origin[1] + hh
    lines = [
        f'<geom name="floor" type="plane" pos="{cx!r} {cy!r} 0" size="{hw!r} {hh!r} 0.05"'
        ' material="floor"/>',
    ]
    for i, c in enumerate(scene.cylinders):
        lines.append(
            f'<geom name="pole_{i}" type="cylinder" size="{c.radius!r} {pole_height / 2!r}"'
            f' pos="{c.x!r} {c.y!r} {pole_height / 2!r}" rgba="0.8 0.8 0.85 1"/>'
        )
    for i, w in enumerate(scene.walls):
        (x0, y0), (x1, y1) = w.start, w.end
        length = math.hypot(x1 - x0, y1 - y0)
        angle = math.atan2(y1 - y0, x1 - x0)
        lines.append(
            f'<geom name="wall_{i}" type="box"'
            f' size="{length / 2!r} {wall_thickness / 2!r} {wall_height / 2!r}"'
            f' pos="{(x0 + x1) / 2!r} {(y0 + y1) / 2!r} {wall_height / 2!r}"'
            f' euler="0 0 {angle!r}" rgba="0.6 0.55 0.5 1"/>'
        )
    for i, (x0, y0, x1, y1) in enumerate(boxes):
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"box {i} must be (x0, y0, x1, y1) with x1 > x0 and y1 > y0")
        lines.append(
            f'<geom name="box_{i}" type="box"'
            f' size="{(x1 - x0) / 2!r} {(y1 - y0) / 2!r} {wall_height / 2!r}"'
            f' pos="{(x0 + x1) / 2!r} {(y0 + y1) / 2!r} {wall_height / 2!r}" rgba="0.7 0.5 0.3 1"/>'
        )
    world = "\n    ".join(lines)
    return f"""<mujoco model="sonar_scene">
  <compiler angle="radian"/>
  <option timestep="{timestep!r}" integrator="implicitfast"/>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.3 0.32 0.35" rgb2="0.25 0.27 0.3"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="{cx!r} {cy!r} 4" dir="0 0 -1" directional="true"/>
    {world}
    {bodies}
  </worldbody>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""


def floor_grid(model: Any, data: Any, geoms: WorldGeoms, site: int) -> WorldGrid:
    """The map's grid: the floor plane's extent, or the obstacles' and the bar's box plus 1 m.

    A plane of size 0 (infinite in MJCF) has no extent; the box around what the sonar can
    see is used then.
    """
    if geoms.floor is not None:
        hx, hy = (float(v) for v in model.geom_size[geoms.floor][:2])
        if hx > 0 and hy > 0:
            cx, cy = (float(v) for v in data.geom_xpos[geoms.floor][:2])
            lo = (cx - hx, cy - hy)
            size = (2 * hx, 2 * hy)
            return _grid(lo, size)
    ids = [*geoms.poles, *geoms.walls, *geoms.boxes]
    pts = np.array([data.geom_xpos[g][:2] for g in ids] + [data.site_xpos[site][:2]], dtype=float)
    lo_arr, hi_arr = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    return _grid((float(lo_arr[0]), float(lo_arr[1])), tuple(hi_arr - lo_arr))


def _grid(lo: tuple[float, float], size: tuple[float, ...]) -> WorldGrid:
    """A world grid from ``lo`` covering ``size``, rounded up to whole cells."""
    nx, ny = (max(1, math.ceil(s / MAP_RESOLUTION - 1e-9)) for s in size)
    return WorldGrid(nx * MAP_RESOLUTION, ny * MAP_RESOLUTION, MAP_RESOLUTION, lo)


def site_pose(data: Any, site: int) -> Pose:
    """The planar pose of a site: its position and the heading of its x axis."""
    xpos = data.site_xpos[site]
    xmat = data.site_xmat[site]
    return Pose(float(xpos[0]), float(xpos[1]), math.atan2(float(xmat[3]), float(xmat[0])))


def _interpolate(a: Pose, b: Pose, u: float) -> Pose:
    return Pose(
        a.x + u * (b.x - a.x),
        a.y + u * (b.y - a.y),
        wrap_angle(a.heading + u * wrap_angle(b.heading - a.heading)),
    )


def _mean_pose(poses: tuple[Pose, ...]) -> Pose:
    x = sum(p.x for p in poses) / len(poses)
    y = sum(p.y for p in poses) / len(poses)
    h = math.atan2(sum(math.sin(p.heading) for p in poses), sum(math.cos(p.heading) for p in poses))
    return Pose(x, y, h)


class MujocoSonar:
    """The sonar bar on a MuJoCo site, acquiring on the board's clock and mapping the floor.

    Call :meth:`update` after every ``mj_step``. A capture starts at the first call; shot k
    fires ``k * timing.listen_s`` later and is simulated from the site's pose at that
    instant (interpolated between physics steps); the reading is ready once the samples
    have crossed the wire and been reconstructed (:class:`SensorTiming`).

    Readings are fused into :attr:`map` at the site's true pose by default
    (``fuse_at="truth"``: the mean of the shot poses), which a real robot does not know.
    ``fuse_at="estimate"`` fuses at what it knows: the odometry given to
    :meth:`update`, corrected by scan-to-map alignment as the env does it
    (:func:`sonar_env.perception.alignment.align_points` of each reading's detections against those
    of earlier readings). The correction is kept as the ``world -> odom`` transform
    (:attr:`odom_correction`), so the odometry may drift on. ``fuse=False`` leaves the map
    to your own localisation.

    What the sonar sees is read from the model once (and again per capture when an
    obstacle is on a moving body): vertical cylinders and capsules (poles), upright boxes
    (thin ones walls, thicker ones their faces that look at the bar), at the bar's
    height; planes are the floor. The robot carrying the site is not seen.

    Args:
        model: The ``mujoco.MjModel``.
        data: Its ``MjData`` (read for the starting configuration; not modified).
        site: The site on the bar: origin at the bar's centre, x axis forward.
        rig: The simulated bar (:meth:`Rig.paper` by default).
        medium: The simulated air (20 C, 50% RH by default).
        sensing_matrix: H in the solver's representation; its grid is the ROI (default:
            the model H of ``roi`` in complex baseband, OMP-C).
        roi: The field of view the model H is built over when no ``sensing_matrix`` is
            given (default :data:`DEFAULT_ROI`; ``sonar_env.tasks.V1_ROI`` for what the v1
            policies were trained on, at 4.4 readings a second instead of 7.1).
        timing: The board's clock (:class:`SensorTiming` defaults).
        world: The map's grid (default: the floor plane's extent, 2.5 cm cells).
        rng: Source of the simulated noise (default: ``np.random.default_rng(0)``).
        fuse: Fuse each reading into :attr:`map`.
        continuous: Acquire back to back (True) or only after :meth:`trigger`.
        sensor: A sensor to share (an env's: its simulator, H and background are used,
            and ``rig``, ``medium`` and ``sensing_matrix`` are then not given); its backend
            must be a :class:`~sonar_env.backends.simulated.SimulatedBackend`.
        fuse_at: "truth" (default: the site's true pose) or "estimate" (the odometry given
            to :meth:`update`, corrected by scan alignment).
        alignment: The alignment's prior and window for ``fuse_at="estimate"`` (default:
            the MuJoCo env's, the narrowest, ``PointAlignmentConfig().for_odometry(0, 0)``:
            wheel and gyro odometry errs by far less than a millimetre between readings).
        rosbag: Also write every reading, its TF and the map to a ROS 2 bag at this new
            folder (:class:`~sonar_env.integrations.ros2.SonarBag`, simulated time; needs
            ``.[ros2]``); call :meth:`close` to finish it.

    Raises:
        ValueError: If ``site`` is not a site of the model, ``sensor`` is not simulated,
            or ``fuse_at`` is neither "truth" nor "estimate".
    """

    def __init__(
        self,
        model: Any,
        data: Any,
        site: str = "sonar_bar",
        *,
        rig: Rig | None = None,
        medium: Medium | None = None,
        sensing_matrix: SensingMatrix | None = None,
        roi: RoiGrid | None = None,
        timing: SensorTiming | None = None,
        world: WorldGrid | None = None,
        rng: np.random.Generator | None = None,
        fuse: bool = True,
        continuous: bool = True,
        sensor: SonarSensor | None = None,
        fuse_at: Literal["truth", "estimate"] = "truth",
        alignment: PointAlignmentConfig | None = None,
        rosbag: str | os.PathLike[str] | None = None,
    ) -> None:
        if fuse_at not in ("truth", "estimate"):
            raise ValueError(f"fuse_at must be 'truth' or 'estimate', got {fuse_at!r}")
        self.model = model
        site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if site_id < 0:
            names = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(model.nsite)
            ]
            raise ValueError(
                f"site {site!r} is not in the model (its sites: {names}); add "
                f'<site name="{site}"/> to the body that carries the bar'
            )
        self.site_id = int(site_id)
        if sensor is not None:
            if not isinstance(sensor.backend, SimulatedBackend):
                raise ValueError(
                    "MujocoSonar simulates its captures: pass a sensor whose backend is a "
                    f"SimulatedBackend, not {type(sensor.backend).__name__}"
                )
            if (
                rig is not None
                or medium is not None
                or sensing_matrix is not None
                or roi is not None
            ):
                raise ValueError(
                    "give either sensor= or rig=/medium=/sensing_matrix=/roi=, not both"
                )
            self.backend, self.sensor = sensor.backend, sensor
            self.rig, self.medium = sensor.backend.rig, sensor.backend.medium
        else:
            self.rig = rig if rig is not None else Rig.paper()
            self.medium = medium if medium is not None else Medium()
            if sensing_matrix is not None and roi is not None:
                raise ValueError("give sensing_matrix= (its grid is the ROI) or roi=, not both")
            H = (
                sensing_matrix
                if sensing_matrix is not None
                else default_sensing_matrix(roi or DEFAULT_ROI, self.rig, self.medium)
            )
            self.backend = SimulatedBackend(Scene(), self.rig, self.medium)
            self.sensor = SonarSensor(
                self.backend, H, background=simulated_background(self.rig, self.medium)
            )
        H = self.sensor.sensing_matrix
        self.timing = timing if timing is not None else SensorTiming()
        self._shots_s, self._transfer_s, self._period_s = self.timing.schedule(self.sensor)
        if self.timing.shots != self.rig.n_tx:
            raise ValueError(
                f"SensorTiming.shots ({self.timing.shots}) must equal the rig's transmitters "
                f"({self.rig.n_tx}): each shot fires one"
            )
        root = int(model.body_rootid[model.site_bodyid[self.site_id]])
        scratch = _kinematics(model, data)
        self.height = float(scratch.site_xpos[self.site_id][2])
        self.geoms = classify_geoms(
            model, scratch, height=self.height, exclude_root=root if root != 0 else None
        )
        ids = (*self.geoms.poles, *self.geoms.walls, *self.geoms.boxes)
        # Obstacles welded to the world never move: read them once.
        self._static = all(model.body_weldid[model.geom_bodyid[g]] == 0 for g in ids)
        self._obstacles = self._read_obstacles(scratch)
        world = world if world is not None else floor_grid(model, scratch, self.geoms, self.site_id)
        self.map = OccupancyMap(world, H.grid)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.fuse = fuse
        self.continuous = continuous
        self.fuse_at = fuse_at
        self.alignment = (
            alignment if alignment is not None else PointAlignmentConfig().for_odometry(0.0, 0.0)
        )
        self.readings = 0
        self._sequence = 0
        self.bag: Any = None
        if rosbag is not None:
            from sonar_env.integrations.ros2 import SonarBag

            self.bag = SonarBag(rosbag, height=self.height)
        self._forget_estimate()
        self._restart(None)

    # ------------------------------------------------------------------ clock
    @property
    def period(self) -> float:
        """Seconds between the starts of consecutive captures (continuous mode)."""
        return self._period_s

    @property
    def latency(self) -> float:
        """Seconds from a capture's first shot to its reading."""
        return self._shots_s + self._transfer_s + self.timing.reconstruction_s

    def trigger(self) -> None:
        """Start one capture at the next :meth:`update` (when not ``continuous``)."""
        self._triggered = True

    def reset(self) -> None:
        """Forget the map, the estimate's correction and any capture in flight."""
        self.map.reset()
        self._forget_estimate()
        self._restart(None)

    @property
    def odom_correction(self) -> Pose:
        """The ``world -> odom`` transform: what alignment has corrected the odometry by."""
        return self._correction

    def close(self) -> None:
        """Finish the ROS 2 bag (``rosbag=``), if any; the sensor keeps working without."""
        if self.bag is not None:
            self.bag.close()
            self.bag = None

    def __enter__(self) -> MujocoSonar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _forget_estimate(self) -> None:
        self._correction = Pose()
        # World points of the detections fused so far, at their estimates: what alignment
        # lays each new reading over.
        self._points = np.zeros((0, 2))

    def _restart(self, start: float | None) -> None:
        self._cycle_start = start
        self._shot_times: list[float] = []
        self._shot_poses: list[Pose] = []
        self._shot_odometry: list[Pose] = []
        self._last_odometry: Pose | None = None
        self._shot_scenes: list[tuple[list[Cylinder], list[Wall], list[Any]]] = []
        self._pending: list[MujocoReading] = []
        self._last: tuple[float, Pose] | None = None
        self._triggered = False

    def update(self, data: Any, odometry: Pose | None = None) -> MujocoReading | None:
        """Advance the sensor to ``data.time``; call it after every physics step.

        Time going backwards (``mj_resetData``) drops the capture in flight and starts a
        new one; the map is kept (call :meth:`reset` to clear it).

        Args:
            data: The ``MjData`` after the step.
            odometry: The robot's odometry pose of the bar (the site) now, in the odometry
                frame; each shot takes it interpolated as the true pose is. Needed with
                ``fuse_at="estimate"``; with "truth" it is only reported (the reading's
                ``odometry``, the bag's ``odom -> sonar_bar``).

        Returns:
            The reading that became available since the last call (the latest one, when a
            long step completed several: all are fused), or None.

        Raises:
            ValueError: If ``fuse_at="estimate"`` and no ``odometry`` is given.
        """
        if odometry is None and self.fuse_at == "estimate":
            raise ValueError(
                "fuse_at='estimate' fuses at the robot's odometry: call "
                "update(data, odometry=...) with the bar's odometry pose"
            )
        t = float(data.time)
        pose = site_pose(data, self.site_id)
        if self._last is not None and t < self._last[0]:
            self._restart(None)
        if self._cycle_start is None and (self.continuous or self._triggered):
            self._cycle_start = t
            self._triggered = False
        last = self._last if self._last is not None else (t, pose)
        last_odometry = self._last_odometry if self._last_odometry is not None else odometry
        while self._cycle_start is not None:
            k = len(self._shot_times)
            if k < self.timing.shots:
                fire = self._cycle_start + k * self.timing.listen_s
                if fire > t:
                    break
                t0, p0 = last
                u = 0.0 if t <= t0 else min(max((fire - t0) / (t - t0), 0.0), 1.0)
                self._shot_times.append(fire)
                self._shot_poses.append(_interpolate(p0, pose, u))
                if odometry is not None and last_odometry is not None:
                    self._shot_odometry.append(_interpolate(last_odometry, odometry, u))
                self._shot_scenes.append(
                    self._obstacles if self._static else self._read_obstacles(data)
                )
                continue
            sent = self._cycle_start + self._shots_s + self._transfer_s
            if sent > t:
                break
            self._pending.append(self._capture(sent + self.timing.reconstruction_s))
            follow = (
                sent if self.timing.overlap_reconstruction else sent + self.timing.reconstruction_s
            )
            self._shot_times, self._shot_poses, self._shot_scenes = [], [], []
            self._shot_odometry = []
            if self.continuous or self._triggered:
                self._cycle_start = follow
                self._triggered = False
            else:
                self._cycle_start = None
        self._last = (t, pose)
        self._last_odometry = odometry
        out = None
        while self._pending and self._pending[0].stamp <= t:
            out = self._pending.pop(0)
            if self.fuse:
                self.map.fuse(out.pose, out.detected)
            self.readings += 1
            if self.bag is not None:
                self._log(out)
        return out

    def _log(self, reading: MujocoReading) -> None:
        """A reading, the bar's TF (estimate and truth) and the map, to the bag."""
        self.bag.reading(
            reading,
            self.sensor.sensing_matrix.grid,
            reading.stamp,
            odometry=reading.odometry,
            truth=reading.true_pose,
        )
        if self.fuse:
            self.bag.map(self.map, reading.stamp)

    # ---------------------------------------------------------------- physics
    def _read_obstacles(self, data: Any) -> tuple[list[Cylinder], list[Wall], list[Any]]:
        m = self.model
        poles = [_pole(m, data, g) for g in self.geoms.poles]
        walls = [_thin_wall(m, data, g) for g in self.geoms.walls]
        faces = [f for g in self.geoms.boxes for f in _box_faces(m, data, g)]
        return poles, walls, faces

    def _scene(self, obstacles: tuple[list[Cylinder], list[Wall], list[Any]], pose: Pose) -> Scene:
        poles, walls, faces = obstacles
        # Only the faces that look at the bar echo: the simulator's image-source walls
        # would otherwise return a box's far side through the box.
        here = np.array([pose.x, pose.y])
        seen = [w for w, n in faces if float(np.dot(here - np.asarray(w.start), n)) > 0.0]
        return Scene(poles, walls=[*walls, *seen])

    def _capture(self, stamp: float) -> MujocoReading:
        """The capture of the shots just fired, each row from its own pose, reconstructed."""
        sim = self.backend.simulator
        rows = []
        for k, (pose, obstacles) in enumerate(
            zip(self._shot_poses, self._shot_scenes, strict=True)
        ):
            rows.append(sim.acquire(self._scene(obstacles, pose), pose, self.rng)[k])
        echoes = np.stack(rows)
        shot_poses = tuple(self._shot_poses)
        tag = _mean_pose(shot_poses)
        odometry = (
            _mean_pose(tuple(self._shot_odometry))
            if len(self._shot_odometry) == len(shot_poses)
            else None
        )
        self._sequence += 1
        acquisition = Acquisition(
            echoes=echoes,
            sample_rate=self.rig.sample_rate,
            pose=tag,
            temperature_c=self.medium.temperature_c,
            timestamp=self._shot_times[0],
            meta={"backend": "mujoco", "sequence": self._sequence},
        )
        r = self.sensor.reconstruct(acquisition, tag)
        detections = self.sensor.sensing_matrix.grid.centers[r.detected]
        fused = tag
        if self.fuse_at == "estimate":
            assert odometry is not None  # update() refuses a step without odometry
            fused = self._estimate(odometry, detections)
        points = fused.to_world(detections)
        return MujocoReading(
            fused,
            r.image,
            r.detected,
            r.reconstruction,
            acquisition,
            stamp=stamp,
            shot_times=tuple(self._shot_times),
            shot_poses=shot_poses,
            points=points.reshape(-1, 2),
            true_pose=tag,
            odometry=odometry,
        )

    def _estimate(self, odometry: Pose, detections: NDArray[np.float64]) -> Pose:
        """The odometry in the world, corrected by aligning the detections with earlier ones.

        The prior is the last correction applied to this reading's odometry; each reading is
        one step of the alignment's random walk (``moves=1``), as each is a fresh look at
        the same world a fraction of a second after the last.
        """
        c = self._correction
        prior = c.compose(odometry.x, odometry.y, odometry.heading)
        estimate = align_points(prior, detections, self._points, self.alignment, 1)
        inverse = odometry.inverse()
        self._correction = estimate.compose(inverse.x, inverse.y, inverse.heading)
        if len(detections):
            self._points = np.concatenate([self._points, estimate.to_world(detections)])
        return estimate

    # ------------------------------------------------------------ ground truth
    def truth(self, data: Any) -> NDArray[np.float64]:
        """Centres of the pole geoms (``geoms.poles`` order), shape (n, 2)."""
        return np.array([data.geom_xpos[g][:2] for g in self.geoms.poles], dtype=float).reshape(
            -1, 2
        )

    def score(self, data: Any, tolerance: float = 0.03) -> matching.MatchScore:
        """The map's blobs matched one to one to the pole geoms (the v1 score).

        ``resolved[i]`` is pole geom ``geoms.poles[i]``; blobs on walls and box faces are
        not false positives.
        """
        _, walls, faces = self._read_obstacles(data)
        segments = matching.wall_segments((*walls, *(w for w, _ in faces)))
        return matching.score(
            self.map.log_odds,
            self.map.world,
            self.map.config.occupied,
            self.truth(data),
            tolerance,
            segments,
        )
