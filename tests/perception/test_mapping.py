"""The world map: fusion of readings, its batched form, scoring and the image encoding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from recon import RoiGrid
from sonar_env import Pose
from sonar_env.envs.v0.sonar_mapping import encode_maps
from sonar_env.perception.mapping import (
    FusionConfig,
    OccupancyMap,
    WorldGrid,
    fuse_batch,
    score_batch,
    score_map,
)

WORLD = WorldGrid(1.0, 1.0, 0.025)
ROI = RoiGrid(18, 18, 0.0125, (0.60, 0.0))


def random_readings(n: int, seed: int) -> list[tuple[Pose, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pose = Pose(rng.uniform(-0.3, 1.2), rng.uniform(-0.3, 1.2), rng.uniform(-math.pi, math.pi))
        out.append((pose, rng.random(ROI.n_cells) < rng.choice([0.0, 0.005, 0.02, 0.1])))
    return out


def footprint_by_hand(pose: Pose) -> set[int]:
    """Every world cell whose centre lies in the ROI at ``pose``, the slow way."""
    centers = WORLD.centers.reshape(-1, 2)
    rc = ROI.cell_of(pose.to_bar(centers))
    return set(np.flatnonzero(rc[:, 0] >= 0).tolist())


def test_footprint_is_every_cell_under_the_roi_at_any_heading():
    for pose, _ in random_readings(200, 0):
        cells, roi_cells, bar = OccupancyMap(WORLD, ROI).footprint(pose)
        assert set(cells.tolist()) == footprint_by_hand(pose)
        assert len(set(cells.tolist())) == len(cells)
        expected = pose.to_bar(WORLD.centers.reshape(-1, 2)[cells])
        assert np.allclose(bar, expected, rtol=0, atol=1e-12)
        rc = ROI.cell_of(bar)
        assert np.array_equal(roi_cells, rc[:, 0] * ROI.cols + rc[:, 1])


def test_fuse_marks_hits_frees_the_rest_and_keeps_shadows_unknown():
    m = OccupancyMap(WORLD, ROI)
    pose = Pose(0.1, 0.5, 0.0)
    detected = np.zeros(ROI.n_cells, dtype=bool)
    target = ROI.n_cells // 2 + ROI.cols // 2  # a cell near the ROI's centre
    detected[target] = True
    updated = m.fuse(pose, detected)
    hit = m.cells_of(pose.to_world(ROI.centers[target]))
    assert updated[0] == hit[0] and m.log_odds.reshape(-1)[hit[0]] == 1.0
    cells, _, bar = m.footprint(pose)
    shadow = m.in_shadow(bar, ROI.centers[detected])
    lo = m.log_odds.reshape(-1)
    assert shadow.any() and np.all(lo[cells[shadow & (cells != hit[0])]] == 0.0)
    assert np.all(lo[cells[~shadow & (cells != hit[0])]] == -0.5)
    assert set(updated.tolist()) == {hit[0]} | set(cells[~shadow].tolist())
    assert m.views.sum() == len(updated)


def test_log_odds_stay_clamped():
    cfg = FusionConfig()
    m = OccupancyMap(WORLD, ROI, cfg)
    pose, detected = Pose(0.1, 0.5, 0.0), np.zeros(ROI.n_cells, dtype=bool)
    detected[100] = True
    for _ in range(20):
        m.fuse(pose, detected)
    assert m.log_odds.max() == cfg.clamp and m.log_odds.min() == -cfg.clamp


def test_fuse_batch_equals_one_map_at_a_time():
    readings = random_readings(300, 1)
    n_maps = 5
    singles = [OccupancyMap(WORLD, ROI) for _ in range(n_maps)]
    rows = np.arange(len(readings)) % n_maps
    for (pose, det), r in zip(readings, rows, strict=True):
        singles[r].fuse(pose, det)
    ny, nx = WORLD.shape
    lo = np.zeros((n_maps, ny * nx))
    views = np.zeros((n_maps, ny * nx), dtype=np.int32)
    hits = np.zeros((n_maps, ny * nx), dtype=np.int32)
    # In chunks, as a vector env steps: a map may get a reading in every chunk.
    for start in range(0, len(readings), 7):
        chunk = readings[start : start + 7]
        fuse_batch(
            lo,
            views,
            hits,
            rows[start : start + 7],
            [p for p, _ in chunk],
            [ROI.centers[d] for _, d in chunk],
            WORLD,
            ROI,
            FusionConfig(),
            0.0125,
        )
    for r, single in enumerate(singles):
        assert np.array_equal(lo[r], single.log_odds.reshape(-1))
        assert np.array_equal(views[r], single.views.reshape(-1))
        assert np.array_equal(hits[r], single.hits.reshape(-1))


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"rows": np.array([0])}, "one entry per reading"),
        ({"rows": np.array([0, 2])}, "map indices in"),
        ({"rows": np.array([0.0, 1.0])}, "map indices in"),
        ({"views": np.zeros((2, 1600), dtype=np.int64)}, "views must be C-contiguous int32"),
        ({"hits": np.zeros((2, 3200), dtype=np.int32)[:, ::2]}, "hits must be C-contiguous"),
        ({"log_odds": np.zeros((2, 1599))}, "for a 40 x 40 world"),
        ({"detections": [np.zeros((1, 3)), np.zeros((0, 2))]}, "shape \\(k, 2\\)"),
    ],
)
def test_fuse_batch_rejects_what_would_write_out_of_bounds(change, match):
    # The kernel does not check bounds: every argument is checked before it runs.
    args = {
        "log_odds": np.zeros((2, 1600)),
        "views": np.zeros((2, 1600), dtype=np.int32),
        "hits": np.zeros((2, 1600), dtype=np.int32),
        "rows": np.array([0, 1]),
        "poses": [Pose(), Pose(0.1, 0.5)],
        "detections": [np.zeros((0, 2)), ROI.centers[:3]],
    }
    args.update(change)
    with pytest.raises(ValueError, match=match):
        fuse_batch(**args, world=WORLD, roi=ROI, config=FusionConfig(), obstacle_radius=0.0125)


def test_a_detection_at_the_bar_shadows_everything_behind_it_without_error():
    m = OccupancyMap(WORLD, ROI)
    m.fuse_detections(Pose(0.1, 0.5, 0.0), np.zeros((1, 2)))
    assert m.views.sum() >= 1 and np.all(m.log_odds >= 0.0)  # no cell was seen free


def test_score_equals_score_map_of_the_occupied_points():
    m = OccupancyMap(WORLD, ROI)
    for pose, det in random_readings(60, 2):
        m.fuse(pose, det)
    rng = np.random.default_rng(3)
    for n in (0, 1, 4):
        obstacles = rng.uniform(0, 1, (n, 2))
        # Some obstacles right on occupied cells, so that there is something to resolve.
        occ = m.occupied_points()
        obstacles[: min(n, 2)] = occ[: min(n, 2)] + 0.01
        got = m.score(obstacles, 0.0375)
        want = score_map(occ, obstacles, 0.0375)
        assert np.array_equal(got.resolved, want.resolved)
        assert got.false_positive_cells == want.false_positive_cells
        assert got.true_positive_cells == want.true_positive_cells
    assert m.score(np.zeros((2, 2)), 0.0375).resolved.dtype == bool


def test_encode_maps_matches_the_numpy_formula():
    rng = np.random.default_rng(4)
    lo = np.concatenate([np.zeros(500), rng.choice(np.arange(-12, 13) * 0.5, 800),
                         rng.uniform(-6, 6, 300)])  # fmt: skip
    views = rng.integers(0, 40, lo.size).astype(np.int32)
    occ = np.empty(lo.size, np.uint8)
    seen = np.empty(lo.size, np.uint8)
    encode_maps(lo, views, occ, seen)
    p = 1.0 / (1.0 + np.exp(-lo))
    assert np.array_equal(occ, np.rint(p * 255.0).astype(np.uint8))
    assert np.array_equal(seen, (np.minimum(views, 15) * 17).astype(np.uint8))


def test_score_batch_equals_each_maps_score():
    maps = [OccupancyMap(WORLD, ROI) for _ in range(4)]
    for j, (pose, det) in enumerate(random_readings(80, 5)):
        maps[j % 4].fuse(pose, det)
    rng = np.random.default_rng(6)
    counts = np.array([0, 1, 3, 2])
    obstacles = np.zeros((4, 3, 2))
    for m, (single, k) in enumerate(zip(maps, counts, strict=True)):
        occ = single.occupied_points()
        obstacles[m, :k] = rng.uniform(0, 1, (k, 2))
        obstacles[m, : min(k, len(occ))] = occ[: min(k, len(occ))] + 0.01
    log_odds = np.stack([single.log_odds.reshape(-1) for single in maps])
    resolved, fps = score_batch(log_odds, obstacles, counts, WORLD, 0.5, 0.0375)
    for m, (single, k) in enumerate(zip(maps, counts, strict=True)):
        want = single.score(obstacles[m, :k], 0.0375)
        assert np.array_equal(resolved[m, :k], want.resolved) and not resolved[m, k:].any()
        assert fps[m] == want.false_positive_cells
    with pytest.raises(ValueError, match="counts"):
        score_batch(log_odds, obstacles, np.array([0, 1, 4, 2]), WORLD, 0.5, 0.0375)
