"""The stair outline's Qhull hull without ConvexHull's extra arrays (perception.stairs_outline)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from perception.stairs_outline import _KERNEL_HULL_MAX, _qhull_vertices, convex_hull_xy


def _clouds(rng: np.random.Generator, count: int):
    for t in range(count):
        n = int(rng.integers(_KERNEL_HULL_MAX + 1, 400))
        pts = rng.random((n, 2)) * rng.uniform(0.01, 5.0)
        if t % 3 == 0:  # repeated and collinear points
            pts = np.round(pts, 2)
        elif t % 3 == 1:  # nearly collinear, a few off the line
            pts[:, 1] = 0.3 * pts[:, 0] + 1e-13 * rng.random(n)
            pts[rng.random(n) < 0.1, 1] += rng.random() * 0.5
        yield pts


def test_qhull_vertices_are_convexhulls():
    """The same vertices in the same order as scipy's ConvexHull (exact equality)."""
    rng = np.random.default_rng(7)
    for pts in _clouds(rng, 300):
        np.testing.assert_array_equal(_qhull_vertices(pts), ConvexHull(pts).vertices)


def test_convex_hull_xy_large_is_qhulls():
    """Above the kernel's size the outline is Qhull's hull, bit for bit (atol 0)."""
    rng = np.random.default_rng(8)
    for pts in _clouds(rng, 60):
        np.testing.assert_array_equal(convex_hull_xy(pts), pts[ConvexHull(pts).vertices])
