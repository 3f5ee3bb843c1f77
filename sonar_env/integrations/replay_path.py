"""`sonar-env replay-path`: the sonar along a path a real robot drove, from its ROS 2 bag.

``sonar-env replay-path --bag IN --odom-topic /odom [--tf-frame base_link --mount X,Y,YAW]
--scene scene.json --out OUT``

Reads the robot's poses from ``IN`` (``nav_msgs/msg/Odometry``,
``geometry_msgs/msg/PoseStamped``, or ``tf2_msgs/msg/TFMessage`` with ``--tf-frame``),
puts the bar on the robot at ``--mount`` (in the robot's frame: x forward, y left, yaw
counter-clockwise), and simulates it in ``scene.json`` on the board's clock
(:class:`~sonar_env.integrations.timing.SensorTiming`: one capture per board period,
each shot from the pose the bar had when it fired, as ``MujocoSonar`` does), reconstructs
each capture (OMP-C on the model H of the v1 field of view, ``sonar_env.tasks.V1_ROI``) and
fuses it into a map at the recorded pose. Writes ``OUT/bag`` (a ROS 2 bag of
:mod:`sonar_env.integrations.ros2`'s topics, stamped on the input bag's clock) and
``OUT/map.png`` (the map with the path). What it would map is what this sonar sees along
that path, the cheapest sim-to-real step.

A path outside the scene's area (its obstacles' bounding box plus ``--margin``), a bag
without the topic, and a topic of another type are each a one-line error (exit 2) naming
the bag's topics.
"""

from __future__ import annotations

import argparse
import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.geometry import Pose, wrap_angle
from sonar_env.perception.mapping import OccupancyMap, WorldGrid
from sonar_env.scene import Scene

