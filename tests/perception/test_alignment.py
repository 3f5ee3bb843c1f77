import math

import numpy as np

from sonar_env.perception.alignment import _coarse


def _coarse_by_definition(px, py, ph, det, pts, wxy, wh, sigma, sigma_xy, sigma_h):
    """The coarse search as first written: the best of one kernel value per earlier point."""
    nt, sh = 2, math.radians(0.5)
    sxy, nh = wxy / nt, round(wh / sh)
    inv = 1.0 / (2.0 * sigma * sigma)
    best, out = -1e300, (px, py, ph)
    for ih in range(-nh, nh + 1):
        dh = ih * sh
        c, s = math.cos(ph + dh), math.sin(ph + dh)
        for ix in range(-nt, nt + 1):
            for iy in range(-nt, nt + 1):
                dx, dy = ix * sxy, iy * sxy
                score = 0.0
                for k in range(det.shape[0]):
                    wx = px + dx + c * det[k, 0] - s * det[k, 1]
                    wy = py + dy + s * det[k, 0] + c * det[k, 1]
                    m = 0.0
                    for j in range(pts.shape[0]):
                        m = max(m, math.exp(-((pts[j, 0] - wx) ** 2 + (pts[j, 1] - wy) ** 2) * inv))
                    score += m
                score -= 0.5 * (
                    (dx * dx + dy * dy) / (sigma_xy * sigma_xy) + dh * dh / (sigma_h * sigma_h)
                )
                if score > best:
                    best, out = score, (px + dx, py + dy, ph + dh)
    return out


def test_the_coarse_search_equals_its_definition_bit_for_bit():
    rng = np.random.default_rng(3)
    for _ in range(12):
        det = rng.uniform(0.3, 0.9, (int(rng.integers(1, 4)), 2))
        # Some points near the detections' world positions, some far (kernel value ~0).
        pts = np.concatenate([det + rng.normal(0, 0.01, det.shape), rng.uniform(-1, 2, (5, 2))])
        args = (
            *rng.uniform(-0.05, 0.05, 2),
            float(rng.uniform(-0.2, 0.2)),
            det,
            pts,
            0.03,
            math.radians(4.0),
            0.02,
            0.02,
            math.radians(5.0),
        )
        assert _coarse(*args) == _coarse_by_definition(*args)
