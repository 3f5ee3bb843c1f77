"""The sonar sensor as a component: acquire at a pose, reconstruct on the bar-frame grid.

This is the low-level API for someone else's simulation loop (no Gymnasium needed)::

    sensor = SonarSensor(SimulatedBackend(scene), sensing_matrix)
    reading = sensor.read(pose, rng)          # acquire + reconstruct
    world_map.fuse(reading.pose, reading.detected)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

import recon
from recon import SensingMatrix
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.geometry import Pose

SolverName = Literal["omp", "ols", "pinv", "tikhonov", "fista"]
#: Solvers whose support is their detection; the others' images are thresholded.
SPARSE_SOLVERS = frozenset({"omp", "ols"})


@dataclass(frozen=True)
class Reading:
    """One reconstruction in the bar's frame.

    Attributes:
        pose: The pose the bar was believed to be at.
        image: Reconstructed magnitude per ROI cell, shape (rows, cols).
        detected: Detection per ROI cell (flat, length rows * cols).
        reconstruction: The solver's full output.
        acquisition: The capture it came from; None when only the range gate's samples were
            acquired (``SonarSensor.read(..., keep_capture=False)``).
    """

    pose: Pose
    image: NDArray[np.float64]
    detected: NDArray[np.bool_]
    reconstruction: recon.Reconstruction
    acquisition: Acquisition | None = field(default=None, repr=False)


class SonarSensor:
    """A backend plus a sensing matrix plus a solver.

    Args:
        backend: Where captures come from (simulator, recording, board).
        sensing_matrix: H for the bar-frame ROI, in the representation the solver works in
            (raw captures are transformed to match with ``sensing_matrix.transform``).
        solver: Which recon solver reconstructs.
        solver_options: Keyword arguments of the solver (``max_atoms``, ``novelty``, ``lam``).
        threshold: For image solvers (PINV, TIKH, FISTA), detections are pixels at or above
            this fraction of the image's maximum.
        background: The empty-scene capture (n_tx, n_rx, n_samples) subtracted from every
            capture before reconstruction: the one measured with H at calibration. Copied
            and fixed at construction (make a new sensor for a new background).
        range_gate: Keep only the samples where some column of H has energy (above
            ``gate_level`` of H's peak): the round-trip window of the ROI. Echoes from
            outside the ROI then leave no unexplained residual that would make OMP admit
            spurious atoms, and the solver works on a fraction of the rows.
        gate_level: Relative amplitude that counts as energy for the range gate.
        single_precision: Solve in complex64/float32. The correlation H^H g is memory-bound
            (a 1.25 cm H of the default ROI is 3.5 MB in complex128); halving the bytes
            halves its time, and 24-bit mantissas are far below the ADC's 14 bits.
    """

    def __init__(
        self,
        backend: AcquisitionBackend,
        sensing_matrix: SensingMatrix,
        solver: SolverName = "omp",
        solver_options: dict[str, Any] | None = None,
        threshold: float = 0.7,
        background: NDArray[np.float64] | None = None,
        range_gate: bool = True,
        gate_level: float = 1e-3,
        single_precision: bool = True,
    ) -> None:
        if solver not in get_args(SolverName):
            raise ValueError(
                f"solver must be one of {', '.join(get_args(SolverName))}; got {solver!r}"
            )
        if not 0 < threshold <= 1:
            raise ValueError(
                f"threshold is a fraction of the maximum pixel in (0, 1], got {threshold}"
            )
        self.backend = backend
        self.sensing_matrix = sensing_matrix
        self.solver = solver
        self.threshold = threshold
        shape = (sensing_matrix.n_tx, sensing_matrix.n_rx, sensing_matrix.n_samples)
        if background is not None and np.shape(background) != shape:
            raise ValueError(
                f"background must have the capture's shape {shape}, got {np.shape(background)}"
            )
        # A copy, read-only: the precomputed measurement below holds its gated part, so a
        # later edit of the caller's array must not half-apply.
        self.background: NDArray[np.float64] | None = None
        if background is not None:
            self.background = np.array(background, dtype=float).reshape(-1)
            self.background.setflags(write=False)
        # The gate and the solver depend on H and these settings alone: sensors of one H
        # (the sub-envs of a batched env, 64 of them) share one solver, whose Gram matrix
        # and column blocks took 0.3 s each to build (issue 25).
        key = (
            id(sensing_matrix),
            range_gate,
            gate_level,
            single_precision,
            solver,
            repr(sorted((solver_options or {}).items())),
        )
        hit = _SOLVERS.get(key)
        if hit is None or hit[0] is not sensing_matrix:
            if len(_SOLVERS) >= 8:
                _SOLVERS.clear()
            hit = _SOLVERS[key] = (
                sensing_matrix,
                *_gated_solver(
                    sensing_matrix, solver, solver_options, range_gate, gate_level, single_precision
                ),
            )
        _, self.gate, self._dtype, self._solve = hit
        # Background, transform, gate and cast as one precomputed step (bit-identical to
        # doing them in turn): for a baseband H only the gated third of the capture is read.
        self._measure = sensing_matrix.gated_transform(self.gate, self.background, self._dtype)
        self._shape = sensing_matrix.grid.shape

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """One capture at ``pose``."""
        return self.backend.acquire(pose, rng)

    def reconstruct(self, acquisition: Acquisition, pose: Pose | None = None) -> Reading:
        """Reconstruct a capture on the ROI grid.

        Args:
            acquisition: The capture.
            pose: The believed pose to tag the reading with (defaults to the capture's).
        """
        if not isinstance(acquisition, Acquisition):
            raise TypeError(
                "reconstruct() takes an Acquisition (what a backend's acquire() returns), got "
                f"{type(acquisition).__name__}: wrap raw echoes as "
                "Acquisition(echoes, sample_rate=...)"
            )
        self._check_sample_rate(acquisition.sample_rate, "the capture")
        tag = pose if pose is not None else acquisition.pose
        if tag is None:
            raise ValueError("the capture carries no pose: pass pose= to reconstruct()")
        return self._reading(self._measure(acquisition.echoes.reshape(-1)), tag, acquisition)

    @property
    def solve(self) -> Any:
        """The reconstruction: measurement vector(s) -> reconstruction (``recon`` solver)."""
        return self._solve

    @property
    def measurement(self) -> Any:
        """The capture -> measurement vector transform (gate, background, baseband)."""
        return self._measure

    @property
    def samples(self) -> NDArray[np.intp] | None:
        """Flat indices of the capture samples the reconstruction reads (None: all of them).

        For a baseband H with a range gate, the 8-sample blocks that feed the gated rows:
        about a third of a capture for the default ROI.
        """
        return self._measure.samples

    def read(
        self,
        pose: Pose,
        rng: np.random.Generator | None = None,
        believed: Pose | None = None,
        *,
        keep_capture: bool = True,
    ) -> Reading:
        """Acquire at the true ``pose`` and reconstruct, tagging with the ``believed`` pose.

        Args:
            pose: Where the bar truly is (where the backend fires).
            rng: Source of the simulated noise.
            believed: The pose the reading is tagged with (odometry); ``pose`` by default.
            keep_capture: False acquires only :attr:`samples` (``acquire_samples``: the
                simulator then noises and rounds only that third of the capture) and
                leaves the Reading's ``acquisition`` None. The reconstruction is the same
                bit for bit.
        """
        samples = self._measure.samples
        if keep_capture or samples is None:  # reconstruct() checks the capture's sample rate
            return self.reconstruct(self.acquire(pose, rng), believed or pose)
        self._check_sample_rate(getattr(self.backend, "sample_rate", None), "the backend")
        x = self.backend.acquire_samples(pose, samples, rng)
        return self._reading(self._measure.from_samples(x), believed or pose, None)

    def _check_sample_rate(self, rate: float | None, what: str) -> None:
        """Refuse samples taken at another rate than H's: every echo would sit elsewhere."""
        expected = self.sensing_matrix.sample_rate
        if rate is not None and abs(rate - expected) > 1e-9 * expected:
            raise ValueError(
                f"{what} is sampled at {rate:g} Hz but H at {expected:g} Hz: configure the "
                "backend (or the rig) to H's rate, or calibrate an H at this rate"
            )

    def _reading(self, g: NDArray[Any], pose: Pose, acquisition: Acquisition | None) -> Reading:
        rec = self._solve(g)
        image = np.asarray(rec.image, dtype=float).reshape(self._shape)
        return Reading(pose, image, self.detections(rec, image), rec, acquisition)

    def detections(
        self, rec: recon.Reconstruction, image: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """Detection mask per ROI cell: the support for OMP/OLS, a threshold otherwise."""
        flat = image.reshape(-1)
        if self.solver in SPARSE_SOLVERS:
            mask = np.zeros(flat.shape, dtype=bool)
            mask[np.asarray(rec.support, dtype=int)] = True
            return mask
        peak = float(flat.max(initial=0.0))
        return flat >= self.threshold * peak if peak > 0 else np.zeros(flat.shape, dtype=bool)


#: SonarSensor's gates and solvers by sensing matrix and settings (the matrix is held, so
#: that its id is not reused while its entry lives).
_SOLVERS: dict[tuple[Any, ...], tuple[Any, ...]] = {}


def _gated_solver(
    sensing_matrix: SensingMatrix,
    solver: SolverName,
    solver_options: dict[str, Any] | None,
    range_gate: bool,
    gate_level: float,
    single_precision: bool,
) -> tuple[NDArray[np.bool_] | None, type[np.generic] | None, Any]:
    """The range gate, the solve dtype and the solve function of a :class:`SonarSensor`."""
    gate: NDArray[np.bool_] | None = None
    H: SensingMatrix | NDArray[Any] = sensing_matrix
    if range_gate:
        peak = np.abs(sensing_matrix.H).max(axis=1)
        gate = peak > gate_level * peak.max()
        H = np.ascontiguousarray(sensing_matrix.H[gate])
    dtype: type[np.generic] | None = None
    if single_precision:
        matrix = H.H if isinstance(H, SensingMatrix) else H
        dtype = np.complex64 if np.iscomplexobj(matrix) else np.float32
        H = np.ascontiguousarray(matrix, dtype=dtype)
    return gate, dtype, make_solver(H, solver, solver_options or {})


def make_solver(
    H: SensingMatrix | NDArray[Any], solver: SolverName, options: dict[str, Any]
) -> Callable[[NDArray[Any]], recon.Reconstruction]:
    """A one-argument solve function with H's factorisations precomputed (or cached)."""
    if solver == "omp":
        return recon.OMPSolver(H, **options).solve
    if solver == "ols":
        return recon.OLSSolver(H, **options).solve
    fn = {"pinv": recon.pinv, "tikhonov": recon.tikhonov, "fista": recon.fista}[solver]
    return lambda g: fn(H, g, **options)