#: The map's cell, metres (the v1 observation's and the MuJoCo sensor's 2.5 cm).
MAP_RESOLUTION = 0.025


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env replay-path`."""
    parser.add_argument("--bag", required=True, help="the robot's ROS 2 bag (required)")
    parser.add_argument(
        "--odom-topic",
        required=True,
        help="the topic of the robot's poses: nav_msgs/msg/Odometry, "
        "geometry_msgs/msg/PoseStamped, or tf2_msgs/msg/TFMessage with --tf-frame (required)",
    )
    parser.add_argument(
        "--tf-frame",
        default=None,
        help="for a TF topic, the robot's frame whose transforms are the path (base_link, "
        "say; default: none, the topic is odometry or a pose)",
    )
    parser.add_argument(
        "--mount",
        default="0,0,0",
        help="the bar's pose on the robot, X,Y,YAW in metres and radians, REP 103 axes "
        "(default: %(default)s, the bar at the robot's origin facing forward)",
    )
    parser.add_argument(
        "--scene",
        required=True,
        help="the obstacles, a scene JSON file (sonar_env.scene_io's format; required)",
    )
    parser.add_argument(
        "--out", required=True, help="a new folder for the output bag and map.png (required)"
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=1.0,
        help="the scene's area is its obstacles' bounding box plus this much a side, metres; "
        "the map covers it and the path must stay in it (default: %(default)s)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the simulated noise (default: %(default)s)"
    )


@dataclass(frozen=True)
class ReplayResult:
    """What a replay made.

    Attributes:
        map: The fused map.
        readings: Readings fused.
        path: The bar's pose at each reading (the mean of its shot poses).
        stamps: Each reading's time on the input bag's clock, seconds.
    """

    map: OccupancyMap
    readings: int
    path: tuple[Pose, ...]
    stamps: tuple[float, ...]


def parse_mount(text: str) -> Pose:
    """``X,Y,YAW`` (metres, radians) as a Pose.

    Raises:
        ValueError: If it is not three comma-separated numbers.
    """
    try:
        x, y, yaw = (float(v) for v in text.split(","))
        return Pose(x, y, yaw)
    except ValueError:
        raise ValueError(
            f"--mount must be X,Y,YAW (metres, metres, radians), got {text!r}"
        ) from None


def scene_area(scene: Scene, margin: float) -> WorldGrid:
    """The scene's area: its obstacles' bounding box plus ``margin``, in whole map cells.

    Raises:
        ValueError: If the scene has no obstacle, or ``margin`` is negative.
    """
    pts = [(c.x, c.y) for c in scene.cylinders] + [p for w in scene.walls for p in (w.start, w.end)]
    if not pts:
        raise ValueError("the scene has no obstacle: there is nothing for the sonar to map")
    return area_around(pts, margin)


def area_around(points: Sequence[tuple[float, float]], margin: float) -> WorldGrid:
    """A map grid over the points' bounding box plus ``margin`` a side, in whole cells.

    Raises:
        ValueError: If ``margin`` is negative or there are no points.
    """
    if not margin >= 0:
        raise ValueError(f"--margin must be >= 0 metres, got {margin}")
    if not len(points):
        raise ValueError("an area around no point")
    arr = np.asarray(points, dtype=float).reshape(-1, 2)
    lo = arr.min(axis=0) - margin
    nx, ny = (
        max(1, math.ceil(float(s) / MAP_RESOLUTION - 1e-9)) for s in arr.max(axis=0) + margin - lo
    )
    return WorldGrid(
        nx * MAP_RESOLUTION, ny * MAP_RESOLUTION, MAP_RESOLUTION, (float(lo[0]), float(lo[1]))
    )


def path_pose(path: list[tuple[float, Pose]], times: list[float], t: float) -> Pose:
    """The pose at ``t``, interpolated between the recorded poses around it (held at ends)."""
    i = bisect_right(times, t)
    if i == 0:
        return path[0][1]
    if i == len(path):
        return path[-1][1]
    (t0, a), (t1, b) = path[i - 1], path[i]
    u = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
    return Pose(
        a.x + u * (b.x - a.x),
        a.y + u * (b.y - a.y),
        wrap_angle(a.heading + u * wrap_angle(b.heading - a.heading)),
    )


def _mean_pose(poses: list[Pose]) -> Pose:
    x = sum(p.x for p in poses) / len(poses)
    y = sum(p.y for p in poses) / len(poses)
    h = math.atan2(sum(math.sin(p.heading) for p in poses), sum(math.cos(p.heading) for p in poses))
    return Pose(x, y, h)


def bar_path(path: list[tuple[float, Pose]], mount: Pose | None) -> list[tuple[float, Pose]]:
    """The bar's poses along the robot's: each robot pose composed with the ``mount``."""
    m = mount if mount is not None else Pose()
    return [(t, p.compose(m.x, m.y, m.heading)) for t, p in path]


def check_inside(bar: list[tuple[float, Pose]], world: WorldGrid) -> None:
    """Refuse a path that leaves the scene's area.

    Raises:
        ValueError: If a bar pose lies outside ``world``, naming the first.
    """
    inside = world.contains(np.array([[p.x, p.y] for _, p in bar]))
    if not inside.all():
        t, p = bar[int(np.argmin(inside))]
        x0, y0 = world.origin
        raise ValueError(
            f"the path leaves the scene: the bar at t = {t:.3f} s is at ({p.x:.3f}, {p.y:.3f}) "
            f"m, outside the scene's area x {x0:.2f}..{x0 + world.width:.2f}, y "
            f"{y0:.2f}..{y0 + world.height:.2f} m (its obstacles plus the margin)"
        )


def replay(
    path: list[tuple[float, Pose]],
    scene: Scene,
    world: WorldGrid,
    *,
    mount: Pose | None = None,
    rng: np.random.Generator | None = None,
    bag: Any = None,
) -> ReplayResult:
    """Simulate the bar along a robot's path and fuse its readings into a map.

    Args:
        path: ``(stamp, robot pose)`` in time order
            (:func:`~sonar_env.integrations.ros2.read_path`).
        scene: The obstacles.
        world: The map's grid (:func:`scene_area`).
        mount: The bar's pose in the robot's frame (default: the robot's origin).
        rng: Source of the simulated noise (default ``np.random.default_rng(0)``).
        bag: A :class:`~sonar_env.integrations.ros2.SonarBag` to write each reading to.

    Returns:
        The map and the readings' poses and stamps.

    Raises:
        ValueError: If a bar pose of the path lies outside ``world``, naming the first.
    """
    from recon import SensingMatrix
    from sonar_env.acoustics import Medium, Rig
    from sonar_env.backends.base import Acquisition
    from sonar_env.backends.simulated import SimulatedBackend
    from sonar_env.integrations.timing import SensorTiming
    from sonar_env.perception.sensor import SonarSensor
    from sonar_env.sensing.model import default_sensing_matrix, simulated_background
    from sonar_env.tasks import V1_ROI

    bar = bar_path(path, mount)
    check_inside(bar, world)
    rig, medium = Rig.paper(), Medium()
    H: SensingMatrix = default_sensing_matrix(V1_ROI, rig, medium)
    backend = SimulatedBackend(scene, rig, medium)
    sensor = SonarSensor(backend, H, background=simulated_background(rig, medium))
    timing = SensorTiming()
    shots_s, transfer_s, period_s = timing.schedule(sensor)
    occupancy = OccupancyMap(world, H.grid)
    rng = rng if rng is not None else np.random.default_rng(0)
    times = [t for t, _ in bar]
    start, end = times[0], times[-1]
    poses: list[Pose] = []
    stamps: list[float] = []
    k = 0
    # One capture per board period, while the path lasts to its last shot.
    while start + k * period_s + (timing.shots - 1) * timing.listen_s <= end + 1e-12:
        begin = start + k * period_s
        k += 1
        shot_poses = [
            path_pose(bar, times, begin + j * timing.listen_s) for j in range(timing.shots)
        ]
        # Each shot's row from the pose the bar had when it fired (a moving robot smears).
        echoes = np.stack(
            [backend.simulator.acquire(scene, p, rng)[j] for j, p in enumerate(shot_poses)]
        )
        tag = _mean_pose(shot_poses)
        stamp = begin + shots_s + transfer_s + timing.reconstruction_s
        acquisition = Acquisition(
            echoes=echoes,
            sample_rate=rig.sample_rate,
            pose=tag,
            temperature_c=medium.temperature_c,
            timestamp=begin,
            meta={"backend": "replay-path", "sequence": k},
        )
        reading = sensor.reconstruct(acquisition, tag)
        occupancy.fuse(tag, reading.detected)
        poses.append(tag)
        stamps.append(stamp)
        if bag is not None:
            bag.reading(reading, H.grid, stamp, odometry=tag, truth=tag)
            bag.map(occupancy, stamp)
    return ReplayResult(occupancy, len(poses), tuple(poses), tuple(stamps))


def figure(result: ReplayResult, scene: Scene, robot: list[Pose], out: Path) -> None:
    """The map with the poles, the robot's path and the bar's, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = result.map.world
    extent = (w.origin[0], w.origin[0] + w.width, w.origin[1], w.origin[1] + w.height)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    shown = np.where(result.map.views > 0, result.map.probability, np.nan)
    im = ax.imshow(shown, origin="lower", extent=extent, cmap="gray_r", vmin=0, vmax=1)
    fig.colorbar(im, ax=ax, shrink=0.8, label="occupancy probability (blank: never seen)")
    if scene.cylinders:
        ax.scatter(
            scene.centers[:, 0],
            scene.centers[:, 1],
            s=70,
            facecolors="none",
            edgecolors="tab:red",
            label="pole (scene)",
        )
    for wall in scene.walls:
        ax.plot(*zip(wall.start, wall.end, strict=True), color="tab:brown", lw=2)
    ax.plot([p.x for p in robot], [p.y for p in robot], "-", color="tab:blue", label="robot")
    bar = result.path
    ax.plot([p.x for p in bar], [p.y for p in bar], ".", ms=3, color="tab:orange", label="bar")
    if bar:
        end = bar[-1]
        ax.arrow(
            end.x, end.y, 0.08 * math.cos(end.heading), 0.08 * math.sin(end.heading),
            width=0.004, color="tab:orange",
        )  # fmt: skip
    pts = np.array([[p.x, p.y] for p in [*robot, *bar]] + [list(c) for c in scene.centers])
    lo, hi = pts.min(axis=0) - 0.3, pts.max(axis=0) + 0.3
    ax.set_xlim(max(lo[0], extent[0]), min(hi[0], extent[1]))
    ax.set_ylim(max(lo[1], extent[2]), min(hi[1], extent[3]))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"sonar map along the recorded path ({result.readings} readings)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env replay-path`."""
    from sonar_env.integrations.ros2 import SonarBag, bag_topics, read_path
    from sonar_env.scene_io import load_scene

    mount = parse_mount(args.mount)
    out = Path(args.out)
    path = read_path(args.bag, args.odom_topic, args.tf_frame)
    scene = load_scene(args.scene)
    world = scene_area(scene, args.margin)
    try:
        # Checked before any output is written, so that the error names the input's topics.
        check_inside(bar_path(path, mount), world)
    except ValueError as exc:
        topics = ", ".join(f"{t} ({k})" for t, k in sorted(bag_topics(args.bag).items()))
        raise ValueError(f"{exc}; the bag's topics: {topics}") from None
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--out {out} is not empty: give a new folder")
    out.mkdir(parents=True, exist_ok=True)
    with SonarBag(out / "bag") as bag:
        result = replay(
            path, scene, world, mount=mount, rng=np.random.default_rng(args.seed), bag=bag
        )
        messages = bag.messages
    figure(result, scene, [p for _, p in path], out / "map.png")
    found = result.map.score(scene.centers, 0.03)
    print(
        f"{result.readings} readings along {len(path)} recorded poses "
        f"({path[-1][0] - path[0][0]:.1f} s); poles resolved "
        f"{int(found.resolved.sum())}/{len(found.resolved)}, {found.false_positive_cells} "
        f"false-positive cells"
    )
    print(f"wrote {out / 'bag'} ({messages} messages) and {out / 'map.png'}")
    return 0
