"""`sonar-env calibrate`: measure H on the board, guided step by step, resumable.

``sonar-env calibrate --port URL --out H.h5 [--repeats R] [--motion M] [--resume]``

The background first (every pole removed), then the pole in each ROI cell, ``R`` captures
each (see :mod:`sonar_env.sensing.calibration_run` for how no column is ever lost). Who puts the
pole in a cell depends on ``--motion``:

* ``operator`` (default): the command prints where the pole goes, in the bar's frame, and
  waits for Enter;
* ``grbl:URL``: the pole stands fixed at ``--pole`` and the stage moves the bar so that the
  pole falls in each cell in turn (the background asks for the pole to be taken away);
* ``sim``: against the emulator only, the pole is placed and removed through its
  emulator-only SET_SCENE command, as an operator would by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from typing import Any

from recon import RoiGrid
from sonar_env import geometry
from sonar_env.geometry import Pose
from sonar_env.progress import add_progress_argument
from sonar_env.scene import PAPER_CYLINDER_RADIUS, Cylinder, Scene


def parse_roi(text: str) -> RoiGrid:
    """``v1``, ``paper`` or ``ROWS,COLS,PITCH,CX,CY`` (cells, metres) as a RoiGrid.

    Raises:
        ValueError: On anything else.
    """
    if text == "v1":
        from sonar_env.tasks import V1_ROI

        return V1_ROI
    if text == "paper":
        return RoiGrid.paper()
    parts = text.split(",")
    try:
        rows, cols = int(parts[0]), int(parts[1])
        pitch, cx, cy = (float(p) for p in parts[2:])
        return RoiGrid(rows, cols, pitch, (cx, cy))
    except (ValueError, IndexError):
        raise ValueError(
            f"--roi must be 'v1', 'paper' or ROWS,COLS,PITCH,CX,CY (e.g. 5,5,0.025,0.6,0), "
            f"got {text!r}"
        ) from None


def parse_pose(text: str) -> Pose:
    """``X,Y,HEADING_DEG`` (metres, metres, degrees) as a Pose (see geometry.parse_pose).

    Raises:
        ValueError: If it is not three finite numbers.
    """
    return geometry.parse_pose(text, "--pose")


def hello_dict(backend: Any) -> dict[str, Any]:
    """The board's HELLO as a JSON-ready dict (``{}`` for a backend without one)."""
    hello = getattr(backend, "hello", None)
    if hello is None:
        return {}
    if dataclasses.is_dataclass(hello) and not isinstance(hello, type):
        d = dataclasses.asdict(hello)
    else:
        d = dict(vars(hello))
    out = {k: v for k, v in d.items() if not k.startswith("_")}
    out["board_id"] = getattr(backend, "board_id", out.get("board_id"))
    out["url"] = getattr(backend, "url", "")
    return out


