"""recon: the sonar inverse problem g = H f + e (sensing matrices, solvers, metrics).

Pure numpy/scipy: nothing here knows about Gymnasium or the simulator.
"""

from importlib import metadata as _metadata

from recon.analytic import analytic_signal
from recon.baseband import to_baseband
from recon.fista import fista, soft_threshold
from recon.grid import RoiGrid
from recon.metrics import (
    euclidean_error,
    exact_reconstruction,
    kruskal_wallis,
    roc_curve,
    roc_threshold,
    threshold_image,
    true_false_positives,
)
from recon.ols import OLSSolver, ols
from recon.omp import OMPSolver, omp
from recon.pinv import pinv
from recon.reconstruction import Reconstruction
from recon.sensing import FORMAT_VERSION, SensingMatrix
from recon.tikhonov import LCurve, gcv, lcurve, tikhonov

try:  # the installed distribution's version, one number for recon, sonar_env and agents
    __version__ = _metadata.version("sonar-env")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "FORMAT_VERSION",
    "LCurve",
    "OLSSolver",
    "OMPSolver",
    "Reconstruction",
    "RoiGrid",
    "SensingMatrix",
    "__version__",
    "analytic_signal",
    "euclidean_error",
    "exact_reconstruction",
    "fista",
    "gcv",
    "kruskal_wallis",
    "lcurve",
    "ols",
    "omp",
    "pinv",
    "roc_curve",
    "roc_threshold",
    "soft_threshold",
    "threshold_image",
    "tikhonov",
    "to_baseband",
    "true_false_positives",
]
