"""`sonar-env board`: emulate a board on a pty, print a board's HELLO, save one capture.

``sonar-env board emulate`` prints the pty's path as its first line and serves until
SIGTERM or SIGINT; ``board info --port URL`` and ``board acquire --port URL --out FILE``
talk to that path or to a real port.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.rig import Rig


def load_rig(path: str | Path) -> Rig:
    """A rig from a JSON object of :class:`Rig` fields (the rest: the paper's rig).

    Raises:
        ValueError: On an unknown field or a value the rig refuses, naming the file.
    """
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a rig file is a JSON object of Rig fields")
    known = {f.name for f in dataclasses.fields(Rig)}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"{path}: unknown Rig fields {sorted(unknown)}; known: {sorted(known)}")
    for name in ("positions", "tx_gain_db", "rx_gain_db"):
        if isinstance(data.get(name), list):
            data[name] = tuple(tuple(v) if isinstance(v, list) else v for v in data[name])
    try:
        return Rig.paper(**data)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def _port_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--port",
        required=True,
        help="the board's port: a device path, hwgrep://VID:PID, a pty from `board emulate`, "
        "or any pyserial URL (required)",
    )
    parser.add_argument(
        "--timeout", type=float, default=2.0, help="seconds to wait for a reply (default: 2.0)"
    )
    parser.add_argument(
        "--retries", type=int, default=3, help="requests sent again after a loss (default: 3)"
    )
    parser.add_argument(
        "--baud", type=int, default=921_600, help="UART rate in baud (default: 921600)"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The `board` subcommands: emulate, info, acquire."""
    sub = parser.add_subparsers(dest="board_command", metavar="ACTION", required=True)

    emulate = sub.add_parser(
        "emulate",
        help="serve an emulated board on a pseudo-terminal (prints its path first)",
        description="Serve the board protocol on a pty, backed by the simulator, until "
        "SIGTERM or SIGINT. The first line of stdout is the pty's device path.",
    )
    emulate.add_argument(
        "--scene",
        type=Path,
        help="scene JSON (see sonar_env.scene_io; default: three 2.5 cm poles at "
        "(0.60, 0), (0.68, 0) and (0.57, 0.07) m, the second behind the first)",
    )
    emulate.add_argument(
        "--pose", default="0,0,0", help="bar pose X,Y,HEADING in m, m, rad (default: 0,0,0)"
    )
    emulate.add_argument(
        "--rig", type=Path, help="JSON of Rig fields over the paper's rig (default: the paper's)"
    )
    emulate.add_argument(
        "--temperature", type=float, default=20.0, help="air temperature, deg C (default: 20)"
    )
    emulate.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the noise and fault generators (default: none, fresh entropy)",
    )
    emulate.add_argument(
        "--noise-free",
        action="store_true",
        help="no analogue noise: every capture of one pose is identical (default: off)",
    )
    emulate.add_argument(
        "--faults",
        default="",
        help="line faults corrupt=P,drop=P,insert=P (per byte sent), delay_ms=D, "
        "silence_after=N, disconnect_after=N (frames) (default: none)",
    )
    emulate.add_argument(
        "--baud",
        type=int,
        default=None,
        help="throttle the bytes sent to this rate (default: no throttle; HELLO still "
        "reports 921600)",
    )
    emulate.add_argument(
        "--firmware-mode",
        action="store_true",
        help="behave as real firmware: no EMULATOR flag, SET_POSE/SET_SCENE/GET_SCENE "
        "refused as unsupported (default: off)",
    )
    emulate.add_argument(
        "--physics",
        choices=("current", "band", "legacy"),
        default="current",
        help="the simulator's physics; legacy gives SonarMapping-v0's captures (default: current)",
    )
    emulate.add_argument(
        "--board-id",
        type=lambda s: int(s, 0),
        default=None,
        help="64-bit board id to report, e.g. 0x1234 (default: 0x454d5500 << 32 | seed)",
    )
    emulate.set_defaults(board_action=_emulate)

    info = sub.add_parser("info", help="print a board's HELLO and STATUS")
    _port_arguments(info)
    info.add_argument(
        "--json", action="store_true", help="print JSON instead of text (default: text)"
    )
    info.set_defaults(board_action=_info)

    acquire = sub.add_parser("acquire", help="save one full-matrix capture")
    _port_arguments(acquire)
    acquire.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output file: .npz, or .h5/.hdf5 for HDF5 (required)",
    )
    acquire.add_argument(
        "--pose",
        default=None,
        help="bar pose X,Y,HEADING recorded with the capture; an emulator moves its bar "
        "there (default: none; the emulator's stays put)",
    )
    acquire.set_defaults(board_action=_acquire)


