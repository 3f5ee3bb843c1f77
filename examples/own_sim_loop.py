"""Use the sonar in your own simulation loop, without Gymnasium.

Given a scene and a pose, acquire; given echoes, reconstruct; given reconstructions, fuse.
Run: `.venv/bin/python examples/own_sim_loop.py`.
"""

from __future__ import annotations

import numpy as np

from recon import RoiGrid
from sonar_env import OccupancyMap, Pose, Scene, SimulatedBackend, SonarSensor, WorldGrid, score_map
from sonar_env.acoustics import Medium, Rig
from sonar_env.sensing.model import default_sensing_matrix, simulated_background


def main() -> None:
    """Orbit a pair of poles, one hidden behind the other, and map them."""
    rig, medium = Rig.paper(), Medium(temperature_c=22.0, relative_humidity=40.0)
    roi = RoiGrid(18, 18, 0.0125, (0.60, 0.0))
    H = default_sensing_matrix(roi, rig, medium)  # model H, complex baseband
    scene = Scene([(0.65, 0.50), (0.72, 0.50)])  # the second pole hides behind the first
    sensor = SonarSensor(
        SimulatedBackend(scene, rig, medium), H, background=simulated_background(rig, medium)
    )
    world = OccupancyMap(WorldGrid(1.0, 1.0, 0.025), roi)
    rng = np.random.default_rng(0)
    for angle_deg in (0.0, 15.0, 30.0):
        # Your loop decides the poses: here, an orbit about the point 60 cm ahead.
        a = np.radians(angle_deg)
        pose = Pose(0.65 - 0.6 * np.cos(a), 0.5 - 0.6 * np.sin(a), a)
        capture = sensor.acquire(pose, rng)  # raw echoes, (4, 4, 1024) ADC counts
        reading = sensor.reconstruct(capture, pose)  # OMP-C on the bar-frame grid
        world.fuse(pose, reading.detected)  # log-odds world map
        found = score_map(world.occupied_points(), scene.centers, tolerance=0.0375)
        print(f"orbit {angle_deg:4.0f} deg: resolved {found.resolved.tolist()}")


if __name__ == "__main__":
    main()
