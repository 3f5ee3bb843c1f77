"""sonar-env: the world around the sonar bar.

The acoustic simulator, scenes, the robot and its motion, the acquisition backends, map
fusion and the Gymnasium envs (registered on import under ``sonar_env/``).
"""

from sonar_env.acoustics import EchoSimulator, Medium, Occlusion, Rig, echoes, occlusion
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.calibration import calibrate, model_sensing_matrix
from sonar_env.envs import ENV_ID, SonarMappingEnv, register_envs
from sonar_env.geometry import Pose
from sonar_env.mapping import FusionConfig, OccupancyMap, WorldGrid, score_map
from sonar_env.scene import Cylinder, Scene, Wall
from sonar_env.sensor import Reading, SonarSensor

register_envs()

__all__ = [
    "ENV_ID",
    "Acquisition",
    "AcquisitionBackend",
    "Cylinder",
    "EchoSimulator",
    "FusionConfig",
    "Medium",
    "Occlusion",
    "OccupancyMap",
    "Pose",
    "Reading",
    "Rig",
    "Scene",
    "SimulatedBackend",
    "SonarMappingEnv",
    "SonarSensor",
    "Wall",
    "WorldGrid",
    "calibrate",
    "echoes",
    "model_sensing_matrix",
    "occlusion",
    "register_envs",
    "score_map",
]
