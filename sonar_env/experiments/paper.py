"""The paper's experiment on the simulated rig: 59 configurations, six algorithms.

``sonar-env paper --json PATH --figures DIR [--seed N]`` calibrates H the paper's way
(:func:`sonar_env.sensing.calibration.calibrate` with a :class:`SimulatedBackend`: one pole per
cell, repeats averaged, the empty-scene background subtracted), then reconstructs the 25
one-, 24 two- and 10 three-obstacle configurations of section 3.2 with PINV, TIKH and OMP on
the real ("-R": raw echoes) and complex ("-C": analytic signal of every channel, full rate)
models, and scores them as section 4.2 does.

What makes the simulated rig imperfect, as the paper's was: analogue noise (3 LSB rms) and
the ADC; poles placed by hand, each placement off the cell centre by a Gaussian 1 mm per
axis (calibration and test alike), which moves a real-valued echo by up to a third of a
carrier period; and the air warmer by 0.5 C at test than at calibration (BRIEF section 5:
H goes stale with temperature). Nothing is tuned on the scored draws: lambda (L-curve),
the OMP novelty eps (novelty curves) and the PINV/TIKH thresholds (ROC curves) are chosen on
a separate training draw of the same 59 configurations.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

import recon
from recon import RoiGrid, SensingMatrix
from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.physics import PHYSICS_MODELS, PhysicsModel
from sonar_env.acoustics.rig import Rig
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.experiments.configurations import THREE_OBSTACLE_PAIRS, Cell, paper_sets
from sonar_env.experiments.paper_table import ALGORITHMS, PAPER_RESULTS, SETS
from sonar_env.geometry import Pose
from sonar_env.scene import Cylinder, Scene
from sonar_env.sensing.calibration import (
    calibrate,
    measure_background,
    model_sensing_matrix_for_points,
)


@dataclass(frozen=True)
class PaperSetup:
    """How the simulated experiment is run.

    Attributes:
        rig: The bar (the paper's by default).
        medium: The air at calibration.
        temperature_drift_c: How much warmer the air is when the scenes are read than when
            H was calibrated, C.
        placement_jitter_m: Standard deviation per axis of a hand-placed pole's offset from
            its cell centre, metres.
        repeats: Captures averaged per calibration cell (and for the background).
        second_order: Simulate pole -> pole -> receiver reflections.
        max_atoms: OMP's iteration cap (paper: 10).
        complex_model: "analytic" (the paper's Hilbert transform, full rate) or "baseband"
            (the analytic signal demodulated and decimated by 8).
        orbit_deg: The second pose: the bar orbits the ROI centre by this angle, facing it.
        physics: The simulator's physics; the legacy model (centre directivity, white
            noise) by default, the one the published table was made with (issue 15).
    """

    rig: Rig = field(default_factory=Rig.paper)
    medium: Medium = field(default_factory=Medium)
    temperature_drift_c: float = 0.5
    placement_jitter_m: float = 0.001
    repeats: int = 8
    second_order: bool = True
    max_atoms: int = 10
    complex_model: Literal["analytic", "baseband"] = "analytic"
    orbit_deg: float = 90.0
    physics: PhysicsModel = field(default_factory=PhysicsModel.legacy)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.temperature_drift_c) and abs(self.temperature_drift_c) <= 20):
            raise ValueError(
                f"temperature_drift_c must be within +-20 C, got {self.temperature_drift_c}"
            )
        if not (math.isfinite(self.placement_jitter_m) and 0 <= self.placement_jitter_m <= 0.01):
            raise ValueError(
                f"placement_jitter_m must be 0..0.01 m (a pole stays in its cell), "
                f"got {self.placement_jitter_m}"
            )
        if int(self.repeats) != self.repeats or self.repeats < 1:
            raise ValueError(f"repeats must be a positive integer, got {self.repeats}")
        if self.complex_model not in ("analytic", "baseband"):
            raise ValueError(
                f"complex_model must be 'analytic' or 'baseband', got {self.complex_model!r}"
            )


@dataclass
class _Draw:
    """One reading of every configuration: measurements and their scenes."""

    cells: dict[str, list[tuple[Cell, ...]]]
    scenes: dict[str, list[Scene]]
    g: dict[str, NDArray[np.float64]]  # set -> raw g, shape (m, n_configs)


class PaperExperiment:
    """The experiment's state: calibrated models, backends, chosen parameters.

    Args:
        setup: How the experiment is run.
        seed: Seeds calibration, the training draw and the scored draw (three streams).
        grid: The ROI (the paper's 5 x 5, 2.5 cm, 60 cm ahead by default).
        sets: Restrict to these configurations (default: the paper's 59).
        progress: Show progress on stderr.
    """

    def __init__(
        self,
        setup: PaperSetup | None = None,
        seed: int = 0,
        grid: RoiGrid | None = None,
        sets: dict[str, list[tuple[Cell, ...]]] | None = None,
        progress: bool = False,
    ) -> None:
        self.setup = setup or PaperSetup()
        self.seed = int(seed)
        self.grid = grid or RoiGrid.paper()
        self.sets = sets or paper_sets()
        self.progress = progress
        self.pose = Pose()
        s = self.setup
        cal_rng = np.random.default_rng([self.seed, 0])
        self.cal_backend = SimulatedBackend(
            rig=s.rig,
            medium=s.medium,
            walls=False,
            second_order=s.second_order,
            physics=s.physics,
        )
        test_medium = replace(
            s.medium, temperature_c=s.medium.temperature_c + s.temperature_drift_c
        )
        self.backend = SimulatedBackend(
            rig=s.rig,
            medium=test_medium,
            walls=False,
            second_order=s.second_order,
            physics=s.physics,
        )

        def place(cell: int | None, xy: tuple[float, float] | None) -> None:
            if xy is None:
                self.cal_backend.scene = Scene()
                return
            jitter = cal_rng.normal(0.0, s.placement_jitter_m, 2)
            self.cal_backend.scene = Scene([Cylinder(xy[0] + jitter[0], xy[1] + jitter[1])])

        self.background = measure_background(
            self.cal_backend, place, s.repeats, cal_rng, self.pose
        ).ravel()
        self.H = calibrate(
            self.cal_backend,
            self.grid,
            place,
            s.repeats,
            cal_rng,
            progress,
            pose=self.pose,
            background=self.background.reshape(s.rig.n_tx, s.rig.n_rx, -1),
            carrier_hz=s.rig.center_frequency_hz,
        )
        self.models = {"R": self._model(self.H, "R"), "C": self._model(self.H, "C")}
        self.lam: dict[str, float] = {}
        self.novelty: dict[str, float] = {}
        self.thresholds: dict[str, dict[str, float]] = {}
        self.novelty_curves: dict[str, list[NDArray[np.float64]]] = {}

    # ------------------------------------------------------------------ model
    def _model(self, H: SensingMatrix, kind: str) -> SensingMatrix:
        if kind == "R":
            return H.normalized()[0]
        Hc = H.analytic() if self.setup.complex_model == "analytic" else H.baseband(8)
        return Hc.normalized()[0]

    def _signal(self, model: SensingMatrix, g: NDArray[np.float64]) -> NDArray:
        gt = model.transform(g)
        return gt / np.linalg.norm(gt, axis=0)

    # ------------------------------------------------------------------ draws
    def draw(
        self, rng: np.random.Generator, sets: dict[str, list[tuple[Cell, ...]]] | None = None
    ) -> _Draw:
        """Place and read every configuration once (jittered poles, noisy captures).

        Args:
            rng: Placement jitter and noise.
            sets: Other configurations to read (default: the experiment's own).
        """
        sets = self.sets if sets is None else sets
        scenes: dict[str, list[Scene]] = {}
        g: dict[str, NDArray[np.float64]] = {}
        centers = self.grid.centers
        for name, configs in sets.items():
            scenes[name], cols = [], []
            for cells in configs:
                idx = [r * self.grid.cols + c for r, c in cells]
                pts = centers[idx] + rng.normal(0.0, self.setup.placement_jitter_m, (len(idx), 2))
                scene = Scene([Cylinder(float(x), float(y)) for x, y in pts])
                scenes[name].append(scene)
                cols.append(self._read(scene, self.pose, rng))
            g[name] = np.stack(cols, axis=1)
        return _Draw(dict(sets), scenes, g)

    def _read(self, scene: Scene, pose: Pose, rng: np.random.Generator) -> NDArray[np.float64]:
        self.backend.scene = scene
        return self.backend.acquire(pose, rng).echoes.ravel() - self.background

    def _truth(self, cells: tuple[Cell, ...]) -> NDArray[np.bool_]:
        t = np.zeros(self.grid.shape, dtype=bool)
        for r, c in cells:
            t[r, c] = True
        return t

    # ------------------------------------------------------------ algorithms
    def images(
        self, algorithm: str, g: NDArray[np.float64]
    ) -> tuple[NDArray, NDArray[np.bool_] | None]:
        """Images (rows, cols, B) of raw measurements g (m, B); OMP also returns its detections."""
        method, kind = algorithm.split("-")
        model = self.models[kind]
        gt = self._signal(model, g)
        if method == "PINV":
            return recon.pinv(model, gt).image, None
        if method == "TIKH":
            return recon.tikhonov(model, gt, lam=self.lam[kind]).image, None
        rec = recon.omp(model, gt, max_atoms=self.setup.max_atoms, novelty=self.novelty[kind])
        return rec.image, rec.image > 0

    def detections(
        self, algorithm: str, set_name: str, g: NDArray[np.float64]
    ) -> tuple[NDArray, NDArray[np.bool_]]:
        """Images and detected cells (thresholded for PINV/TIKH, the support for OMP)."""
        image, det = self.images(algorithm, g)
        if det is None:
            th = self.thresholds[algorithm][set_name]
            det = np.stack(
                [recon.threshold_image(image[..., b], th) for b in range(image.shape[-1])], axis=-1
            )
        return image, det

    # ----------------------------------------------------------------- tuning
    def tune(self, train: _Draw) -> None:
        """Choose lambda, novelty and thresholds on the training draw only."""
        all_g = np.concatenate([train.g[s] for s in self.sets], axis=1)
        truths = [self._truth(c) for s in self.sets for c in self.sets[s]]
        for kind, model in self.models.items():
            gt = self._signal(model, all_g)
            lams = []
            for b in range(gt.shape[1]):
                try:
                    lams.append(recon.lcurve(model, gt[:, b]).lam)
                except ValueError:  # no interior corner for this scene: it has no say
                    continue
            # The paper found one lambda for all three sets: the median over every scene.
            self.lam[kind] = float(np.median(lams))
            full = recon.omp(model, gt, max_atoms=self.setup.max_atoms, novelty=0.0)
            self.novelty_curves[kind] = [-np.diff(np.asarray(h)) for h in full.residual_norms]
            self.novelty[kind] = self._choose_novelty(model, gt, truths)
        for algorithm in ALGORITHMS:
            if algorithm.startswith("OMP"):
                continue
            self.thresholds[algorithm] = {}
            for s in self.sets:
                image, _ = self.images(algorithm, train.g[s])
                imgs = [image[..., b] for b in range(image.shape[-1])]
                tr = [self._truth(c) for c in self.sets[s]]
                self.thresholds[algorithm][s] = _plateau_threshold(imgs, tr)

    def _choose_novelty(
        self, model: SensingMatrix, gt: NDArray, truths: list[NDArray[np.bool_]]
    ) -> float:
        """The eps where the novelty curves part, from the exact training maps it gives.

        A true pole brings a residual drop of 0.3-0.9 of the normalised signal, a spurious
        atom (noise, a stale H) a few hundredths; eps is swept between the two.
        """
        grid = np.geomspace(0.005, 0.5, 61)
        scores = []
        for eps in grid:
            rec = recon.omp(model, gt, max_atoms=self.setup.max_atoms, novelty=float(eps))
            det = rec.image > 0
            scores.append(sum(np.array_equal(det[..., b], t) for b, t in enumerate(truths)))
        scores_a = np.asarray(scores)
        # The plateau within 5% of the best, and its geometric middle: the curves' gap is
        # wide on a log scale, and one or two lucky scenes should not pull eps to its edge.
        best = grid[scores_a >= 0.95 * scores_a.max()]
        return float(np.sqrt(best.min() * best.max()))

    # ---------------------------------------------------------------- scoring
    def score(self, test: _Draw) -> dict[str, Any]:
        """Score every algorithm on the test draw (section 4.2's three assessments)."""
        results: dict[str, dict[str, Any]] = {}
        misses: list[dict[str, Any]] = []
        euclid: dict[str, dict[str, list[float]]] = {s: {} for s in self.sets}
        examples: dict[str, dict[str, Any]] = {s: {} for s in self.sets}
        for algorithm in ALGORITHMS:
            results[algorithm] = {}
            for s, configs in self.sets.items():
                image, det = self.detections(algorithm, s, test.g[s])
                exact, tp, fp, n_true, n_empty, dists = 0, 0, 0, 0, 0, []
                for b, cells in enumerate(configs):
                    truth = self._truth(cells)
                    d = det[..., b]
                    exact += int(np.array_equal(d, truth))
                    tp += int((d & truth).sum())
                    fp += int((d & ~truth).sum())
                    n_true += int(truth.sum())
                    n_empty += int((~truth).sum())
                    dists.append(recon.euclidean_error(image[..., b], np.array(cells)))
                    missed = [list(c) for c in cells if not d[c]]
                    if missed:
                        occ = self.backend.simulator.occlusion(test.scenes[s][b], self.pose)
                        labels = [bool(occ.shadowed[i]) for i, c in enumerate(cells) if not d[c]]
                        misses.append(
                            {
                                "algorithm": algorithm,
                                "set": s,
                                "config": b,
                                "obstacles": [list(c) for c in cells],
                                "missed": missed,
                                "shadowed": all(labels),
                                "shadowed_each": labels,
                            }
                        )
                examples[s][algorithm] = (image, det)
                euclid[s][algorithm] = dists
                results[algorithm][s] = {
                    "score": exact,
                    "n": len(configs),
                    "tp_rate": tp / n_true if n_true else 0.0,
                    "fp_rate": fp / n_empty if n_empty else 0.0,
                    "euclid_median": float(np.median(dists)),
                    "euclid_mean": float(np.mean(dists)),
                }
        kw = {}
        for s in self.sets:
            groups = {a: np.asarray(euclid[s][a]) for a in ALGORITHMS}
            try:
                h, p = recon.kruskal_wallis(groups)
            except ValueError:  # every distance identical: no ranking to test
                h, p = 0.0, 1.0
            kw[s] = {"H": h if math.isfinite(h) else 0.0, "p": p if math.isfinite(p) else 1.0}
        return {
            "algorithms": results,
            "misses": misses,
            "kruskal_wallis": kw,
            "euclid": euclid,
            "examples": examples,
        }

    # ------------------------------------------------------------ second pose
    def orbit_pose(self, degrees: float) -> Pose:
        """The bar orbited about the ROI centre by ``degrees``, still facing it."""
        cx, cy = self.pose.to_world(self.grid.center)
        a = math.radians(degrees)
        bx, by = self.pose.x - cx, self.pose.y - cy
        x = cx + bx * math.cos(a) - by * math.sin(a)
        y = cy + bx * math.sin(a) + by * math.cos(a)
        return Pose(x, y, self.pose.heading + a)

    def second_look(
        self,
        test: _Draw,
        misses: list[dict[str, Any]],
        pose: Pose,
        model: SensingMatrix | None,
        rng: np.random.Generator,
    ) -> dict[str, Any]:
        """Read every OMP-C miss again from ``pose``; count those whose missed poles are found.

        ``model`` is the complex H whose columns are the world cells seen from ``pose``; with
        None, the calibrated bar-frame H is used and detections map back through the grid
        (exact for a 90-degree orbit, which maps the 5 x 5 grid onto itself).
        """
        resolved, cases = 0, []
        for m in misses:
            if m["algorithm"] != "OMP-C":
                continue
            scene = test.scenes[m["set"]][m["config"]]
            g = self._read(scene, pose, rng)[:, None]
            if model is None:
                mdl = self.models["C"]
                rec = recon.omp(mdl, self._signal(mdl, g), self.setup.max_atoms, self.novelty["C"])
                found = {
                    tuple(
                        int(v)
                        for v in self.grid.cell_of(
                            self.pose.to_bar(pose.to_world(self.grid.centers[i]))
                        )[0]
                    )
                    for i in np.flatnonzero(rec.image.ravel() > 0)
                }
            else:
                rec = recon.omp(
                    model, self._signal(model, g), self.setup.max_atoms, self.novelty["C"]
                )
                found = {
                    divmod(int(i), self.grid.cols) for i in np.flatnonzero(np.ravel(rec.image) > 0)
                }
            ok = all(tuple(c) in found for c in m["missed"])
            resolved += ok
            cases.append(
                {
                    "obstacles": m["obstacles"],
                    "missed": m["missed"],
                    "found": sorted([list(c) for c in found]),
                    "resolved": ok,
                }
            )
        return {"resolved": resolved, "total": len(cases), "cases": cases}

    def model_for_pose(self, pose: Pose) -> SensingMatrix:
        """Complex model H whose columns are the world ROI cells seen from ``pose``."""
        pts = pose.to_bar(self.pose.to_world(self.grid.centers))
        H = model_sensing_matrix_for_points(
            pts, self.setup.rig, self.setup.medium, physics=self.setup.physics
        )
        raw = replace(self.H, H=H, provenance="model")
        return self._model(raw, "C")


def _plateau_threshold(images: list[NDArray], truths: list[NDArray[np.bool_]]) -> float:
    """The ROC operating point of equal misclassification costs, mid-plateau.

    The paper reads its thresholds off ROC curves without saying which point. With 1-3 true
    cells against 22-24 empty ones, Youden's J (TPR - FPR) trades ten false cells for one
    true one; the point where the ROC touches a line of slope n_empty / n_true (the fewest
    misclassified cells, FN + FP) does not. Where that count is flat over a range of
    thresholds, the middle of the range keeps the most margin to either side.
    """
    fpr, tpr, th = recon.roc_curve(images, truths)
    n_true = sum(int(np.sum(t)) for t in truths)
    n_empty = sum(int(np.size(t) - np.sum(t)) for t in truths)
    errors = (1.0 - tpr) * n_true + fpr * n_empty
    best = th[errors <= errors.min() + 1e-9]
    return float(0.5 * (best.min() + best.max()))


def _clearance_note(exp: PaperExperiment, shift: float, near_row: int) -> float:
    """Sideways clearance (m) gained at a near pole on the axis, far pole at the centre.

    Moving the bar by ``shift`` turns the leg about the far pole: at the near pole, d1 from
    the bar and d2 before the far one, it moves by shift * d2 / (d1 + d2).
    """
    near = exp.grid.centers[near_row * exp.grid.cols + 2]
    far = exp.grid.centers[2 * exp.grid.cols + 2]
    d1, d2 = near[0], far[0] - near[0]
    return float(shift * d2 / (d1 + d2))


def run_experiment(
    setup: PaperSetup | None = None,
    seed: int = 0,
    sets: dict[str, list[tuple[Cell, ...]]] | None = None,
    progress: bool = False,
    alternatives: bool = True,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run the whole experiment.

    Args:
        setup: How it is run.
        seed: Master seed (calibration, training and scored draws are separate streams).
        sets: Restrict to these configurations (default: the paper's 59).
        progress: Progress on stderr.
        alternatives: Also measure other second poses (sideways moves, smaller orbits).

    Returns:
        ``(report, extras)``: the JSON-ready report and arrays for the figures.
    """
    exp = PaperExperiment(setup, seed, sets=sets, progress=progress)
    train = exp.draw(np.random.default_rng([exp.seed, 1]))
    exp.tune(train)
    test_rng = np.random.default_rng([exp.seed, 2])
    test = exp.draw(test_rng)
    scored = exp.score(test)
    pose2 = exp.orbit_pose(exp.setup.orbit_deg)
    second = exp.second_look(test, scored["misses"], pose2, None, test_rng)
    second["pose"] = {"x": pose2.x, "y": pose2.y, "heading_deg": math.degrees(pose2.heading)}
    c1, c2 = _clearance_note(exp, 0.05, 1), _clearance_note(exp, 0.10, 1)
    w1, w2 = _clearance_note(exp, 0.05, 0), _clearance_note(exp, 0.10, 0)
    second["H"] = "the calibrated bar-frame H (the ROI maps onto itself)"
    second["why"] = (
        f"The bar orbits the ROI centre by {exp.setup.orbit_deg:g} deg at the same 60 cm range, "
        "facing it. Poles that were on one axis 2.5-5 cm apart then stand side by side at equal "
        "range, off each other's legs; a 90-degree orbit maps the 5 x 5 grid onto itself, so the "
        "calibrated bar-frame H is reused and each detection maps back to a world cell exactly. "
        "A sideways move of s turns a leg about the far pole and moves it past the near pole by "
        f"only s d2/(d1+d2): {100 * c1:.2f} / {100 * c2:.2f} cm for s = 5 / 10 cm with the near "
        f"pole 2.5 cm ahead, {100 * w1:.2f} / {100 * w2:.2f} cm with it 5 cm ahead, against a "
        "1.25 cm radius and a 1.3-1.8 cm Fresnel half-width: the shadow stays (alternatives, "
        "read with model H for each moved view)."
    )
    if alternatives:
        alts = []
        moves = [
            ("sideways 5 cm", exp.pose.compose(0.0, 0.05, 0.0)),
            ("sideways 10 cm", exp.pose.compose(0.0, 0.10, 0.0)),
            (
                "sideways 10 cm, turned to face the ROI centre",
                exp.pose.compose(0.0, 0.10, -math.atan2(0.10, exp.grid.center[0])),
            ),
            ("orbit 30 deg", exp.orbit_pose(30.0)),
            ("orbit 45 deg", exp.orbit_pose(45.0)),
            ("orbit 90 deg", exp.orbit_pose(90.0)),
        ]
        for name, pose in moves:
            res = exp.second_look(test, scored["misses"], pose, exp.model_for_pose(pose), test_rng)
            alts.append(
                {
                    "name": name,
                    "pose": [pose.x, pose.y, math.degrees(pose.heading)],
                    "resolved": res["resolved"],
                    "total": res["total"],
                    "H": "model",
                }
            )
        second["alternatives"] = alts
    s = exp.setup
    report = {
        "seed": exp.seed,
        "setup": {
            "temperature_c": s.medium.temperature_c,
            "relative_humidity": s.medium.relative_humidity,
            "temperature_drift_c": s.temperature_drift_c,
            "placement_jitter_m": s.placement_jitter_m,
            "repeats": s.repeats,
            "second_order": s.second_order,
            "physics": s.physics.name,
            "directivity": s.physics.directivity,
            "noise": s.physics.noise,
            "noise_lsb": s.rig.noise_lsb,
            "adc_bits": s.rig.adc_bits,
            "complex_model": s.complex_model,
            "complex_model_note": "-C: analytic signal (Hilbert transform per channel), full rate",
            "H_provenance": exp.H.provenance,
        },
        "configurations": {
            "three_obstacle_pairs": [[list(a), list(b)] for a, b in THREE_OBSTACLE_PAIRS],
            "center": [2, 2],
        },
        "chosen": {
            "lambda": exp.lam,
            "novelty": exp.novelty,
            "thresholds": exp.thresholds,
            "rules": {
                "lambda": "median of per-scene L-curve corners (training draw)",
                "novelty": "geometric middle of the eps plateau within 5% of the "
                "most exact OMP maps (training draw)",
                "thresholds": "ROC per set (training draw): fewest misclassified cells "
                "(equal costs), middle of the plateau",
            },
        },
        "algorithms": scored["algorithms"],
        "kruskal_wallis": scored["kruskal_wallis"],
        "misses": scored["misses"],
        "second_pose": second,
        "paper": PAPER_RESULTS,
    }
    extras = {"experiment": exp, "train": train, "test": test, "scored": scored}
    return report, extras


def format_tables(report: dict[str, Any]) -> str:
    """The paper's Table 2 (TP/FP) and exact scores, ours beside the paper's."""
    lines = ["algorithm  set     score (paper)   TP% (paper)     FP% (paper)"]
    for a in ALGORITHMS:
        for s in SETS:
            r = report["algorithms"].get(a, {}).get(s)
            if r is None:
                continue
            ptp, pfp = PAPER_RESULTS["tp_fp"][a][s]
            psc = PAPER_RESULTS["score"].get(a, {}).get(s, "-")
            lines.append(
                f"{a:<10} {s:<6} {r['score']:>3}/{r['n']:<3} ({psc!s:>3})   "
                f"{100 * r['tp_rate']:5.1f} ({ptp:5.1f})   {100 * r['fp_rate']:5.2f} ({pfp:5.2f})"
            )
    ch = report["chosen"]
    lines.append(
        f"lambda: R {ch['lambda'].get('R', float('nan')):.4g} (paper 0.5626), "
        f"C {ch['lambda'].get('C', float('nan')):.4g} (paper 0.3106)"
    )
    lines.append(
        f"novelty eps: R {ch['novelty'].get('R', float('nan')):.3g} (paper 0.03), "
        f"C {ch['novelty'].get('C', float('nan')):.3g} (paper 0.1)"
    )
    for a, th in ch["thresholds"].items():
        lines.append(f"threshold {a}: " + ", ".join(f"{s} {v:.2f}" for s, v in th.items()))
    sp = report["second_pose"]
    lines.append(f"second pose: {sp['resolved']}/{sp['total']} OMP-C misses resolved")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sonar-env paper``."""
    parser.add_argument("--json", type=Path, help="write the results here (default: not written)")
    parser.add_argument(
        "--figures", type=Path, help="write PNG figures into this folder (default: none)"
    )
    parser.add_argument("--seed", type=int, default=0, help="master seed (default: 0)")
    parser.add_argument("--quiet", action="store_true", help="no tables or progress (default: off)")
    parser.add_argument(
        "--physics",
        choices=sorted(PHYSICS_MODELS),
        default="legacy",
        help="simulator physics: legacy (centre directivity, white noise: the published "
        "table) or current (specular-point directivity, receive-band noise) "
        "(default: legacy)",
    )
    parser.add_argument(
        "--random-configs",
        type=int,
        default=0,
        metavar="N",
        help="also draw N layouts per set at random (seeded) and report their exact-map "
        "rates with 95%% bootstrap CIs beside the paper's list (default: 0, none)",
    )


def run(args: argparse.Namespace) -> int:
    """Run ``sonar-env paper``."""
    n_random = int(getattr(args, "random_configs", 0) or 0)
    if n_random < 0:
        raise ValueError(f"--random-configs must be 0 or a positive number, got {n_random}")
    setup = PaperSetup(physics=PhysicsModel.named(getattr(args, "physics", "legacy")))
    report, extras = run_experiment(setup, seed=args.seed, progress=not args.quiet)
    if n_random:
        from sonar_env.experiments.random_layouts import format_random_table, run_random_layouts

        report["random_configs"] = run_random_layouts(extras["experiment"], n_random, args.seed)
    if args.figures is not None:
        from sonar_env.experiments.figures import write_figures

        report["figures"] = write_figures(report, extras, args.figures)
    if not args.quiet:
        print(format_tables(report))
        if n_random:
            print(format_random_table(report["random_configs"], report))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2, default=_json_default))
    return 0


def _json_default(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


if __name__ == "__main__":  # pragma: no cover
    ns = argparse.ArgumentParser()
    add_arguments(ns)
    sys.exit(run(ns.parse_args()))
