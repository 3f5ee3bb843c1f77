"""The paper's scores on hand-made cases."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

import recon
from recon import bench


def test_threshold_and_exact_reconstruction():
    img = np.array([[0.1, 1.0], [0.6, 0.2]])
    np.testing.assert_array_equal(recon.threshold_image(img, 0.5), [[False, True], [True, False]])
    np.testing.assert_array_equal(
        recon.threshold_image(np.zeros((2, 2)), 0.5), np.zeros((2, 2), bool)
    )
    truth = np.array([[0, 1], [1, 0]], bool)
    assert recon.exact_reconstruction(recon.threshold_image(img, 0.5), truth)
    assert not recon.exact_reconstruction(recon.threshold_image(img, 0.7), truth)
    with pytest.raises(ValueError, match="fraction"):
        recon.threshold_image(img, 0.0)
    with pytest.raises(ValueError, match="shape"):
        recon.exact_reconstruction(truth, truth.ravel())


def test_true_false_positives():
    truth = np.zeros((5, 5), bool)
    truth[2, 2] = truth[0, 2] = True
    det = np.zeros((5, 5), bool)
    det[2, 2] = det[4, 4] = det[4, 3] = True
    tp, fp = recon.true_false_positives(det, truth)
    assert tp == pytest.approx(0.5)
    assert fp == pytest.approx(2 / 23)
    assert recon.true_false_positives(np.zeros((2, 2)), np.zeros((2, 2))) == (0.0, 0.0)


def test_euclidean_error_uses_optimal_assignment():
    # Brightest pixels at x=2 (brightest) and x=4; truths at x=3 and x=0. Nearest-first
    # pairs 2->3 (1) and 4->0 (4), mean 2.5; the optimal assignment 2->0 (2), 4->3 (1)
    # gives mean 1.5.
    img = np.zeros((3, 6))
    img[1, 2], img[1, 4] = 1.0, 0.8
    img[0, 5] = 0.1  # dimmer than the k = 2 brightest: ignored
    truth = np.array([[1, 3], [1, 0]])
    assert recon.euclidean_error(img, truth) == pytest.approx(1.5)
    mask = np.zeros((3, 6), bool)
    mask[1, 3] = mask[1, 0] = True
    assert recon.euclidean_error(img, mask) == pytest.approx(1.5)
    # Diagonal distances are Euclidean, in pixels.
    assert recon.euclidean_error(img, np.array([[0, 1]])) == pytest.approx(np.sqrt(2))
    assert recon.euclidean_error(img, np.array([[1, 2]])) == 0.0
    with pytest.raises(ValueError, match="true_cells"):
        recon.euclidean_error(img, np.zeros((0, 2), int))
    with pytest.raises(ValueError, match="2-D"):
        recon.euclidean_error(img.ravel(), truth)


def test_roc_curve_and_threshold():
    truth = np.zeros((3, 3), bool)
    truth[1, 1] = True
    img_a = np.full((3, 3), 0.2)
    img_a[1, 1] = 1.0
    img_b = np.full((3, 3), 0.1)
    img_b[1, 1] = 0.5
    img_b[0, 0] = 1.0  # a false peak brighter than the truth
    fpr, tpr, _ = recon.roc_curve([img_a, img_b], [truth, truth], np.array([0.0, 0.3, 0.6, 1.0]))
    np.testing.assert_allclose(tpr, [1.0, 1.0, 0.5, 0.5])
    np.testing.assert_allclose(fpr, [1.0, 1 / 16, 1 / 16, 1 / 16])
    assert (
        recon.roc_threshold([img_a, img_b], [truth, truth], np.array([0.0, 0.3, 0.6, 1.0])) == 0.3
    )
    f2, t2, th2 = recon.roc_curve([img_a], [truth])
    assert th2.size == 101 and np.all(np.diff(t2) <= 0) and np.all(np.diff(f2) <= 0)
    with pytest.raises(ValueError, match="obstacle cell"):
        recon.roc_curve([img_a], [np.zeros((3, 3), bool)])


def test_kruskal_wallis():
    rng = np.random.default_rng(0)
    h, p = recon.kruskal_wallis({"a": rng.normal(0, 1, 40), "b": rng.normal(3, 1, 40)})
    assert h > 0 and p < 1e-6
    h, p = recon.kruskal_wallis({"a": rng.normal(0, 1, 40), "b": rng.normal(0, 1, 40)})
    assert p > 0.001
    with pytest.raises(ValueError, match="two groups"):
        recon.kruskal_wallis({"a": [1.0, 2.0]})


def test_bench_cli_writes_json(tmp_path):
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    out = tmp_path / "recon.json"
    args = parser.parse_args(["--json", str(out), "--repeats", "1", "--min-time", "0.01"])
    assert bench.run(args) == 0
    report = json.loads(out.read_text())
    for suffix in ("", "_large"):
        for key in ("omp_c_single_per_s", "omp_c_batched_per_s", "textbook_omp_c_single_per_s"):
            assert report[key + suffix] > 0
        assert report["baseband_support_agreement" + suffix] >= 0.9
        assert report["batched_vs_single_max_abs_diff" + suffix] < 1e-8
    assert report["n_cells"] == 25 and report["n_cells_large"] == 400
    assert "descriptions" in report and report["B"] == 256
