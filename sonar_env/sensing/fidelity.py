"""Rig identification (sim-to-real): fit the simulator's rig and air to a recording.

`sonar-env fidelity --recording run.h5 --json fit.json`

A recording of a known scene (the emulator keeps its ground truth in the file; for a real
scene pass ``--scene FILE`` with the poles as measured) gives, per record, the echoes the
board heard and the pose it heard them from. The simulator, noise-free and before its ADC
(:meth:`EchoSimulator.expected`), predicts them up to the quantities fitted here:

* the air temperature, from the delays: every echo arrives at (path length) / c(T), so the
  residual after the best per-channel amplitude is minimised over T, on a 0.5 C grid and
  then a 0.05 C one (a carrier period is ~3 C of delay at 0.6 m, so the coarse grid
  cannot skip a cycle);
* the per-channel gains: the best amplitude of channel (tx, rx) is g_tx g_rx times the
  unit-gain echo, so in dB it is tx_gain_db[tx] + rx_gain_db[rx], solved by least squares
  over the 16 channels. Only sums are observable: the common level is split evenly
  (mean tx gain = mean rx gain), and differences between channels are exact;
* the analogue noise, from the residual's variance less the ADC's rounding (1/12 LSB^2).

Samples within the crosstalk and feedthrough window (the first ``--gate`` samples) and
clipped samples are left out: the fit is on the pole and wall echoes. The report gives the
relative residual per channel for the fitted and the default simulator, and compares
OMP-C maps of the recorded captures with maps of simulated captures at the same poses.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.rig import Rig
from sonar_env.acoustics.simulator import EchoSimulator
from sonar_env.backends.recording import Recording, read_recording
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

#: Samples left out at the start of every channel: feedthrough ring-down and crosstalk.
DEFAULT_GATE = 200
#: Temperature search range, C (Medium's validity range is -40..60).
SEARCH_RANGE_C = (-10.0, 50.0)


@dataclass(frozen=True)
class FidelityFit:
    """The fitted rig and air, with how well they explain the recording.

    Attributes:
        rig: The fitted rig (the recording's geometry, fitted gains and noise).
        medium: The fitted air (temperature; humidity and pressure as assumed).
        residual_fitted: Relative residual ||y - model|| / ||y|| per channel (n_tx, n_rx).
        residual_default: The same for the default (paper) rig at 20 C.
        records: Records used.
        temperature_curve: ``(T, relative residual)`` of the coarse temperature search.
    """

    rig: Rig
    medium: Medium
    residual_fitted: NDArray[np.float64]
    residual_default: NDArray[np.float64]
    records: int
    temperature_curve: list[tuple[float, float]]


def rig_from_hello(hello: dict[str, Any]) -> Rig:
    """The rig a recording's HELLO describes, unit gains, the paper's acoustics otherwise."""
    kwargs: dict[str, Any] = {"tx_gain_db": None, "rx_gain_db": None}
    positions = hello.get("positions_um")
    if positions:
        kwargs["positions"] = tuple((x * 1e-6, y * 1e-6) for x, y in positions)
    for src, dst, kind in (
        ("sample_rate_hz", "sample_rate", float),
        ("n_samples", "n_samples", int),
        ("adc_bits", "adc_bits", int),
        ("carrier_hz", "center_frequency_hz", float),
        ("burst_cycles", "burst_cycles", int),
    ):
        if hello.get(src) is not None:
            kwargs[dst] = kind(hello[src])
    return Rig(**kwargs)


class _Data:
    """The recorded captures (gated, clipped samples masked) with their scenes and poses."""

    def __init__(self, recording: Recording, scene: Scene, gate: int, full_scale: int) -> None:
        self.scene = scene
        self.poses: list[Pose] = []
        ys, masks = [], []
        for rec in recording.records:
            pose = rec.measured_pose or rec.commanded_pose
            if pose is None:
                continue
            y = rec.echoes.astype(float)[..., gate:]
            ys.append(y)
            masks.append(np.abs(y) < full_scale - 1)
            self.poses.append(pose)
        if not ys:
            raise ValueError(f"{recording.path} holds no record with a pose: nothing to fit")
        self.y = np.stack(ys)  # (R, n_tx, n_rx, m)
        self.mask = np.stack(masks)
        self.y = np.where(self.mask, self.y, 0.0)
        self.gate = gate

    def model(self, rig: Rig, medium: Medium) -> NDArray[np.float64]:
        sim = EchoSimulator(rig, medium, walls=True)
        s = np.stack([sim.expected(self.scene, p)[..., self.gate :] for p in self.poses])
        return np.where(self.mask, s, 0.0)


def _channel_fit(
    y: NDArray[np.float64], s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Best amplitude per channel (n_tx, n_rx) and the total residual energy."""
    ys = np.einsum("rijt,rijt->ij", y, s)
    ss = np.einsum("rijt,rijt->ij", s, s)
    yy = np.einsum("rijt,rijt->ij", y, y)
    a = np.where(ss > 0, ys / np.maximum(ss, 1e-300), 0.0)
    return a, float(np.sum(yy - a * ys))


def fit_recording(
    recording: Recording,
    scene: Scene | None = None,
    *,
    gate: int = DEFAULT_GATE,
    relative_humidity: float = 50.0,
) -> FidelityFit:
    """Fit temperature, gains and noise of the simulator to a recording of a known scene.

    Args:
        recording: The recording (see :func:`sonar_env.backends.recording.read_recording`).
        scene: The scene it was taken of (default: the ground truth kept in the file).
        gate: Samples left out at the start of each channel (crosstalk window).
        relative_humidity: Assumed humidity, percent (it shifts c by ~0.1% per 10% RH).

    Returns:
        The fit.

    Raises:
        ValueError: If no scene is known, or the recording has no usable record.
    """
    scene = scene if scene is not None else recording.scene
    if scene is None or len(scene) + len(scene.walls) == 0:
        raise ValueError(
            f"{recording.path} holds no ground-truth scene: fidelity fits recordings of known "
            "scenes; record on the emulator, or pass --scene FILE with the poles as placed"
        )
    unit = rig_from_hello(recording.rig)
    if not 0 <= gate < unit.n_samples:
        raise ValueError(f"--gate must be in [0, {unit.n_samples}), got {gate}")
    data = _Data(recording, scene, gate, unit.full_scale)
    energy = float(np.sum(data.y**2))
    if energy == 0:
        raise ValueError(f"{recording.path}: every gated sample is zero; nothing to fit")

    def cost(t: float) -> float:
        _, res = _channel_fit(data.y, data.model(unit, Medium(t, relative_humidity)))
        return res / energy

    coarse = np.arange(SEARCH_RANGE_C[0], SEARCH_RANGE_C[1] + 1e-9, 0.5)
    curve = [(float(t), cost(float(t))) for t in coarse]
    best = min(curve, key=lambda tc: tc[1])[0]
    fine = np.arange(best - 0.5, best + 0.5 + 1e-9, 0.05)
    fine = fine[(fine >= -40) & (fine <= 60)]
    t_fit = float(min(fine, key=lambda t: cost(float(t))))
    medium = Medium(round(t_fit, 3), relative_humidity)

    s = data.model(unit, medium)
    amp, _ = _channel_fit(data.y, s)
    n_tx, n_rx = amp.shape
    level = 20.0 * np.log10(np.maximum(np.abs(amp), 1e-12))
    # level[i, j] = tx[i] + rx[j]: least squares with mean(tx) = mean(rx) fixing the gauge.
    A = np.zeros((n_tx * n_rx + 1, n_tx + n_rx))
    for i in range(n_tx):
        for j in range(n_rx):
            A[i * n_rx + j, i] = A[i * n_rx + j, n_tx + j] = 1.0
    A[-1, :n_tx], A[-1, n_tx:] = 1.0 / n_tx, -1.0 / n_rx
    b = np.append(level.reshape(-1), 0.0)
    gains = np.linalg.lstsq(A, b, rcond=None)[0]
    tx_db, rx_db = gains[:n_tx], gains[n_tx:]
    g = 10 ** (tx_db / 20)[:, None] * 10 ** (rx_db / 20)[None, :]
    resid = data.y - g[None, :, :, None] * s
    n_used = int(data.mask.sum())
    var = float(np.sum(resid**2)) / max(n_used, 1)
    noise = math.sqrt(max(var - 1.0 / 12.0, 0.0))
    fitted = dataclasses.replace(
        unit,
        tx_gain_db=tuple(float(round(v, 4)) for v in tx_db),
        rx_gain_db=tuple(float(round(v, 4)) for v in rx_db),
        noise_lsb=round(noise, 4),
    )
    default_rig = Rig.paper()
    default = data.model(default_rig, Medium())
    return FidelityFit(
        rig=fitted,
        medium=medium,
        residual_fitted=_relative(data, data.model(fitted, medium)),
        residual_default=_relative(data, default),
        records=len(data.poses),
        temperature_curve=curve,
    )


def _relative(data: _Data, model: NDArray[np.float64]) -> NDArray[np.float64]:
    num = np.sqrt(np.einsum("rijt->ij", (data.y - model) ** 2))
    den = np.sqrt(np.einsum("rijt->ij", data.y**2))
    return np.where(den > 0, num / np.maximum(den, 1e-300), np.nan)


def compare_maps(recording: Recording, fit: FidelityFit, scene: Scene) -> dict[str, Any]:
    """OMP-C maps of the recorded captures against simulated ones at the same poses.

    Each capture (recorded, fitted simulator, default simulator; noise-free) is
    reconstructed with the env's default sensing matrix (model H, complex baseband, OMP-C)
    and its background; the Jaccard index of the detected cells says how alike two maps are.

    Returns:
        ``{"jaccard_fitted": mean, "jaccard_default": mean, "exact_fitted": fraction of
        identical maps, "exact_default": ..., "records": n}``.
    """
    from recon import RoiGrid
    from sonar_env.backends.base import Acquisition
    from sonar_env.perception.sensor import SonarSensor
    from sonar_env.sensing.model import ARENA_ROI, default_sensing_matrix, simulated_background

    roi: RoiGrid = ARENA_ROI
    paper = Rig.paper()
    H = default_sensing_matrix(roi, paper, Medium())

    def sensor(rig: Rig, medium: Medium) -> Any:
        return SonarSensor(None, H, background=simulated_background(rig, medium))  # type: ignore[arg-type]

    live = sensor(fit.rig, fit.medium)
    sims = {
        "fitted": (EchoSimulator(fit.rig, fit.medium), live),
        "default": (EchoSimulator(paper, Medium()), sensor(paper, Medium())),
    }
    scores: dict[str, list[tuple[float, bool]]] = {k: [] for k in sims}
    for rec in recording.records:
        pose = rec.measured_pose or rec.commanded_pose
        if pose is None:
            continue
        got = live.reconstruct(
            Acquisition(rec.echoes.astype(float), rec.sample_rate, pose)
        ).detected
        for name, (sim, sens) in sims.items():
            echoes = sim.acquire(scene, pose, None)
            want = sens.reconstruct(Acquisition(echoes, rec.sample_rate, pose)).detected
            union = np.count_nonzero(got | want)
            jac = np.count_nonzero(got & want) / union if union else 1.0
            scores[name].append((jac, bool(np.array_equal(got, want))))
    out: dict[str, Any] = {"records": len(scores["fitted"])}
    for name, vals in scores.items():
        out[f"jaccard_{name}"] = float(np.mean([v[0] for v in vals])) if vals else float("nan")
        out[f"exact_{name}"] = float(np.mean([v[1] for v in vals])) if vals else float("nan")
    return out


def fit_report(recording: Recording, fit: FidelityFit, maps: dict[str, Any]) -> dict[str, Any]:
    """The JSON report: ``rig`` (Rig fields), ``medium``, residuals, maps."""
    rig = {
        k: (list(map(list, v)) if k == "positions" else list(v) if isinstance(v, tuple) else v)
        for k, v in dataclasses.asdict(fit.rig).items()
    }
    return {
        "recording": str(recording.path),
        "records": fit.records,
        "rig": rig,
        "medium": dataclasses.asdict(fit.medium),
        "noise_lsb": fit.rig.noise_lsb,
        "residual_per_channel": {
            "fitted": fit.residual_fitted.round(5).tolist(),
            "default": fit.residual_default.round(5).tolist(),
        },
        "residual_mean": {
            "fitted": float(np.nanmean(fit.residual_fitted)),
            "default": float(np.nanmean(fit.residual_default)),
        },
        "maps": maps,
        "temperature_curve": [[t, round(c, 6)] for t, c in fit.temperature_curve],
        "gauge": "only tx_gain_db[i] + rx_gain_db[j] is observable: mean(tx) = mean(rx)",
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env fidelity`."""
    parser.add_argument(
        "--recording", required=True, type=Path, help="a recording of a known scene (required)"
    )
    parser.add_argument("--json", type=Path, help="write the fit here (default: not written)")
    parser.add_argument(
        "--scene",
        type=Path,
        default=None,
        help="the scene as JSON (sonar_env.scene_io) (default: the ground truth in the file)",
    )
    parser.add_argument(
        "--gate",
        type=int,
        default=DEFAULT_GATE,
        help="samples left out at the start of each channel (default: %(default)s)",
    )
    parser.add_argument(
        "--humidity",
        type=float,
        default=50.0,
        help="assumed relative humidity, percent (default: %(default)s)",
    )


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env fidelity`."""
    recording = read_recording(args.recording)
    scene = None
    if args.scene is not None:
        from sonar_env.scene_io import scene_from_json

        scene = scene_from_json(Path(args.scene).read_text())
    fit = fit_recording(recording, scene, gate=args.gate, relative_humidity=args.humidity)
    used_scene = scene if scene is not None else recording.scene
    assert used_scene is not None  # fit_recording refused otherwise
    maps = compare_maps(recording, fit, used_scene)
    report = fit_report(recording, fit, maps)
    print(
        f"fitted {fit.records} records: T = {fit.medium.temperature_c:.2f} C, "
        f"tx_gain_db = {[round(v, 2) for v in fit.rig.tx_gain_db or ()]}, "
        f"rx_gain_db = {[round(v, 2) for v in fit.rig.rx_gain_db or ()]}, "
        f"noise {fit.rig.noise_lsb:.2f} LSB; residual {report['residual_mean']['fitted']:.3f} "
        f"(default rig {report['residual_mean']['default']:.3f}); maps agree "
        f"{maps['jaccard_fitted']:.2f} (default {maps['jaccard_default']:.2f})"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    return 0
