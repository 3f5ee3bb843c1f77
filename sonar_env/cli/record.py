"""`sonar-env record`: every acquisition of a session on the board, to an HDF5 recording.

``sonar-env record --port URL --out run.h5 [--motion M] [--poses FILE | --policy P
--episodes N --seed S] [--rosbag DIR]``

* ``--poses FILE``: a pose grid (JSON list of ``[x, y, heading_deg]``, or one
  ``x,y,heading_deg`` per line); the bar is moved to each and fired ``--repeats`` times.
  Replayed with ``ReplayBackend(run.h5, mode="nearest")`` it is an offline env of the
  scene.
* ``--policy P``: ``N`` episodes of a policy in the env, on episode seeds drawn from ``S``
  as ``sonar-env evaluate`` draws them; ``sonar-env evaluate --backend replay:run.h5``
  with the same policy and seed then sees the same observations.

The env is SonarMapping-v0 with ``reward="infogain"`` (:func:`make_env`); each episode starts
at ``--start``. On the emulator the ground-truth scene is read back (GET_SCENE) and kept in
the file, and the env scores the episodes against it.

``--rosbag DIR`` also writes the session as a ROS 2 bag (``.[ros2]``,
:class:`~sonar_env.integrations.ros2.SonarBag`), stamped on the board's capture clock
(each acquisition's timestamp): every capture, its reconstruction's detections, the bar's
TF and the map. With ``--policy`` these are the env's (its map, fused at its estimate, the
odometry as ``odom -> sonar_bar``, the emulated bar's true pose beside them); with
``--poses`` each capture is reconstructed with the env's H (the model H of the v1 field of
view, or ``--sensing-matrix``) and fused at its pose into a map around the poses.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.backends.base import AcquisitionBackend
from sonar_env.envs import NEWEST, VERSIONS, env_id
from sonar_env.geometry import Pose
from sonar_env.progress import add_progress_argument
from sonar_env.scene import Scene


def make_env(
    backend: AcquisitionBackend,
    sensing_matrix: Any = None,
    background: Any = None,
    version: str = "v1",
) -> Any:
    """The env a policy recording runs in (and its replay must use: see agents.evaluate).

    SonarMapping ``version``'s cluster task on the backend, with the ground-truth-free
    reward: the board's frame origin is the start pose, 0.3 m in from the map's -x edge.
    """
    import gymnasium as gym

    from sonar_env.envs import env_id, register_envs

    register_envs()
    return gym.make(
        env_id(version),
        task="cluster",
        backend=backend,
        reward="infogain",
        sensing_matrix=sensing_matrix,
        background=background,
    )


def load_poses(path: str | Path) -> list[Pose]:
    """A pose grid: JSON ``[[x, y, heading_deg], ...]`` or ``x,y,heading_deg`` lines.

    Raises:
        ValueError: On a file that is neither, naming the bad entry.
    """
    text = Path(path).read_text()
    try:
        items = json.loads(text)
    except json.JSONDecodeError:
        items = [
            [v for v in line.replace(",", " ").split()]
            for line in text.splitlines()
            if line.strip() and not line.lstrip().startswith("#")
        ]
    poses = []
    for i, item in enumerate(items):
        try:
            x, y, h = (float(v) for v in item)
            poses.append(Pose(x, y, math.radians(h)))
        except (TypeError, ValueError):
            raise ValueError(
                f"{path}: pose {i} must be three numbers x, y (metres), heading (degrees), "
                f"got {item!r}"
            ) from None
    if not poses:
        raise ValueError(f"{path} holds no pose")
    return poses


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env record`."""
    parser.add_argument("--port", required=True, help="the board's serial port or URL (required)")
    parser.add_argument("--out", required=True, help="the recording to write, *.h5 (required)")
    parser.add_argument(
        "--motion",
        default="auto",
        help="what moves the bar: sim, operator or grbl:URL; auto is sim on the emulator "
        "and operator on a board (default: %(default)s)",
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--poses",
        help="a pose-grid file to visit, JSON or x,y,heading_deg lines (this or --policy; "
        "no default)",
    )
    what.add_argument(
        "--policy",
        help="a policy to run in SonarMapping-v1 (cluster): static, random, heuristic, nbv, "
        "openloop, ppo, ppo_infogain or a model path (this or --poses; no default)",
    )
    from agents.policy_files import add_trust_argument

    add_trust_argument(parser)
    parser.add_argument(
        "--episodes", type=int, default=1, help="policy episodes (default: %(default)s)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the episode seeds (default: %(default)s)"
    )
    parser.add_argument(
        "--repeats", type=int, default=1, help="captures per pose of --poses (default: %(default)s)"
    )
    parser.add_argument(
        "--start",
        default="0,0,0",
        help="the pose each episode starts at, X,Y,HEADING_DEG (default: %(default)s)",
    )
    parser.add_argument(
        "--env",
        choices=sorted(VERSIONS),
        default=NEWEST,
        help="the SonarMapping version a --policy runs in (default: %(default)s)",
    )
    parser.add_argument(
        "--sensing-matrix",
        default=None,
        help="a calibration file (sonar-env calibrate) for the env's reconstructions "
        "(default: the model H)",
    )
    parser.add_argument(
        "--timeout", type=float, default=2.0, help="board reply timeout, s (default: %(default)s)"
    )
    parser.add_argument(
        "--rosbag",
        default=None,
        help="also write the session as a ROS 2 bag at this new folder, on the board's clock "
        "(needs .[ros2]; default: none)",
    )
    add_progress_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env record`."""
    from sonar_env.backends.recording import RecordingBackend, RecordingWriter
    from sonar_env.board import BoardBackend
    from sonar_env.cli.calibrate import hello_dict, parse_pose
    from sonar_env.motion import PositionedBackend, motion_from_spec

    if args.episodes < 1 or args.repeats < 1:
        raise ValueError("--episodes and --repeats must be positive integers")
    start = parse_pose(args.start)
    poses = load_poses(args.poses) if args.poses else None
    if args.rosbag and Path(args.rosbag).exists():
        # Checked before the board is opened; the bag itself is made once it answers, so a
        # board that fails leaves no empty bag behind.
        raise ValueError(f"--rosbag {args.rosbag} exists: a ROS 2 bag is written to a new folder")
    bag = None
    board = BoardBackend(args.port, timeout=args.timeout)
    try:
        if args.rosbag:
            from sonar_env.integrations.ros2 import SonarBag

            bag = SonarBag(args.rosbag)
        spec = args.motion
        if spec == "auto":
            spec = "sim" if board.is_emulator else "operator"
        if spec == "sim" and not board.is_emulator:
            raise ValueError(
                "--motion sim moves only the emulated bar; a real bar is moved with "
                "--motion operator or --motion grbl:URL"
            )
        motion = motion_from_spec(spec) if spec.startswith("grbl:") else None
        motion = motion or motion_from_spec(spec, start=start)
        scene = board.get_scene() if board.is_emulator else None
        meta = {
            "command": " ".join(sys.argv),
            "motion": spec,
            "policy": args.policy,
            "episodes": args.episodes if args.policy else 0,
            "seed": args.seed,
            "start_pose": [start.x, start.y, start.heading],
            "poses_file": str(args.poses) if args.poses else None,
            "sensing_matrix": args.sensing_matrix,
            "env": env_id(args.env),
        }
        writer = RecordingWriter(
            args.out,
            n_tx=board.n_tx,
            n_rx=board.n_rx,
            n_samples=board.n_samples,
            sample_rate=board.sample_rate,
            rig=hello_dict(board),
            scene=scene,
            meta=meta,
        )
        backend = RecordingBackend(PositionedBackend(board, motion), writer)
        if poses is not None:
            bagged = None if bag is None else PosesToBag(bag, board, args.sensing_matrix, poses)
            _record_poses(backend, poses, args.repeats, not args.no_progress, bagged)
        else:
            _record_policy(backend, args, start, scene, bag, board.is_emulator)
        count = writer.count
        # The file's ground truth is the scene at the start: every capture must have seen it.
        after = board.get_scene() if scene is not None else None
        backend.close()
    except BaseException:
        board.close()
        raise
    finally:
        if bag is not None:
            bag.close()
    if after is not None and after != scene:
        from sonar_env.backends.recording import RecordingError

        raise RecordingError(
            f"the emulator's scene changed while {args.out} was recorded (a SET_SCENE from "
            "another program on its port): the file's ground truth is the scene at the start, "
            "which not every capture saw; record again with nothing else talking to the board"
        )
    print(f"wrote {args.out}: {count} acquisitions")
    if bag is not None:
        print(f"wrote {args.rosbag}: a ROS 2 bag of {bag.messages} messages")
    return 0


class PosesToBag:
    """Reconstructs each capture of a pose grid and writes it, and the map, to a ROS 2 bag.

    Args:
        bag: The bag (a :class:`~sonar_env.integrations.ros2.SonarBag`).
        board: The board the captures come from (its emulator flag picks the background).
        sensing_matrix: A calibration file, or None for the env's model H of the v1 ROI.
        poses: The grid: the map covers them and 1 m around.
    """

    def __init__(
        self, bag: Any, board: AcquisitionBackend, sensing_matrix: str | None, poses: list[Pose]
    ) -> None:
        from sonar_env.acoustics import Medium, Rig
        from sonar_env.integrations.replay_path import area_around
        from sonar_env.perception.mapping import OccupancyMap
        from sonar_env.perception.sensor import SonarSensor

        H, background = _sensing(sensing_matrix)
        if H is None:
            from sonar_env.sensing.model import default_sensing_matrix, simulated_background
            from sonar_env.tasks import V1_ROI

            rig, medium = Rig.paper(), Medium()
            H = default_sensing_matrix(V1_ROI, rig, medium)
            # As the env does: the simulated rig's background is the emulator's.
            if getattr(board, "is_emulator", False):
                background = simulated_background(rig, medium)
        self.bag = bag
        self.sensor = SonarSensor(board, H, background=background)
        self.map = OccupancyMap(area_around([(p.x, p.y) for p in poses], 1.0), H.grid)

    def write(self, acquisition: Any, commanded: Pose) -> None:
        """Reconstruct ``acquisition``, fuse it at its pose, write it and the map."""
        pose = acquisition.pose if acquisition.pose is not None else commanded
        reading = self.sensor.reconstruct(acquisition, pose)
        self.map.fuse(pose, reading.detected)
        self.bag.reading(reading, self.sensor.sensing_matrix.grid, acquisition.timestamp)
        self.bag.map(self.map, acquisition.timestamp)


def _sensing(path: str | None) -> tuple[Any, Any]:
    """The calibration file's H (in the solver's baseband) and background, or (None, None)."""
    if not path:
        return None, None
    from sonar_env.sensing.model import load_calibration

    return load_calibration(path)


def _record_poses(
    backend: Any, poses: list[Pose], repeats: int, progress: bool, bag: PosesToBag | None
) -> None:
    from sonar_env.progress import progress_bar

    for i, pose in enumerate(progress_bar(poses, desc="recording", enabled=progress)):
        backend.step = i
        for _ in range(repeats):
            acquisition = backend.acquire(pose, None)
            if bag is not None:
                bag.write(acquisition, pose)


def _record_policy(
    backend: Any,
    args: argparse.Namespace,
    start: Pose,
    scene: Scene | None,
    bag: Any = None,
    emulator: bool = False,
) -> None:
    from agents.policies import load_policy
    from agents.seeding import episode_seeds
    from sonar_env.progress import progress_bar

    sensing_matrix, background = _sensing(args.sensing_matrix)
    env = make_env(backend, sensing_matrix, background, args.env)
    policy = load_policy(args.policy, task="cluster", seed=args.seed, trusted=args.trust_policy)
    # The emulator's scene stays in the file: the env on a board knows no ground truth.
    options: dict[str, Any] = {"pose": start}
    seeds = episode_seeds(args.seed, args.episodes)
    bar = progress_bar(seeds, desc="recording", enabled=not args.no_progress)
    for episode, ep_seed in enumerate(bar):
        backend.episode, backend.step = episode, 0
        obs, _ = env.reset(seed=ep_seed, options=options)
        last = _bag_reading(bag, env.unwrapped, None, emulator)
        done, state, first = False, None, True
        while not done:
            action, state = policy.predict(
                obs, state=state, episode_start=np.array([first]), deterministic=True
            )
            first = False
            backend.step += 1
            obs, _, terminated, truncated, _ = env.step(action)
            last = _bag_reading(bag, env.unwrapped, last, emulator)
            done = terminated or truncated


def _bag_reading(bag: Any, env: Any, last: Any, emulator: bool) -> Any:
    """Write the env's newest reading (if it is new) and its map to ``bag``; return it."""
    reading = env.last_reading
    if bag is None or reading is None or reading is last:
        return reading
    acquisition = reading.acquisition
    stamp = acquisition.timestamp if acquisition is not None else time.time()
    bag.reading(
        reading,
        env.roi,
        stamp,
        estimate=env.pose,  # after the env's alignment: where the reading was fused
        odometry=reading.pose,  # the believed pose it was taken at, before alignment
        truth=env.true_pose if emulator else None,  # a real bar's truth is unknown
    )
    bag.map(env.map, stamp)
    return reading
