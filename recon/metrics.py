"""How the paper scores a map (section 3.3 of the brief): exactness, TP/FP, distance, ROC."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.stats import kruskal


def _mask(a: NDArray, name: str) -> NDArray[np.bool_]:
    m = np.asarray(a)
    if m.size == 0:
        raise ValueError(f"{name} is empty")
    return m.astype(bool)


def _same_shape(a: NDArray, b: NDArray, na: str, nb: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"{na} has shape {a.shape} but {nb} has shape {b.shape}; they must match")


def threshold_image(image: NDArray, fraction: float) -> NDArray[np.bool_]:
    """Detected cells: pixels at or above ``fraction`` of the brightest pixel.

    An all-zero image detects nothing.

    Raises:
        ValueError: If ``fraction`` is outside (0, 1] or the image is not finite.
    """
    img = np.abs(np.asarray(image, dtype=complex if np.iscomplexobj(image) else float))
    if not (0 < fraction <= 1):
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    if img.size == 0 or not np.isfinite(img).all():
        raise ValueError("image must be non-empty and finite")
    peak = img.max()
    if peak == 0:
        return np.zeros(img.shape, bool)
    return img >= fraction * peak


def exact_reconstruction(detected_mask: NDArray, true_mask: NDArray) -> bool:
    """The paper's exact score: the thresholded image equals the ground truth."""
    d, t = _mask(detected_mask, "detected_mask"), _mask(true_mask, "true_mask")
    _same_shape(d, t, "detected_mask", "true_mask")
    return bool(np.array_equal(d, t))


def true_false_positives(detected: NDArray, truth: NDArray) -> tuple[float, float]:
    """Return (TP rate over the true obstacles, FP rate over the empty cells).

    A rate with an empty denominator (no obstacles, or no empty cells) is 0.
    """
    d, t = _mask(detected, "detected"), _mask(truth, "truth")
    _same_shape(d, t, "detected", "truth")
    n_true, n_empty = int(t.sum()), int((~t).sum())
    tp = float((d & t).sum() / n_true) if n_true else 0.0
    fp = float((d & ~t).sum() / n_empty) if n_empty else 0.0
    return tp, fp


def euclidean_error(image: NDArray, true_cells: NDArray) -> float:
    """Mean pixel distance between the k brightest pixels and the k true cells.

    The two sets are paired by optimal assignment (Hungarian method, so a pixel is not
    credited to the nearest truth twice); ties in brightness are broken by cell order.

    Args:
        image: A 2-D image (rows, cols).
        true_cells: The true obstacle cells, integer (row, col) pairs of shape (k, 2), or a
            boolean mask of the image's shape.

    Returns:
        The mean Euclidean distance in pixels of the matched pairs.

    Raises:
        ValueError: On a non-2-D image, or no or too many true cells.
    """
    img = np.abs(np.asarray(image))
    if img.ndim != 2:
        raise ValueError(f"image must be 2-D (rows, cols), got shape {img.shape}")
    cells = np.asarray(true_cells)
    if cells.dtype == bool:
        _same_shape(cells, img, "true_cells", "image")
        cells = np.argwhere(cells)
    cells = cells.reshape(-1, 2).astype(float)
    k = cells.shape[0]
    if not 1 <= k <= img.size:
        raise ValueError(f"true_cells must name 1..{img.size} cells, got {k}")
    brightest = np.argsort(-img.ravel(), kind="stable")[:k]
    found = np.stack(np.unravel_index(brightest, img.shape), axis=1).astype(float)
    cost = np.linalg.norm(found[:, None, :] - cells[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def roc_curve(
    images: Sequence[NDArray], truths: Sequence[NDArray], thresholds: NDArray | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pixel-wise ROC of thresholded images pooled over scenes.

    Each image is normalised by its own maximum (thresholds are fractions of the brightest
    pixel, as in the paper); a pixel is detected when it is >= the threshold.

    Args:
        images: One image per scene.
        truths: Boolean ground-truth masks, one per scene, shaped like the images.
        thresholds: Fractions in [0, 1]; default 101 points from 0 to 1.

    Returns:
        ``(fpr, tpr, thresholds)``, each of the thresholds' length.

    Raises:
        ValueError: On mismatched inputs or no positive or no negative pixel overall.
    """
    if len(images) != len(truths) or len(images) == 0:
        raise ValueError(
            f"images and truths must be equally long and non-empty ({len(images)} vs {len(truths)})"
        )
    th = np.linspace(0.0, 1.0, 101) if thresholds is None else np.asarray(thresholds, float).ravel()
    if th.size == 0 or not np.all(np.isfinite(th)):
        raise ValueError("thresholds must be a non-empty finite array")
    scores, labels = [], []
    for i, (img, tru) in enumerate(zip(images, truths, strict=True)):
        a = np.abs(np.asarray(img, dtype=complex if np.iscomplexobj(img) else float))
        t = np.asarray(tru, bool)
        _same_shape(a, t, f"images[{i}]", f"truths[{i}]")
        peak = a.max()
        scores.append((a / peak if peak > 0 else a).ravel())
        labels.append(t.ravel())
    s, lab = np.concatenate(scores), np.concatenate(labels)
    n_pos, n_neg = int(lab.sum()), int((~lab).sum())
    if n_pos == 0 or n_neg == 0:
        raise ValueError("the truths need at least one obstacle cell and one empty cell overall")
    detected = s[None, :] >= th[:, None]
    tpr = (detected & lab).sum(axis=1) / n_pos
    fpr = (detected & ~lab).sum(axis=1) / n_neg
    return fpr.astype(float), tpr.astype(float), th


def roc_threshold(
    images: Sequence[NDArray], truths: Sequence[NDArray], thresholds: NDArray | None = None
) -> float:
    """The threshold maximising Youden's J = TPR - FPR (ties: the highest threshold).

    The highest of tied thresholds is taken because it detects the fewest false cells.
    """
    fpr, tpr, th = roc_curve(images, truths, thresholds)
    j = tpr - fpr
    best = np.flatnonzero(j == j.max())
    return float(th[best[np.argmax(th[best])]])


def kruskal_wallis(groups: Mapping[str, NDArray]) -> tuple[float, float]:
    """Kruskal-Wallis H test across algorithms (e.g. Euclidean errors per algorithm).

    Returns:
        ``(H statistic, p-value)``.

    Raises:
        ValueError: With fewer than two groups or an empty group.
    """
    if len(groups) < 2:
        raise ValueError(f"kruskal_wallis needs at least two groups, got {len(groups)}")
    arrays = []
    for name, values in groups.items():
        v = np.asarray(values, float).ravel()
        if v.size == 0:
            raise ValueError(f"group {name!r} is empty")
        arrays.append(v)
    res = kruskal(*arrays)
    return float(res.statistic), float(res.pvalue)
