"""sonar-env: the world around the sonar bar.

The acoustic simulator, scenes, the robot and its motion, the acquisition backends, map
fusion and the Gymnasium envs (registered on import under ``sonar_env/``).
"""

from importlib import metadata as _metadata

from sonar_env.acoustics import (
    EchoSimulator,
    Medium,
    Occlusion,
    PhysicsModel,
    Rig,
    echoes,
    occlusion,
)
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.envs import ENV_ID, ENV_ID_V1, ENV_ID_V2, SonarMappingEnv, register_envs
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import FusionConfig, OccupancyMap, WorldGrid, score_map
from sonar_env.perception.sensor import Reading, SonarSensor
from sonar_env.scene import Cylinder, Scene, Wall
from sonar_env.sensing.calibration import calibrate, model_sensing_matrix
from sonar_env.tasks import TASKS, TASKS_V2, TaskConfig, get_task

register_envs()

try:  # the installed distribution's version, one number for recon, sonar_env and agents
    __version__ = _metadata.version("sonar-env")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "ENV_ID",
    "ENV_ID_V1",
    "ENV_ID_V2",
    "TASKS",
    "TASKS_V2",
    "Acquisition",
    "AcquisitionBackend",
    "Cylinder",
    "EchoSimulator",
    "FusionConfig",
    "Medium",
    "Occlusion",
    "OccupancyMap",
    "PhysicsModel",
    "Pose",
    "Reading",
    "Rig",
    "Scene",
    "SimulatedBackend",
    "SonarMappingEnv",
    "SonarSensor",
    "TaskConfig",
    "Wall",
    "WorldGrid",
    "__version__",
    "calibrate",
    "echoes",
    "get_task",
    "model_sensing_matrix",
    "occlusion",
    "register_envs",
    "score_map",
]