def board_physics(board: Any) -> dict[str, Any]:
    """What shapes H beyond the HELLO: the board's configuration, an emulator's setup."""
    # The gain and firing order shape H as much as the rig does; an emulator's physics,
    # rig and air are invisible in its HELLO (same seed, same board id).
    physics: dict[str, Any] = {"config": dataclasses.asdict(board.configuration())}
    setup = board.emulator_setup()
    if setup is not None:
        physics["emulator"] = setup
    return physics


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env calibrate`."""
    parser.add_argument("--port", required=True, help="the board's serial port or URL (required)")
    parser.add_argument(
        "--out", required=True, help="the calibration file to write, *.h5 (required)"
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=8,
        help="captures averaged per cell and for the background (default: %(default)s)",
    )
    parser.add_argument(
        "--motion",
        default="operator",
        help="who places the pole: operator (prompts), grbl:URL (a stage moves the bar "
        "around a fixed pole), sim (the emulator's SET_SCENE) (default: %(default)s)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the calibration already in --out (default: refuse an existing file)",
    )
    parser.add_argument(
        "--roi",
        default="v1",
        help="the ROI: v1 (36 x 20 cells of 1.25 cm, 0.6 m ahead), paper (5 x 5 of 2.5 cm) "
        "or ROWS,COLS,PITCH,CX,CY (default: %(default)s)",
    )
    parser.add_argument(
        "--pose",
        default="0,0,0",
        help="the bar's pose while calibrating, X,Y,HEADING_DEG (default: %(default)s)",
    )
    parser.add_argument(
        "--pole",
        default="0.6,0",
        help="with --motion grbl:URL, the fixed pole's world position X,Y in metres "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--temperature",
        type=float,
        default=None,
        help="tag H with this air temperature, C, if the board reports none "
        "(default: the board's STATUS temperature)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=2.0,
        help="seconds to wait for a board reply (default: %(default)s)",
    )
    add_progress_argument(parser)


def _placer(
    args: argparse.Namespace, board: Any, settings_pose: Pose, motion: Any
) -> tuple[Any, Pose | None]:
    """The ``place(cell, xy)`` callback for ``--motion``, and the stage's pole (or None)."""
    from sonar_env.motion import OperatorMotion, SimulatedMotion

    if isinstance(motion, SimulatedMotion):
        if not getattr(board, "is_emulator", False):
            raise ValueError(
                "--motion sim places the pole through the emulator's SET_SCENE, and this board "
                "is not an emulator: use --motion operator or --motion grbl:URL"
            )

        def place_sim(cell: int | None, xy: tuple[float, float] | None) -> None:
            if xy is None:
                board.set_scene(Scene())
                return
            wx, wy = settings_pose.to_world(xy)
            board.set_scene(Scene([Cylinder(float(wx), float(wy), PAPER_CYLINDER_RADIUS)]))

        return place_sim, None
    ask = OperatorMotion()
    if isinstance(motion, OperatorMotion):

        def place_operator(cell: int | None, xy: tuple[float, float] | None) -> None:
            if xy is None:
                ask.prompt("Remove every pole from the floor in front of the bar.")
            else:
                ask.prompt(
                    f"Place the pole in cell {cell}: {xy[0]:.4f} m ahead of the bar centre, "
                    f"{xy[1]:+.4f} m to its left."
                )
            ask.confirm(Pose())

        return place_operator, None
    # A stage: the bar moves so that the fixed pole sits in the cell.
    try:
        px, py = (float(v) for v in args.pole.split(","))
    except ValueError:
        raise ValueError(f"--pole must be X,Y in metres, got {args.pole!r}") from None
    removed = {"state": False}

    def place_stage(cell: int | None, xy: tuple[float, float] | None) -> None:
        if xy is None:
            if not removed["state"]:
                ask.prompt(f"Take the pole at ({px:.3f}, {py:.3f}) m away (background).")
                ask.confirm(Pose())
                removed["state"] = True
            return
        if removed["state"]:
            ask.prompt(f"Stand the pole at ({px:.3f}, {py:.3f}) m again.")
            ask.confirm(Pose())
            removed["state"] = False
        h = settings_pose.heading
        c, s = math.cos(h), math.sin(h)
        bar = Pose(px - (c * xy[0] - s * xy[1]), py - (s * xy[0] + c * xy[1]), h)
        motion.move_to(bar)

    return place_stage, Pose(px, py, 0.0)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env calibrate`."""
    from sonar_env.board import BoardBackend, BoardError
    from sonar_env.motion import SimulatedMotion, motion_from_spec
    from sonar_env.sensing.calibration_run import CalibrationSettings, run_calibration

    grid = parse_roi(args.roi)
    pose = parse_pose(args.pose)
    if not str(args.out).lower().endswith((".h5", ".hdf5")):
        raise ValueError(f"--out must be an HDF5 file (*.h5), got {args.out!r}")
    if args.repeats < 1:
        raise ValueError(f"--repeats must be a positive integer, got {args.repeats}")
    motion = motion_from_spec(args.motion) if args.motion != "operator" else None
    if motion is None:
        from sonar_env.motion import OperatorMotion

        motion = OperatorMotion()
    with BoardBackend(args.port, timeout=args.timeout) as board:
        # The emulator's world as it was: calibration places its own pole there, and a
        # recording made afterwards must see the user's scene, not an empty one.
        scene_before = board.get_scene() if isinstance(motion, SimulatedMotion) else None
        try:
            place, _pole = _placer(args, board, pose, motion)
            hello = hello_dict(board)
            settings = CalibrationSettings(
                grid=grid,
                repeats=args.repeats,
                pose=pose,
                n_tx=board.n_tx,
                n_rx=board.n_rx,
                n_samples=board.n_samples,
                sample_rate=board.sample_rate,
                carrier_hz=float(hello.get("carrier_hz", 50e3)),
                rig=hello,
                physics=board_physics(board),
            )
            result = run_calibration(
                board,
                args.out,
                settings,
                place,
                resume=args.resume,
                temperature_c=args.temperature,
                progress=not args.no_progress,
                log=lambda text: print(text, file=sys.stderr, flush=True),
            )
        except BaseException:
            motion.close()
            if scene_before is not None:
                try:
                    board.set_scene(scene_before)
                except BoardError:
                    pass  # the board is why the calibration failed: that error is the one
            raise
        motion.close()
        if scene_before is not None:
            board.set_scene(scene_before)
    sm = result.sensing_matrix
    if result.finished_before:
        print(
            f"{args.out} is already a finished calibration of these settings: H "
            f"{sm.H.shape[0]} x {sm.H.shape[1]}, {sm.temperature_c:.2f} C; nothing measured"
        )
        return 0
    print(
        f"wrote {args.out}: H {sm.H.shape[0]} x {sm.H.shape[1]}, provenance {sm.provenance}, "
        f"{result.temperature_c:.2f} C; {result.measured} measured now, {result.resumed} resumed"
    )
    return 0
