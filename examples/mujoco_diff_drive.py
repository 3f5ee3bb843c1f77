"""The sonar as a MuJoCo sensor on a differential-drive robot, mapping a room.

A robot with two hinge-driven wheels and a caster carries the bar through a walled room
with poles and a box. The v1 heuristic (``agents.load_policy("heuristic")``) picks each
next motion from the map; a controller on wheel and gyro odometry drives the wheels there.
The sonar runs on the board's clock the whole time (a capture every 0.23 s, each shot from
the pose the bar has when it fires) and fuses every reading into its map.

Run: ``MUJOCO_GL=egl .venv/bin/python examples/mujoco_diff_drive.py`` (needs the
``.[mujoco]`` extra; headless; about 10 s). Prints the map's score and writes
``runs/mujoco_diff_drive.png``: the robot in MuJoCo, the map against the truth, and the
ROS OccupancyGrid the map exports. ``--rosbag DIR`` also writes a ROS 2 bag (``.[ros2]``),
``--mcap FILE`` a Foxglove log, ``--fuse-at estimate`` fuses at the odometry corrected by
scan alignment instead of the bar's true pose.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import mujoco
import numpy as np

from agents import load_policy
from sonar_env import Pose, Scene
from sonar_env.blas import single_thread_blas
from sonar_env.envs.mujoco_mapping import v1_observation
from sonar_env.integrations.diff_drive import DiffDrive, DiffDriveConfig, diff_drive_mjcf
from sonar_env.integrations.mujoco import MujocoSonar, scene_to_mjcf
from sonar_env.perception.mapping import WorldGrid
from sonar_env.robot import Command, target_pose
from sonar_env.tasks import V1_ROI
from sonar_env.tasks.layouts import box_walls

#: The room (1.8 x 1.6 m), its poles (from the start, the pole at (1.22, 1.0) hides behind
#: the one at (1.15, 1.0)) and a box in a corner.
ROOM = (0.2, 0.2, 2.0, 1.8)
POLES = [(1.15, 1.00), (1.22, 1.00), (1.10, 0.88), (1.25, 1.30), (1.30, 0.62)]
BOX = (1.60, 1.35, 1.80, 1.60)
START = Pose(0.55, 1.0, 0.0)
WORLD = WorldGrid(2.2, 2.0, 0.025)


def build() -> tuple[Any, Any, Scene]:
    """The MuJoCo model and data of the room with the robot, and the room's Scene."""
    scene = Scene(POLES, walls=box_walls(ROOM))
    body, actuators = diff_drive_mjcf(START)
    xml = scene_to_mjcf(scene, floor=WORLD, boxes=[BOX], bodies=body, actuators=actuators)
    # A camera above the room, for the figure.
    xml = xml.replace(
        "<worldbody>",
        '<worldbody>\n    <camera name="top" pos="1.1 -0.6 2.6" xyaxes="1 0 0 0 0.82 0.57"/>',
    )
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, scene


@dataclass
class RoomRun:
    """One run of the example: the MuJoCo state, the sensor and what the robot did.

    Attributes:
        model: The MuJoCo model.
        data: Its data at the end of the run.
        scene: The room's Scene (the truth).
        sonar: The sensor, its map as the run left it (its bag, if any, closed).
        robot: The robot's odometry and controller.
        path: The bar's true pose after each action.
        odometry: The bar's odometry pose after each action.
        actions: The policy's actions, by name.
        log_messages: Messages written to the MCAP log and to the ROS 2 bag (0 for none).
        fused_error: Per reading, metres from the pose it was fused at to the bar's true one.
        odometry_error: Per reading, metres from its odometry pose to the true one.
    """

    model: Any
    data: Any
    scene: Scene
    sonar: MujocoSonar
    robot: DiffDrive
    path: list[Pose]
    odometry: list[Pose]
    actions: list[str]
    log_messages: tuple[int, int] = (0, 0)
    fused_error: list[float] = field(default_factory=list)
    odometry_error: list[float] = field(default_factory=list)


