"""recon: the sonar inverse problem g = H f + e (sensing matrices, solvers, metrics).

Pure numpy/scipy: nothing here knows about Gymnasium or the simulator.
"""

from recon.grid import RoiGrid

__all__ = ["RoiGrid"]
