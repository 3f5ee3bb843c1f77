import json

import numpy as np
import pytest

from sonar_env.experiments.configurations import THREE_OBSTACLE_PAIRS, paper_sets
from sonar_env.experiments.paper import ALGORITHMS, PaperSetup, format_tables, run_experiment


def test_configurations_match_the_paper():
    sets = paper_sets()
    assert [len(sets[s]) for s in ("one", "two", "three")] == [25, 24, 10]
    assert all((2, 2) in c for c in sets["two"] + sets["three"])
    assert len(set(THREE_OBSTACLE_PAIRS)) == 10
    same_axis = [p for p in THREE_OBSTACLE_PAIRS if p[0][1] == p[1][1] == 2]
    assert same_axis  # the shadow case is in the set


def small_sets():
    return {
        "one": [((0, 0),), ((2, 2),), ((4, 4),), ((1, 3),)],
        "two": [((2, 2), (1, 2)), ((2, 2), (2, 0)), ((2, 2), (0, 4)), ((2, 2), (3, 1))],
        "three": [((2, 2), (0, 2), (4, 2)), ((2, 2), (0, 0), (4, 4))],
    }


def test_reduced_run_machinery():
    report, extras = run_experiment(seed=1, sets=small_sets(), alternatives=False)
    assert sorted(report["algorithms"]) == sorted(ALGORITHMS)
    for a in ALGORITHMS:
        for s, n in (("one", 4), ("two", 4), ("three", 2)):
            r = report["algorithms"][a][s]
            assert r["n"] == n
            assert 0 <= r["tp_rate"] <= 1 and 0 <= r["fp_rate"] <= 1
            assert set(r) >= {"score", "n", "tp_rate", "fp_rate", "euclid_median"}
    assert report["algorithms"]["OMP-C"]["one"]["score"] == 4
    # The same-axis pair hides its far pole from OMP-C, and the simulator labels it shadowed.
    omp_c = [m for m in report["misses"] if m["algorithm"] == "OMP-C"]
    assert omp_c and all(m["shadowed"] for m in omp_c)
    sp = report["second_pose"]
    assert sp["total"] == len(omp_c) and sp["resolved"] == sp["total"]
    assert {"pose", "why"} <= set(sp)
    assert report["chosen"]["lambda"]["C"] > 0 and report["chosen"]["novelty"]["C"] > 0
    json.dumps(report)  # JSON-ready
    assert "OMP-C" in format_tables(report)
    assert extras["experiment"].H.provenance == "simulated-calibration"


def test_setup_validation():
    with pytest.raises(ValueError):
        PaperSetup(placement_jitter_m=0.5)
    with pytest.raises(ValueError):
        PaperSetup(complex_model="hilbert")


@pytest.mark.slow
def test_full_paper_run_meets_acceptance():
    report, _ = run_experiment(seed=7)
    a = report["algorithms"]
    assert a["OMP-C"]["one"]["score"] == 25
    assert all(a["OMP-C"][s]["fp_rate"] == 0 for s in ("one", "two", "three"))
    misses = [m for m in report["misses"] if m["algorithm"] == "OMP-C"]
    assert misses and all(m["shadowed"] for m in misses)
    assert report["second_pose"]["resolved"] >= 0.9 * report["second_pose"]["total"]
    assert np.isfinite(report["kruskal_wallis"]["two"]["p"])