def simulate(
    policy_name: str,
    max_actions: int,
    mcap: Path | None = None,
    rosbag: Path | None = None,
    fuse_at: Literal["truth", "estimate"] = "truth",
    gyro: bool = True,
) -> RoomRun:
    """Map the room with a v1 policy, logging to MCAP and a ROS 2 bag if asked.

    ``gyro=False`` runs the robot on wheel odometry alone, which drifts by degrees.
    """
    model, data, scene = build()
    # The v1 field of view, which the v1 policies were trained on (4.4 readings a second).
    sonar = MujocoSonar(
        model,
        data,
        site="sonar_bar",
        roi=V1_ROI,
        world=WORLD,
        rng=np.random.default_rng(0),
        fuse_at=fuse_at,
        rosbag=rosbag,
    )
    robot = DiffDrive(model, data, DiffDriveConfig(gyro=gyro))
    policy = load_policy(policy_name, task="room")
    path, odometry = [robot.true_pose(data)], [robot.odometry]
    log = None
    if mcap is not None:
        from sonar_env.integrations.mcap import McapLog

        mcap.parent.mkdir(parents=True, exist_ok=True)
        log = McapLog(mcap)

    fused_error: list[float] = []
    odometry_error: list[float] = []

    def step(d: Any) -> None:
        # The controller has just updated the odometry for this step.
        reading = sonar.update(d, odometry=robot.odometry)
        if reading is not None and reading.true_pose is not None:
            t, o = reading.true_pose, reading.odometry
            fused_error.append(math.hypot(reading.pose.x - t.x, reading.pose.y - t.y))
            odometry_error.append(math.hypot(o.x - t.x, o.y - t.y) if o is not None else 0.0)
        if reading is not None and log is not None:
            log.reading(reading)
            log.grid(sonar.map, reading.stamp)

    robot.settle(data, 0.3, on_step=step)
    actions: list[str] = []
    start = True
    for _ in range(max_actions):
        # Wait for a reading taken where the robot now stands, then ask the policy.
        seen = sonar.readings
        while sonar.readings < seen + 2:
            robot.settle(data, model.opt.timestep, on_step=step)
        obs = v1_observation(sonar.map, robot.odometry)
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        a = Command(int(np.asarray(action).reshape(-1)[0]))
        actions.append(a.name)
        if a is Command.STOP:
            break
        if a is not Command.ACQUIRE:
            robot.drive_to(data, target_pose(robot.odometry, a), on_step=step)
        path.append(robot.true_pose(data))
        odometry.append(robot.odometry)
    messages = [0, 0]
    if log is not None:
        log.close()
        messages[0] = log.messages
    if sonar.bag is not None:
        messages[1] = sonar.bag.messages
        sonar.close()
    return RoomRun(
        model,
        data,
        scene,
        sonar,
        robot,
        path,
        odometry,
        actions,
        (messages[0], messages[1]),
        fused_error,
        odometry_error,
    )


def run(
    policy_name: str,
    max_actions: int,
    out: Path,
    mcap: Path | None = None,
    rosbag: Path | None = None,
    fuse_at: Literal["truth", "estimate"] = "truth",
    gyro: bool = True,
) -> int:
    """Map the room with a v1 policy; print the score; write the figure (and the logs)."""
    wall = time.perf_counter()
    single_thread_blas()  # small matrices: threaded BLAS only fights for the cores
    r = simulate(policy_name, max_actions, mcap, rosbag, fuse_at, gyro)
    score = r.sonar.score(r.data, tolerance=0.03)
    truth = r.robot.true_pose(r.data)
    error = math.hypot(truth.x - r.robot.odometry.x, truth.y - r.robot.odometry.y)
    print(
        f"map score: {int(score.resolved.sum())}/{len(score.resolved)} poles resolved, "
        f"{score.false_positives} false positives, exact map {score.exact} "
        f"(fused at the {fuse_at})"
    )
    print(
        f"{len(r.actions)} actions ({', '.join(r.actions)}); {r.sonar.readings} readings in "
        f"{r.data.time:.1f} s simulated ({time.perf_counter() - wall:.1f} s wall); "
        f"odometry error {100 * error:.1f} cm"
    )
    print(
        f"readings fused {1000 * np.mean(r.fused_error):.1f} mm from the bar's true pose on "
        f"average (max {1000 * np.max(r.fused_error):.1f}); their odometry "
        f"{1000 * np.mean(r.odometry_error):.1f} mm (max {1000 * np.max(r.odometry_error):.1f})"
    )
    figure(r.model, r.data, r.sonar, r.scene, r.path, r.odometry, out)
    print(f"figure: {out}")
    if mcap is not None:
        print(f"MCAP log for Foxglove: {mcap} ({r.log_messages[0]} messages)")
    if rosbag is not None:
        print(f"ROS 2 bag: {rosbag} ({r.log_messages[1]} messages)")
    return 0


