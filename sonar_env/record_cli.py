"""`sonar-env record`: every acquisition of a session on the board, to an HDF5 recording.

``sonar-env record --port URL --out run.h5 [--motion M] [--poses FILE | --policy P
--episodes N --seed S]``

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
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.backends.base import AcquisitionBackend
from sonar_env.geometry import Pose
from sonar_env.scene import Scene


def make_env(
    backend: AcquisitionBackend, sensing_matrix: Any = None, background: Any = None
) -> Any:
    """The env a policy recording runs in (and its replay must use: see agents.evaluate).

    SonarMapping-v1's cluster task on the backend, with the ground-truth-free reward: the
    board's frame origin is the start pose, 0.3 m in from the map's -x edge.
    """
    import gymnasium as gym

    import sonar_env

    return gym.make(
        sonar_env.ENV_ID_V1,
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
        "--sensing-matrix",
        default=None,
        help="a calibration file (sonar-env calibrate) for the env's reconstructions "
        "(default: the model H)",
    )
    parser.add_argument(
        "--timeout", type=float, default=2.0, help="board reply timeout, s (default: %(default)s)"
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar (default: a bar on a terminal)"
    )


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env record`."""
    from sonar_env.board import BoardBackend
    from sonar_env.calibration_cli import hello_dict, parse_pose
    from sonar_env.motion import PositionedBackend, motion_from_spec
    from sonar_env.recording import RecordingBackend, RecordingWriter

    if args.episodes < 1 or args.repeats < 1:
        raise ValueError("--episodes and --repeats must be positive integers")
    start = parse_pose(args.start)
    poses = load_poses(args.poses) if args.poses else None
    board = BoardBackend(args.port, timeout=args.timeout)
    try:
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
            "env": "sonar_env/SonarMapping-v0",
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
            _record_poses(backend, poses, args.repeats, not args.no_progress)
        else:
            _record_policy(backend, args, start, scene)
        count = writer.count
        # The file's ground truth is the scene at the start: every capture must have seen it.
        after = board.get_scene() if scene is not None else None
        backend.close()
    except BaseException:
        board.close()
        raise
    if after is not None and after != scene:
        from sonar_env.recording import RecordingError

        raise RecordingError(
            f"the emulator's scene changed while {args.out} was recorded (a SET_SCENE from "
            "another program on its port): the file's ground truth is the scene at the start, "
            "which not every capture saw; record again with nothing else talking to the board"
        )
    print(f"wrote {args.out}: {count} acquisitions")
    return 0


def _record_poses(backend: Any, poses: list[Pose], repeats: int, progress: bool) -> None:
    from sonar_env.progress import progress_bar

    for i, pose in enumerate(progress_bar(poses, desc="recording", enabled=progress)):
        backend.step = i
        for _ in range(repeats):
            backend.acquire(pose, None)


def _record_policy(
    backend: Any, args: argparse.Namespace, start: Pose, scene: Scene | None
) -> None:
    from agents.policies_v1 import load_policy
    from agents.seeding import episode_seeds
    from sonar_env.calibration_run import load_background
    from sonar_env.progress import progress_bar

    sensing_matrix = background = None
    if args.sensing_matrix:
        from recon import SensingMatrix
        from sonar_env.sensing import BASEBAND_DECIMATION

        raw = SensingMatrix.load(args.sensing_matrix)
        sensing_matrix = raw.baseband(BASEBAND_DECIMATION) if raw.representation == "raw" else raw
        background = load_background(args.sensing_matrix)
    env = make_env(backend, sensing_matrix, background)
    policy = load_policy(args.policy, task="cluster", seed=args.seed)
    # The emulator's scene stays in the file: the env on a board knows no ground truth.
    options: dict[str, Any] = {"pose": start}
    seeds = episode_seeds(args.seed, args.episodes)
    bar = progress_bar(seeds, desc="recording", enabled=not args.no_progress)
    for episode, ep_seed in enumerate(bar):
        backend.episode, backend.step = episode, 0
        obs, _ = env.reset(seed=ep_seed, options=options)
        done, state, first = False, None, True
        while not done:
            action, state = policy.predict(
                obs, state=state, episode_start=np.array([first]), deterministic=True
            )
            first = False
            backend.step += 1
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
