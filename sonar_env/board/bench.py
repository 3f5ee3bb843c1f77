"""`sonar-env bench board`: acquisitions per second and the driver's own time per capture.

Host overhead (docs/board-protocol.md, section 7) is the driver's wall time per
acquisition minus the time it spent blocked waiting for bytes: framing, CRC, checks and
assembly, what a faster link would not remove. Host latency is the part of it on the
critical path: before the request is written and after the last byte arrived. Wire time
is the bytes of one acquisition (requests and replies, framing included) at the baud
rate, 10 bits per byte (8N1). With ``--emulate`` the emulator runs in its own process,
unthrottled unless ``--throttle``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sonar_env.board.driver import DEFAULT_BAUD, BoardBackend
from sonar_env.geometry import Pose


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env bench board`."""
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--port", help="a board's port or pyserial URL (this or --emulate; no default)"
    )
    where.add_argument(
        "--emulate",
        action="store_true",
        help="start `sonar-env board emulate --noise-free` in a subprocess and use it "
        "(default: off)",
    )
    parser.add_argument(
        "--json", type=Path, required=True, help="where to write the results (required)"
    )
    parser.add_argument(
        "--acquisitions", type=int, default=200, help="timed acquisitions (default: 200)"
    )
    parser.add_argument(
        "--baud", type=int, default=DEFAULT_BAUD, help="UART rate, baud (default: 921600)"
    )
    parser.add_argument(
        "--throttle",
        action="store_true",
        help="with --emulate, make the emulator send at --baud (default: unthrottled pty)",
    )


def _start_emulator(baud: int | None) -> tuple[subprocess.Popen[str], str]:
    cmd = [sys.executable, "-m", "sonar_env.cli", "board", "emulate", "--noise-free"]
    cmd += ["--seed", "0"] + (["--baud", str(baud)] if baud else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    port = proc.stdout.readline().strip()
    if not port:
        proc.kill()
        raise SystemExit("sonar-env: error: the emulator did not start (run `board emulate`)")
    return proc, port


def measure(bb: BoardBackend, n: int, warmup: int = 10) -> dict[str, float]:
    """Time ``n`` acquisitions on an open backend; see the module docstring for the terms."""
    pose = Pose()
    for _ in range(warmup):
        bb.acquire(pose)
    walls, waits, cpus, wire_bytes, latency = [], [], [], [], []
    retries0 = bb.stats.retries
    for _ in range(n):
        s = bb.stats
        w0, b0 = s.wait_s, s.bytes_received + s.bytes_sent
        t0, c0 = time.perf_counter(), time.process_time()
        bb.acquire(pose)
        t1 = time.perf_counter()
        walls.append(t1 - t0)
        # Before the request left and after the last byte came: the host on the critical path.
        latency.append((s.last_write_at - t0) + (t1 - s.last_read_at))
        cpus.append(time.process_time() - c0)
        waits.append(s.wait_s - w0)
        wire_bytes.append(s.bytes_received + s.bytes_sent - b0)
    wall, wait = np.array(walls), np.array(waits)
    own = (wall - wait) * 1e3
    wire_ms = float(np.mean(wire_bytes)) * 10.0 / bb.baud * 1e3
    return {
        "acquisitions_per_s": n / float(wall.sum()),
        "wire_ms": wire_ms,
        "host_overhead_ms": float(np.median(own)),
        "host_overhead_ms_mean": float(own.mean()),
        "host_overhead_ms_p95": float(np.percentile(own, 95)),
        "host_cpu_ms": float(np.mean(cpus)) * 1e3,
        "host_latency_ms": float(np.median(latency)) * 1e3,
        "wire_limited_acquisitions_per_s": 1e3 / (wire_ms + float(np.median(own))),
        "bytes_per_acquisition": float(np.mean(wire_bytes)),
        "retries": bb.stats.retries - retries0,
    }


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and write JSON."""
    if args.acquisitions < 1:
        raise SystemExit("sonar-env: error: --acquisitions must be at least 1")
    proc = None
    if args.emulate:
        proc, port = _start_emulator(args.baud if args.throttle else None)
    else:
        port = args.port
    try:
        with BoardBackend(port, baud=args.baud) as bb:
            numbers = measure(bb, args.acquisitions)
            board = bb.board_id
            emulator = bb.is_emulator
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    out = {
        **numbers,
        "baud": args.baud,
        "acquisitions": args.acquisitions,
        "port": "emulator" if args.emulate else port,
        "board_id": board,
        "emulator": emulator,
        "throttled": bool(args.emulate and args.throttle),
        "what": "full-matrix captures (4 x 4 x 1024 int16); host_overhead_ms is the median of "
        "wall time minus time blocked waiting for bytes, per acquisition",
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    keys = ("acquisitions_per_s", "wire_ms", "host_overhead_ms", "baud")
    print(json.dumps({k: out[k] for k in keys}))
    return 0
