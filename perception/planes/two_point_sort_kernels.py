"""Compiled (numba) sorting of integer cell keys for the ``two_point`` grids.

Every grid of improved two-point random sampling (Oßwald, Gutmann, Hornung and Bennewitz,
Humanoids 2011, Sec. V-B, as :mod:`~perception.planes.two_point` implements it: the
voxel centroids of the 2-7 cm neighbour band, the in-slice occupancy grids of the
clusters, the local-orientation blocks, the merge and reassignment voxels) sorts its
points by a flat cell key with :func:`radix_argsort` and then walks the sorted order once
to number the distinct keys (:func:`sorted_runs`). No thresholds live here.

Compiled on first use and cached on disk (``cache=True``); single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def radix_argsort(keys: np.ndarray) -> np.ndarray:
    """Stable argsort of non-negative int64 keys (LSD radix sort, 11-bit digits)."""
    n = len(keys)
    order = np.arange(n)
    if n == 0:
        return order
    top = keys.max()
    tmp = np.empty(n, np.int64)
    count = np.empty(2049, np.int64)
    shift = 0
    while shift == 0 or (top >> shift) > 0:
        count[:] = 0
        for t in range(n):
            count[((keys[order[t]] >> shift) & 2047) + 1] += 1
        for q in range(2048):
            count[q + 1] += count[q]
        for t in range(n):
            d = (keys[order[t]] >> shift) & 2047
            tmp[count[d]] = order[t]
            count[d] += 1
        order, tmp = tmp, order
        shift += 11
    return order


@njit(cache=True)
def sorted_runs(keys: np.ndarray, order: np.ndarray):
    """The distinct keys of a sorted order, each point's run and where each run starts.

    Args:
        keys: (N,) int64 keys.
        order: (N,) an argsort of ``keys`` (equal keys adjacent), e.g. :func:`radix_argsort`.

    Returns:
        (cells (M,) the distinct keys ascending, run (N,) index into ``cells`` of each
        point's key, starts (M + 1,) positions in ``order`` where each run begins, with
        ``starts[M] = N``).
    """
    n = len(keys)
    cells = np.empty(n, np.int64)
    run = np.empty(n, np.int64)
    starts = np.empty(n + 1, np.int64)
    m = 0
    for t in range(n):
        k = keys[order[t]]
        if m == 0 or cells[m - 1] != k:
            cells[m] = k
            starts[m] = t
            m += 1
        run[order[t]] = m - 1
    starts[m] = n
    return cells[:m], run, starts[: m + 1]
