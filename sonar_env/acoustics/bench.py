"""``sonar-env bench sim``: full-matrix acquisitions per second of a 5-pole scene, one core.

The simulator's default physics (``PhysicsModel()``: specular-point directivity, white
noise) is what is timed; the report names it.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.simulator import EchoSimulator
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

#: Five poles in and around the paper's ROI, two of them on one axis (shadowing is computed).
BENCH_SCENE = Scene([(0.55, 0.02), (0.60, 0.0), (0.625, 0.0), (0.65, 0.03), (0.58, -0.04)])
#: The same poles in a 2 m x 1.5 m room.
BENCH_WALLS = (
    ((1.5, -0.75), (1.5, 0.75)),
    ((-0.5, 0.75), (1.5, 0.75)),
    ((-0.5, -0.75), (1.5, -0.75)),
)


def measure(sim: EchoSimulator, scene: Scene, seconds: float = 1.0, seed: int = 0) -> float:
    """Acquisitions per second of ``scene`` (noise on), best of three timed rounds."""
    rng = np.random.default_rng(seed)
    pose = Pose()
    for _ in range(50):  # warm caches
        sim.acquire(scene, pose, rng)
    best = 0.0
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while True:
            for _ in range(100):
                sim.acquire(scene, pose, rng)
            n += 100
            dt = time.perf_counter() - t0
            if dt >= seconds / 3:
                break
        best = max(best, n / dt)
    return best


def benchmark(seconds: float = 3.0) -> dict[str, Any]:
    """Run the simulator benchmark and return a JSON-ready report."""
    rig, medium = Rig.paper(), Medium()
    plain = EchoSimulator(rig, medium, walls=True, second_order=False)
    aps = measure(plain, BENCH_SCENE, seconds)
    walls = measure(plain, Scene(BENCH_SCENE.cylinders, BENCH_WALLS), seconds / 3)
    second = measure(
        EchoSimulator(rig, medium, walls=True, second_order=True), BENCH_SCENE, seconds / 3
    )
    return {
        "acquisitions_per_s": aps,
        "us_per_acquisition": 1e6 / aps,
        "with_walls_acquisitions_per_s": walls,
        "second_order_acquisitions_per_s": second,
        "scene": {
            "cylinders": BENCH_SCENE.centers.tolist(),
            "walls_case": [list(map(list, w)) for w in BENCH_WALLS],
        },
        "shape": [rig.n_tx, rig.n_rx, rig.n_samples],
        "noise": True,
        "physics": plain.physics.name,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sonar-env bench sim``."""
    parser.add_argument("--json", type=Path, help="write the results here (default: not written)")
    parser.add_argument(
        "--seconds", type=float, default=3.0, help="timing budget, seconds (default: 3)"
    )


def run(args: argparse.Namespace) -> int:
    """Run ``sonar-env bench sim``."""
    report = benchmark(args.seconds)
    print(
        f"simulator: {report['acquisitions_per_s']:.0f} acquisitions/s "
        f"({report['us_per_acquisition']:.0f} us) of a 5-pole scene; with walls "
        f"{report['with_walls_acquisitions_per_s']:.0f}/s; second order "
        f"{report['second_order_acquisitions_per_s']:.0f}/s"
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    return 0
