"""Scan-line kernels rewritten for speed give what the plain versions give (exact)."""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_regions import _first_at_or_after


def test_first_at_or_after_is_searchsorted_left():
    """Strictly ascending columns with gaps: the walk down from ``lo + (c - col[lo])`` finds
    numpy's left insertion index, clipped to the range (exact integers, no tolerance)."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(1, 60))
        col = np.cumsum(rng.integers(1, 4, n)).astype(np.int32)  # steps of 1..3 px
        lo = int(rng.integers(0, n))
        hi = int(rng.integers(lo + 1, n + 1))
        for c in range(int(col[lo]) - 2, int(col[hi - 1]) + 3):
            expected = lo + int(np.searchsorted(col[lo:hi], c, side="left"))
            assert _first_at_or_after(col, lo, hi, c) == expected, (lo, hi, c)


def test_hulls_share_scratch_and_match_single_hulls():
    """hulls_xyz (one scratch for all planes, written in place) gives bit for bit the
    polygons of hull_xyz called per plane with its own scratch (exact: no tolerance)."""
    from perception.planes.scanline_hull import hull_xyz, hulls_xyz

    rng = np.random.default_rng(1)
    sizes = [3, 40, 7, 900, 1, 2, 250]
    normals = rng.standard_normal((len(sizes), 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = rng.uniform(-1.0, 1.0, len(sizes))
    pts = [rng.uniform(-2.0, 2.0, (n, 3)) for n in sizes]
    X, Y, Z = (np.ascontiguousarray(np.concatenate([p[:, a] for p in pts])) for a in range(3))
    bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    polygons, vb = hulls_xyz(X, Y, Z, bounds, normals, offsets)
    for k, n in enumerate(sizes):
        b0, b1 = bounds[k], bounds[k + 1]
        single = hull_xyz(
            X[b0:b1], Y[b0:b1], Z[b0:b1], normals[k], offsets[k],
            np.empty(n, np.bool_), np.empty(n), np.empty(n),
        )  # fmt: skip
        np.testing.assert_array_equal(polygons[vb[k] : vb[k + 1]], single, err_msg=f"plane {k}")
