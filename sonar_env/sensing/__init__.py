"""The sensing matrix H: modelled, measured on the rig (calibration), and loaded from a file.

* :mod:`sonar_env.sensing.model`: the model H the envs use by default, in complex baseband.
* :mod:`sonar_env.sensing.calibration`: measuring H cell by cell on any backend.
* :mod:`sonar_env.sensing.calibration_run`: the resumable, checksummed calibration run.
* :mod:`sonar_env.sensing.fidelity`: fitting the simulator's rig and air to a recording.
"""

from sonar_env.sensing.calibration import calibrate, measure_background, model_sensing_matrix
from sonar_env.sensing.model import (
    ARENA_ROI,
    BASEBAND_DECIMATION,
    default_sensing_matrix,
    load_calibration,
    simulated_background,
)

__all__ = [
    "ARENA_ROI",
    "BASEBAND_DECIMATION",
    "calibrate",
    "default_sensing_matrix",
    "load_calibration",
    "measure_background",
    "model_sensing_matrix",
    "simulated_background",
]
