"""The sensing matrix the env uses by default: the model H of its ROI, in complex baseband."""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid, SensingMatrix
from sonar_env.acoustics import Medium, PhysicsModel, Rig

#: Decimation of the complex baseband: the burst's +-3 kHz band survives 25 kHz sampling,
#: and m drops eightfold (BRIEF section 2, solver notes).
BASEBAND_DECIMATION = 8

#: The arena's field of view: an 18 x 18 grid of 1.25 cm cells centred 0.6 m ahead of the bar
#: (SonarMapping-v0's ROI, and the default of the MuJoCo sensor and of ``fidelity``).
ARENA_ROI = RoiGrid(18, 18, 0.0125, (0.60, 0.0))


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
    from sonar_env.sensing.calibration import model_sensing_matrix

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
    from sonar_env.sensing.calibration import measure_background

    backend = SimulatedBackend(rig=rig, medium=medium)
    background = measure_background(backend, lambda cell, xy: None, repeats=1, rng=None)
    background.setflags(write=False)
    return background


def load_calibration(
    path: str | os.PathLike[str],
) -> tuple[SensingMatrix, NDArray[np.float64] | None]:
    """A calibration file as the envs use it: H in complex baseband, and its background.

    Args:
        path: A ``sonar-env calibrate`` file (``.h5``) or a saved sensing matrix (``.npz``).

    Returns:
        ``(H, background)``: H turned into baseband if it was stored raw, and the empty-scene
        capture kept with the calibration (None if the file has none).
    """
    from sonar_env.sensing.calibration_run import load_background

    raw = SensingMatrix.load(path)
    H = raw.baseband(BASEBAND_DECIMATION) if raw.representation == "raw" else raw
    return H, load_background(path)
