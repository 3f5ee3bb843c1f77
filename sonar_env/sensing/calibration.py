"""The sensing matrix H of a rig: from the acoustic model, or by the paper's calibration.

Paper section 3.2: one obstacle is placed in each ROI cell in turn; each transducer fires and
all four record; the 16 channels, concatenated, are that cell's column. Here each column is
the mean of ``repeats`` captures minus the empty-scene background (the deterministic
crosstalk and drive feedthrough), which the paper's Figure 4 shows removed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from recon import RoiGrid, SensingMatrix
from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.physics import PhysicsModel
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.simulator import EchoSimulator
from sonar_env.backends.base import AcquisitionBackend
from sonar_env.geometry import Pose
from sonar_env.progress import progress_bar
from sonar_env.scene import PAPER_CYLINDER_RADIUS, Cylinder, Scene

#: ``place_obstacle(cell_index, xy_bar)``: put the calibration obstacle in that cell (bar
#: frame), or clear the scene when both are None.
PlaceObstacle = Callable[[int | None, tuple[float, float] | None], None]


def model_sensing_matrix_for_points(
    points: ArrayLike,
    rig: Rig | None = None,
    medium: Medium | None = None,
    radius: float = PAPER_CYLINDER_RADIUS,
    *,
    physics: PhysicsModel | None = None,
) -> NDArray[np.float64]:
    """Noise-free model columns for a single pole at each bar-frame point.

    Args:
        points: Bar-frame pole centres, shape (n, 2).
        rig: The bar (:meth:`Rig.paper` by default).
        medium: The air (20 C, 50% RH by default).
        radius: Pole radius, metres.
        physics: The simulator's physics (the current model by default; only its
            directivity matters here, the columns are noise-free).

    Returns:
        H, shape (n_tx * n_rx * n_samples, n), in ADC counts, channels tx-major.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    sim = EchoSimulator(rig, medium, walls=False, physics=physics)
    cols = [sim.expected(Scene([Cylinder(x, y, radius)]), Pose()).ravel() for x, y in pts]
    return np.stack(cols, axis=1)


def model_sensing_matrix(
    grid: RoiGrid,
    rig: Rig | None = None,
    medium: Medium | None = None,
    radius: float = PAPER_CYLINDER_RADIUS,
    *,
    physics: PhysicsModel | None = None,
) -> SensingMatrix:
    """H from the acoustic model: one noise-free pole echo per cell (provenance "model").

    Args:
        grid: The ROI grid in the bar's frame.
        rig: The bar (:meth:`Rig.paper` by default).
        medium: The air (20 C, 50% RH by default).
        radius: Pole radius, metres.
        physics: The simulator's physics (the current model by default).

    Returns:
        A raw :class:`recon.SensingMatrix`.
    """
    rig = rig or Rig.paper()
    medium = medium or Medium()
    H = model_sensing_matrix_for_points(grid.centers, rig, medium, radius, physics=physics)
    _check_cells_heard(H, grid, rig, medium)
    return _wrap(
        H,
        grid,
        rig.n_tx,
        rig.n_rx,
        rig.n_samples,
        rig.sample_rate,
        medium.temperature_c,
        "model",
        rig.center_frequency_hz,
    )


def _check_cells_heard(H: NDArray[np.float64], grid: RoiGrid, rig: Rig, medium: Medium) -> None:
    """Refuse an ROI with cells whose echo the rig never records (an all-zero column of H).

    Raises here, where H is built, with the fix; not later in a solver, with every index.

    Raises:
        ValueError: If some cells' echoes fall outside the capture window.
    """
    silent = np.flatnonzero(~np.any(H != 0.0, axis=0))
    if silent.size == 0:
        return
    first = divmod(int(silent[0]), grid.cols)
    if np.any(grid.centers[silent, 0] <= 0.0):
        raise ValueError(
            f"the ROI has {silent.size} of its {grid.n_cells} cells (first cell {first}) at "
            "or behind the bar, where the baffled transducers neither send nor hear: put the "
            "ROI in front of the bar (RoiGrid center x > 0)"
        )
    # A pole at range r is heard while its echo, 2 r / c after the burst, is in the window.
    window_s = rig.n_samples / rig.sample_rate
    reach = 0.5 * medium.speed_of_sound * window_s
    far = float(np.hypot(*grid.centers[silent].T).max())
    raise ValueError(
        f"the ROI is too large for the rig: {silent.size} of its {grid.n_cells} cells "
        f"(first cell {first}, up to {far:.2f} m away) echo after the {1e3 * window_s:.2f} ms "
        f"capture ends, which hears to about {reach:.2f} m: shrink the ROI or move it nearer "
        "(RoiGrid rows, cols, center), or record longer (Rig n_samples)"
    )


