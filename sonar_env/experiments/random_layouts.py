"""The paper's experiment on layouts drawn at random: its scores as a prediction (issue 15).

The paper's 59 configurations fix the answer in advance: its two-obstacle set holds four
same-axis layouts (the centre's column) and our ten three-obstacle pairs two, and a pole
behind another on the axis is shadowed, so the simulated rig scores 20/24 and 8/10
whenever it sees what it should and misses what is hidden. ``sonar-env paper
--random-configs N`` also draws N layouts per set, as the paper's sets are built (one pole
anywhere; the centre plus one other cell; the centre plus two others), reads them with the
parameters tuned on the paper's list, and reports each exact-map rate with a bootstrap
confidence interval, beside the score on the list and split by whether a pole of the
layout is shadowed.
"""

from __future__ import annotations

import warnings
from itertools import combinations
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from recon import RoiGrid
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.experiments.configurations import CENTER, Cell
from sonar_env.experiments.paper_table import ALGORITHMS, SETS
from sonar_env.geometry import Pose


class TunedExperiment(Protocol):
    """What this module uses of a tuned :class:`~sonar_env.experiments.paper.PaperExperiment`.

    A protocol, so that the experiment's module can import this one without a circle.
    """

    grid: RoiGrid
    pose: Pose
    backend: SimulatedBackend

    def draw(self, rng: np.random.Generator, sets: dict[str, list[tuple[Cell, ...]]]) -> Any:
        """Read every layout of ``sets`` once."""

    def detections(
        self, algorithm: str, set_name: str, g: NDArray[np.float64]
    ) -> tuple[NDArray[Any], NDArray[np.bool_]]:
        """Images and detected cells of raw measurements ``g``."""


#: Bootstrap resamples and confidence level of the reported intervals.
N_RESAMPLES = 9999
CONFIDENCE = 0.95