def figure(
    model: Any,
    data: Any,
    sonar: MujocoSonar,
    scene: Scene,
    path: list[Pose],
    odometry: list[Pose],
    out: Path,
) -> None:
    """A strip: the MuJoCo view, the map against the truth, the exported OccupancyGrid."""
    panels = 3
    image = None
    try:
        renderer = mujoco.Renderer(model, 480, 640)
        renderer.update_scene(data, camera="top")
        image = renderer.render()
        renderer.close()
    except Exception as exc:  # no OpenGL here (set MUJOCO_GL=egl): draw the other two
        print(f"no MuJoCo render ({type(exc).__name__}): set MUJOCO_GL=egl for the first panel")
        panels = 2
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.8))
    axes = list(np.atleast_1d(axes))
    if image is not None:
        ax = axes.pop(0)
        ax.imshow(image)
        ax.set_title("MuJoCo: the robot in the room")
        ax.axis("off")
    w = sonar.map.world
    extent = (w.origin[0], w.origin[0] + w.width, w.origin[1], w.origin[1] + w.height)
    ax = axes[0]
    ax.imshow(sonar.map.probability, origin="lower", extent=extent, cmap="gray_r", vmin=0, vmax=1)
    truth = scene.centers
    resolved = sonar.score(data, tolerance=0.03).resolved
    ax.scatter(
        *truth[resolved].T, s=80, facecolors="none", edgecolors="tab:green", label="pole, found"
    )
    ax.scatter(
        *truth[~resolved].T, s=80, facecolors="none", edgecolors="tab:red", label="pole, missed"
    )
    for wl in scene.walls:
        ax.plot(*zip(wl.start, wl.end, strict=True), color="tab:brown", lw=2)
    bx = [BOX[0], BOX[2], BOX[2], BOX[0], BOX[0]]
    by = [BOX[1], BOX[1], BOX[3], BOX[3], BOX[1]]
    ax.plot(bx, by, color="tab:brown", lw=2)
    ax.plot(
        [p.x for p in path], [p.y for p in path], "-", color="tab:blue", lw=1, label="bar (true)"
    )
    ax.plot(
        [p.x for p in odometry],
        [p.y for p in odometry],
        ":",
        color="tab:orange",
        lw=1,
        label="bar (odometry)",
    )
    ax.set_title("sonar map against the truth")
    ax.set_xlim(ROOM[0] - 0.1, ROOM[2] + 0.1)
    ax.set_ylim(ROOM[1] - 0.1, ROOM[3] + 0.1)
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=7)
    grid = sonar.map.to_occupancy_grid()
    shape = (grid["info"]["height"], grid["info"]["width"])
    cells = np.asarray(grid["data"]).reshape(shape).astype(float)
    cells[cells < 0] = np.nan
    ax = axes[1]
    ax.imshow(cells, origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=100)
    ax.set_title("nav_msgs/OccupancyGrid (0-100; unknown blank)")
    ax.set_xlim(ROOM[0] - 0.1, ROOM[2] + 0.1)
    ax.set_ylim(ROOM[1] - 0.1, ROOM[3] + 0.1)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def compare(policy_name: str, task: str, split: str, episodes: int, seed: int) -> int:
    """The policy in SonarMapping-v1 and in SonarMappingMujoco-v1 on the same layouts."""
    import gymnasium as gym

    from agents.rollouts import Episode, summarise
    from agents.seeding import episode_seeds

    single_thread_blas()
    seeds = episode_seeds(seed, episodes)
    print(f"{policy_name} on {task}/{split}, {episodes} episodes (seed {seed}):")
    for env_id in ("sonar_env/SonarMapping-v1", "sonar_env/SonarMappingMujoco-v1"):
        policy = load_policy(policy_name, task=task)
        env = gym.make(env_id, task=task, split=split)
        wall, eps, sim, blocked, error = time.perf_counter(), [], 0.0, 0, []
        for s in seeds:
            obs, info = env.reset(seed=int(s))
            start, total, actions = True, 0.0, []
            while True:
                a, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
                start = False
                actions.append(int(np.asarray(a).item()))
                obs, r, term, trunc, info = env.step(actions[-1])
                total += float(r)
                blocked += bool(info["blocked"])
                if term or trunc:
                    break
            sim += info.get("sim_time", 0.0)
            error.append(float(np.hypot(*(info["pose"][:2] - info["true_pose"][:2]))))
            eps.append(Episode.from_info(s, info, total, actions))
        env.close()
        m = summarise(eps, seed)
        print(
            f"  {env_id}: shadowed resolved {m['shadowed_resolved_rate']:.2f}, exact map "
            f"{m['exact_map_rate']:.2f} {m['exact_map_ci']}, F1 {m['f1']:.2f}, FP/episode "
            f"{m['fp_per_episode']:.2f}, moves {m['moves_mean']:.1f}, path "
            f"{m['path_length_mean']:.2f} m, blocked {blocked}, final pose error "
            f"{100 * float(np.mean(error)):.1f} cm, {sim / episodes:.0f} s simulated per "
            f"episode, {time.perf_counter() - wall:.0f} s wall"
        )
    return 0