def measure_background(
    backend: AcquisitionBackend,
    place_obstacle: PlaceObstacle,
    repeats: int = 8,
    rng: np.random.Generator | None = None,
    pose: Pose | None = None,
) -> NDArray[np.float64]:
    """Mean of ``repeats`` empty-scene captures, shape (n_tx, n_rx, n_samples).

    Args:
        backend: Where captures come from (simulator, recording or board).
        place_obstacle: Called once with ``(None, None)`` to clear the scene.
        repeats: Captures averaged.
        rng: Noise source for a simulated backend.
        pose: The bar's pose (bookkeeping for hardware).

    Returns:
        The background in ADC counts.
    """
    _check_repeats(repeats)
    place_obstacle(None, None)
    return _mean_capture(backend, pose or Pose(), repeats, rng)


def calibrate(
    backend: AcquisitionBackend,
    grid: RoiGrid,
    place_obstacle: PlaceObstacle,
    repeats: int = 8,
    rng: np.random.Generator | None = None,
    progress: bool = True,
    *,
    pose: Pose | None = None,
    background: NDArray[np.float64] | None = None,
    carrier_hz: float = 50e3,
) -> SensingMatrix:
    """Measure H the paper's way, through the backend interface only.

    Args:
        backend: Where captures come from (simulator, recording or board).
        grid: The ROI grid in the bar's frame.
        place_obstacle: Callback that puts the calibration obstacle in a cell (for the board
            it prompts the user; for the simulator it sets the scene); ``(None, None)`` means
            an empty scene.
        repeats: Captures averaged per cell (and for the background).
        rng: Noise source for a simulated backend.
        progress: Show a progress bar on stderr.
        pose: The bar's pose during calibration (default: the origin).
        background: A background already measured with :func:`measure_background`; by
            default one is measured first.
        carrier_hz: The burst's frequency, kept with H for baseband use.

    Returns:
        A raw :class:`recon.SensingMatrix`, provenance "simulated-calibration" for a
        deterministic (simulated) backend and "measured" for hardware.

    Raises:
        ValueError: If ``repeats`` is not a positive integer.
    """
    _check_repeats(repeats)
    pose = pose or Pose()
    if background is None:
        background = measure_background(backend, place_obstacle, repeats, rng, pose)
    columns = []
    temps: list[float] = []
    for i in progress_bar(range(grid.n_cells), desc="calibrating", enabled=progress):
        x, y = grid.centers[i]
        place_obstacle(i, (float(x), float(y)))
        columns.append((_mean_capture(backend, pose, repeats, rng, temps) - background).ravel())
    place_obstacle(None, None)
    provenance = "measured" if backend.nondeterministic else "simulated-calibration"
    # The air the captures report (a board's STATUS), else the simulated medium's.
    temperature = getattr(getattr(backend, "medium", None), "temperature_c", 20.0)
    if temps:  # a constant reading is kept exactly (a mean could round it by an ulp)
        temperature = temps[0] if min(temps) == max(temps) else float(np.mean(temps))
    return _wrap(
        np.stack(columns, axis=1),
        grid,
        backend.n_tx,
        backend.n_rx,
        backend.n_samples,
        backend.sample_rate,
        temperature,
        provenance,
        carrier_hz,
    )


def _check_repeats(repeats: int) -> None:
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats must be a positive integer of captures per cell, got {repeats}")


def _mean_capture(
    backend: AcquisitionBackend,
    pose: Pose,
    repeats: int,
    rng: np.random.Generator | None,
    temperatures: list[float] | None = None,
) -> NDArray[np.float64]:
    first = backend.acquire(pose, rng)
    total = first.echoes.astype(float)
    captures = [first]
    for _ in range(int(repeats) - 1):
        acq = backend.acquire(pose, rng)
        total += acq.echoes
        captures.append(acq)
    if temperatures is not None:
        temperatures.extend(a.temperature_c for a in captures if a.temperature_c is not None)
    return total / int(repeats)


def _wrap(
    H: NDArray[np.float64],
    grid: RoiGrid,
    n_tx: int,
    n_rx: int,
    n_samples: int,
    sample_rate: float,
    temperature_c: float,
    provenance: str,
    carrier_hz: float,
) -> SensingMatrix:
    return SensingMatrix(
        H=H,
        grid=grid,
        n_tx=n_tx,
        n_rx=n_rx,
        n_samples=n_samples,
        sample_rate=sample_rate,
        temperature_c=temperature_c,
        provenance=provenance,  # type: ignore[arg-type]
        carrier_hz=carrier_hz,
        representation="raw",
        decimation=1,
    )