def run(args: argparse.Namespace) -> int:
    """Run the chosen `board` action."""
    return int(args.board_action(args))


def _emulate(args: argparse.Namespace) -> int:
    from sonar_env.acoustics.physics import PhysicsModel
    from sonar_env.board.emulator import BoardEmulator, EmulatedBoard, parse_pose
    from sonar_env.board.faults import parse_faults
    from sonar_env.scene_io import load_scene

    faults = parse_faults(args.faults)
    scene = load_scene(args.scene) if args.scene is not None else None
    rig = load_rig(args.rig) if args.rig is not None else None
    board = EmulatedBoard(
        scene,
        parse_pose(args.pose),
        rig,
        Medium(temperature_c=args.temperature),
        seed=args.seed,
        noise_free=args.noise_free,
        board_id=args.board_id,
        firmware_mode=args.firmware_mode,
        physics=PhysicsModel.named(args.physics),
    )
    emulator = BoardEmulator(board, faults=faults, fault_seed=args.seed, baud=args.baud)
    port = emulator.open()
    print(port, flush=True)

    def _stop(signum: int, frame: Any) -> None:
        emulator.request_stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(f"sonar-env: emulated board on {port}; SIGTERM or Ctrl-C stops it", file=sys.stderr)
    emulator.serve()
    emulator.request_stop()
    return 0


def _backend(args: argparse.Namespace) -> Any:
    from sonar_env.board import BoardBackend

    return BoardBackend(args.port, timeout=args.timeout, retries=args.retries, baud=args.baud)


def _info(args: argparse.Namespace) -> int:
    with _backend(args) as bb:
        hello, status = bb.hello, bb.status()
    if args.json:
        out = dataclasses.asdict(hello) | {"status": dataclasses.asdict(status)}
        print(json.dumps(out))
    else:
        print(hello.describe())
        temp = status.temperature_c
        print(
            f"status: up {status.uptime_ms / 1e3:.1f} s, {status.captures} captures, "
            f"{status.bad_frames} bad frames received, temperature "
            + ("n/a" if temp is None else f"{temp:.2f} C")
        )
    return 0


def _acquire(args: argparse.Namespace) -> int:
    from sonar_env.board.emulator import parse_pose
    from sonar_env.geometry import Pose

    pose = parse_pose(args.pose) if args.pose is not None else None
    with _backend(args) as bb:
        acq = bb.capture(pose)
        scene = bb.get_scene()
    save_capture(args.out, acq, scene_json=None if scene is None else _scene_json(scene))
    p = acq.pose or Pose()
    print(
        f"saved capture {acq.meta['capture_id']} of board {acq.meta['board_id']} "
        f"({acq.echoes.shape[0]}x{acq.echoes.shape[1]}x{acq.echoes.shape[2]}) at pose "
        f"({p.x:g}, {p.y:g}, {p.heading:g}) to {args.out}"
    )
    return 0


def _scene_json(scene: Any) -> str:
    from sonar_env.scene_io import scene_to_json

    return scene_to_json(scene)


def save_capture(path: Path, acq: Any, scene_json: str | None = None) -> None:
    """Write one :class:`Acquisition` to ``.npz`` or ``.h5`` (echoes as int16 ADC counts).

    Raises:
        ValueError: On another file suffix.
    """
    meta = json.dumps(acq.meta)
    p = acq.pose
    pose = np.full(3, np.nan) if p is None else np.array([p.x, p.y, p.heading])
    temperature = np.nan if acq.temperature_c is None else acq.temperature_c
    echoes = acq.echoes.astype(np.int16)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        np.savez(
            path,
            echoes=echoes,
            sample_rate=acq.sample_rate,
            pose=pose,
            temperature_c=temperature,
            timestamp=acq.timestamp,
            meta=meta,
            scene=scene_json or "",
        )
    elif path.suffix in (".h5", ".hdf5"):
        import h5py

        from recon.hdf5_checks import CHECKSUM

        with h5py.File(path, "w") as f:
            f.create_dataset("echoes", data=echoes, **CHECKSUM)  # a flipped bit: a read error
            f.attrs.update(
                sample_rate=acq.sample_rate,
                pose=pose,
                temperature_c=temperature,
                timestamp=acq.timestamp,
                meta=meta,
                scene=scene_json or "",
            )
    else:
        raise ValueError(f"--out {path}: write a .npz or .h5/.hdf5 file")
