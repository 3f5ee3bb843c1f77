"""The sensing matrix the env uses by default: the model H of its ROI, in complex baseband."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid, SensingMatrix
from sonar_env.acoustics import Medium, PhysicsModel, Rig

#: Decimation of the complex baseband: the burst's +-3 kHz band survives 25 kHz sampling,
#: and m drops eightfold (BRIEF section 2, solver notes).
BASEBAND_DECIMATION = 8


@lru_cache(maxsize=16)
def default_sensing_matrix(
    roi: RoiGrid, rig: Rig, medium: Medium, physics: PhysicsModel | None = None
) -> SensingMatrix:
    """Model H for ``roi``, turned into complex baseband for OMP-C; cached per process.

    Args:
        roi: The bar-frame grid.
        rig: The transducer bar.
        medium: The air (speed of sound sets the delays).
        physics: The simulator's physics: the current model by default (match the
            backend's); SonarMapping-v0 passes ``PhysicsModel.legacy()``, its H of record.

    Returns:
        The sensing matrix (representation "baseband").
    """
    from sonar_env.calibration import model_sensing_matrix

    model = physics if physics is not None else PhysicsModel()
    H = model_sensing_matrix(roi, rig=rig, medium=medium, physics=model)
    return H.baseband(BASEBAND_DECIMATION)


@lru_cache(maxsize=16)
def simulated_background(rig: Rig, medium: Medium) -> NDArray[np.float64]:
    """The empty-scene capture of a simulated rig (crosstalk and feedthrough), noise-free.

    Measured through the same routine as on the board, with one noise-free repeat; the
    sensor subtracts it from every capture, as the calibration did from every column of H.
    """
    from sonar_env.backends.simulated import SimulatedBackend
    from sonar_env.calibration import measure_background

    backend = SimulatedBackend(rig=rig, medium=medium)
    background = measure_background(backend, lambda cell, xy: None, repeats=1, rng=None)
    background.setflags(write=False)
    return background