def random_sets(
    n: int, rng: np.random.Generator, rows: int = 5, cols: int = 5
) -> dict[str, list[tuple[Cell, ...]]]:
    """``n`` layouts per set, drawn uniformly (with replacement across layouts).

    "one": a pole in any cell; "two": the centre and one other cell; "three": the centre
    and two other distinct cells (any of the C(24, 2) = 276 pairs).

    Args:
        n: Layouts per set.
        rng: The draw.
        rows: ROI rows.
        cols: ROI columns.

    Returns:
        The three sets, keyed like :func:`~sonar_env.experiments.configurations.paper_sets`.

    Raises:
        ValueError: If ``n`` is not a positive integer.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"--random-configs must be a positive number of layouts, got {n}")
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    others = [c for c in cells if c != CENTER]
    pairs = list(combinations(others, 2))
    one: list[tuple[Cell, ...]] = [(cells[i],) for i in rng.integers(0, len(cells), int(n))]
    two: list[tuple[Cell, ...]] = [
        (CENTER, others[i]) for i in rng.integers(0, len(others), int(n))
    ]
    three: list[tuple[Cell, ...]] = [
        (CENTER, *pairs[i]) for i in rng.integers(0, len(pairs), int(n))
    ]
    return {"one": one, "two": two, "three": three}


def all_center_plus_two(rows: int = 5, cols: int = 5) -> dict[str, list[tuple[Cell, ...]]]:
    """Every three-obstacle layout with the centre fixed: the 276 the ten pairs come from."""
    others = [(r, c) for r in range(rows) for c in range(cols) if (r, c) != CENTER]
    return {"three": [(CENTER, a, b) for a, b in combinations(others, 2)]}


def mean_ci(
    values: NDArray[np.float64], rng: np.random.Generator, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (``scipy.stats.bootstrap``).

    A sample of one value repeated (every layout exact, or none) has no spread to resample:
    its interval is that value.

    Args:
        values: One value per layout (1.0 exact, 0.0 not).
        rng: The resampling.
        confidence: The interval's level.

    Returns:
        ``(low, high)``.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return (float("nan"), float("nan"))
    if np.all(x == x[0]):
        return (float(x[0]), float(x[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        ci = stats.bootstrap(
            (x,),
            np.mean,
            confidence_level=confidence,
            n_resamples=N_RESAMPLES,
            method="percentile",
            rng=rng,
        ).confidence_interval
    return (float(ci.low), float(ci.high))


def score_layouts(
    exp: TunedExperiment,
    sets: dict[str, list[tuple[Cell, ...]]],
    rng: np.random.Generator,
    ci_rng: np.random.Generator,
) -> dict[str, Any]:
    """Read ``sets`` once and score every algorithm on them, layout by layout.

    Args:
        exp: A tuned experiment (:meth:`PaperExperiment.tune` has run).
        sets: The layouts, keyed by set name ("one", "two", "three": the thresholds').
        rng: Placement jitter and noise of the reading.
        ci_rng: The bootstrap's resampling.

    Returns:
        Per algorithm and set: exact count, rate and its interval, and the same split into
        layouts with and without a shadowed pole (the simulator's occlusion labels).
    """
    draw = exp.draw(rng, sets)
    shadowed = {
        s: np.array(
            [bool(exp.backend.simulator.occlusion(sc, exp.pose).shadowed.any()) for sc in scenes]
        )
        for s, scenes in draw.scenes.items()
    }
    results: dict[str, dict[str, Any]] = {}
    for algorithm in ALGORITHMS:
        results[algorithm] = {}
        for s, configs in sets.items():
            _, det = exp.detections(algorithm, s, draw.g[s])
            exact = np.array(
                [
                    np.array_equal(det[..., b], _truth(exp.grid, cells))
                    for b, cells in enumerate(configs)
                ],
                dtype=float,
            )
            lo, hi = mean_ci(exact, ci_rng)
            sh = shadowed[s]
            results[algorithm][s] = {
                "exact": int(exact.sum()),
                "n": len(configs),
                "rate": float(exact.mean()),
                "ci95": [lo, hi],
                "shadow_free": {"exact": int(exact[~sh].sum()), "n": int((~sh).sum())},
                "shadowed": {"exact": int(exact[sh].sum()), "n": int(sh.sum())},
            }
    return {
        "layouts": {s: [[list(c) for c in cells] for cells in v] for s, v in sets.items()},
        "shadowed": {s: v.tolist() for s, v in shadowed.items()},
        "algorithms": results,
    }


def _truth(grid: RoiGrid, cells: tuple[Cell, ...]) -> NDArray[np.bool_]:
    t = np.zeros(grid.shape, dtype=bool)
    for r, c in cells:
        t[r, c] = True
    return t


def run_random_layouts(exp: TunedExperiment, n: int, seed: int) -> dict[str, Any]:
    """``n`` random layouts per set, scored as a prediction (``--random-configs``).

    Args:
        exp: The tuned experiment of the paper's list.
        n: Layouts per set.
        seed: Seeds the layouts, their reading and the bootstrap (separate streams from
            the experiment's calibration, training and scored draws).

    Returns:
        The JSON-ready section ``random_configs`` of the report.
    """
    sets = random_sets(n, np.random.default_rng([seed, 3]), exp.grid.rows, exp.grid.cols)
    out = score_layouts(
        exp, sets, np.random.default_rng([seed, 4]), np.random.default_rng([seed, 5])
    )
    out["n_per_set"] = int(n)
    out["method"] = (
        "layouts drawn uniformly per set (one: any cell; two: centre + any other; three: "
        "centre + any two others); lambda, novelty and thresholds as tuned on the paper's "
        f"list; exact-map rate with a {100 * CONFIDENCE:g}% percentile bootstrap interval "
        f"(scipy.stats.bootstrap, {N_RESAMPLES} resamples)"
    )
    return out


def format_random_table(random: dict[str, Any], report: dict[str, Any]) -> str:
    """Exact-map rates on random layouts beside the scores on the paper's list."""
    lines = [
        f"random layouts ({random['n_per_set']} per set): exact-map rate [95% CI] "
        "vs the paper's list (ours); shadow-free / shadowed layouts exact"
    ]
    for a in ALGORITHMS:
        for s in SETS:
            r = random["algorithms"].get(a, {}).get(s)
            listed = report["algorithms"].get(a, {}).get(s)
            if r is None or listed is None:
                continue
            lo, hi = r["ci95"]
            sf, sh = r["shadow_free"], r["shadowed"]
            lines.append(
                f"{a:<10} {s:<6} {r['rate']:.2f} [{lo:.2f}, {hi:.2f}]   list "
                f"{listed['score']:>2}/{listed['n']:<2} ({listed['score'] / listed['n']:.2f})   "
                f"{sf['exact']}/{sf['n']} / {sh['exact']}/{sh['n']}"
            )
    return "\n".join(lines)
