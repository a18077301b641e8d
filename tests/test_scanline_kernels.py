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
