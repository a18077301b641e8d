"""The stair outline's convex hull (perception.stairs_outline.convex_hull_xy) against Qhull."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from perception.stairs_outline import convex_hull_xy


def test_convex_hull_xy_has_qhulls_vertices_counter_clockwise():
    """Same vertex set as scipy's ConvexHull (exact), counter-clockwise, on outlines the
    size of merged treads' (3-400 points, some repeated)."""
    rng = np.random.default_rng(7)
    for t in range(300):
        n = int(rng.integers(3, 400))
        pts = rng.random((n, 2)) * rng.uniform(0.01, 5.0)
        if t % 2:
            pts = np.round(pts, 2)  # repeated points and collinear runs
        if np.linalg.matrix_rank(pts - pts[0]) < 2:
            continue  # Qhull refuses flat input
        hull = convex_hull_xy(pts)
        want = pts[ConvexHull(pts).vertices]
        assert {tuple(v) for v in hull.tolist()} == {tuple(v) for v in want.tolist()}, t
        e = np.roll(hull, -1, 0) - hull
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        assert (cross > 0).all(), t  # strictly convex, counter-clockwise


def test_convex_hull_xy_small_inputs_as_given():
    pts = np.array([[0.0, 0.0], [1.0, 0.5]])
    np.testing.assert_array_equal(convex_hull_xy(pts), pts)
