"""`sonar-env paper --random-configs N`: layouts drawn at random, scored with bootstrap CIs."""

from __future__ import annotations

import numpy as np
import pytest

from sonar_env.experiments.configurations import CENTER
from sonar_env.experiments.paper import run_experiment
from sonar_env.experiments.random_layouts import (
    all_center_plus_two,
    format_random_table,
    mean_ci,
    random_sets,
    run_random_layouts,
)


def test_random_sets_are_built_like_the_paper_s_and_seeded() -> None:
    sets = random_sets(200, np.random.default_rng(0))
    assert [len(sets[s]) for s in ("one", "two", "three")] == [200, 200, 200]
    assert all(len(c) == 1 for c in sets["one"])
    for name, k in (("two", 2), ("three", 3)):
        for cells in sets[name]:
            assert cells[0] == CENTER and len(set(cells)) == k  # distinct cells, centre first
            assert all(0 <= r < 5 and 0 <= c < 5 for r, c in cells)
    assert len(set(sets["one"])) > 20  # spread over the grid, not one cell repeated
    assert random_sets(200, np.random.default_rng(0)) == sets
    assert random_sets(200, np.random.default_rng(1)) != sets


def test_every_center_plus_two_layout() -> None:
    layouts = all_center_plus_two()["three"]
    assert len(layouts) == 276 == len({frozenset(c) for c in layouts})


@pytest.mark.parametrize("n", [0, -3, 2.5])
def test_a_bad_count_is_refused(n: float) -> None:
    with pytest.raises(ValueError, match="--random-configs must be a positive number"):
        random_sets(n, np.random.default_rng(0))  # type: ignore[arg-type]


def test_bootstrap_interval_of_a_rate() -> None:
    rng = np.random.default_rng(0)
    assert mean_ci(np.ones(30), rng) == (1.0, 1.0)  # no spread: the value itself
    x = np.array([1.0] * 50 + [0.0] * 50)
    lo, hi = mean_ci(x, rng)
    # The normal approximation: 0.5 +- 1.96 sqrt(0.25 / 100) = [0.402, 0.598].
    assert lo == pytest.approx(0.40, abs=0.03) and hi == pytest.approx(0.60, abs=0.03)


def test_random_layouts_are_scored_beside_the_list() -> None:
    sets = {
        "one": [((0, 0),), ((2, 2),), ((4, 4),)],
        "two": [((2, 2), (1, 2)), ((2, 2), (2, 0)), ((2, 2), (0, 4))],
        "three": [((2, 2), (0, 2), (4, 2)), ((2, 2), (0, 0), (4, 4))],
    }
    report, extras = run_experiment(seed=1, sets=sets, alternatives=False)
    out = run_random_layouts(extras["experiment"], 6, seed=1)
    assert out["n_per_set"] == 6
    for algorithm, by_set in out["algorithms"].items():
        for r in by_set.values():
            assert r["n"] == 6 and 0 <= r["exact"] <= 6
            lo, hi = r["ci95"]
            assert lo <= r["rate"] <= hi
            assert r["shadow_free"]["n"] + r["shadowed"]["n"] == 6
            assert r["shadow_free"]["exact"] + r["shadowed"]["exact"] == r["exact"], algorithm
    # OMP-C finds a single pole anywhere, and nothing hidden behind another.
    assert out["algorithms"]["OMP-C"]["one"]["exact"] == 6
    assert out["algorithms"]["OMP-C"]["three"]["shadowed"]["exact"] == 0
    assert out == run_random_layouts(extras["experiment"], 6, seed=1)  # seeded
    assert "OMP-C      three" in format_random_table(out, report)