def main() -> int:
    """Parse the two options and run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--policy",
        default="heuristic",
        help="a v1 policy of agents.load_policy: heuristic, nbv, ppo, ... (default heuristic)",
    )
    parser.add_argument(
        "--actions", type=int, default=30, help="most actions the policy may take (default 30)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/mujoco_diff_drive.png"),
        help="where the figure goes (default runs/mujoco_diff_drive.png)",
    )
    parser.add_argument(
        "--mcap",
        type=Path,
        default=None,
        help="also write the run as an MCAP log for Foxglove (needs .[mcap]; default: none)",
    )
    parser.add_argument(
        "--rosbag",
        type=Path,
        default=None,
        help="also write the run as a ROS 2 bag at this new folder (needs .[ros2]; default: none)",
    )
    parser.add_argument(
        "--fuse-at",
        choices=("truth", "estimate"),
        default="truth",
        help="fuse each reading at the bar's true pose or at the odometry corrected by scan "
        "alignment (default truth)",
    )
    parser.add_argument(
        "--wheels-only",
        action="store_true",
        help="odometry from the wheels alone, no gyro: it drifts by degrees (default: "
        "wheels and gyro)",
    )
    parser.add_argument(
        "--compare",
        type=int,
        default=0,
        metavar="EPISODES",
        help="instead: evaluate --policy in SonarMapping-v1 and SonarMappingMujoco-v1 on "
        "EPISODES shared layouts (default 0: run the example)",
    )
    parser.add_argument("--task", default="cluster", help="--compare's v1 task (default cluster)")
    parser.add_argument(
        "--split", default="test", help="--compare's split, train or test (default test)"
    )
    parser.add_argument("--seed", type=int, default=0, help="--compare's seed (default 0)")
    args = parser.parse_args()
    if args.actions < 1 or args.compare < 0:
        raise SystemExit("sonar-env: error: --actions must be >= 1 and --compare >= 0")
    if args.compare:
        return compare(args.policy, args.task, args.split, args.compare, args.seed)
    return run(
        args.policy,
        args.actions,
        args.out,
        args.mcap,
        args.rosbag,
        args.fuse_at,
        not args.wheels_only,
    )


if __name__ == "__main__":
    raise SystemExit(main())
