"""Compiled (numba) 8-connected components of the in-slice occupancy grids of ``two_point``.

Step 4 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann, Hornung and
Bennewitz, Humanoids 2011, Sec. V-B): cluster each slice; clusters of at least 20 points
(paper's value) become plane segments. Ours (:mod:`~perception.planes.two_point_slicing`
says why): the clusters are the connected components of an 8-connected occupancy grid
in the slice's plane, cells of ``cluster_distance``, found by a union-find over the
occupied cells sorted by key. Components are numbered as
``scipy.sparse.csgraph.connected_components`` numbers the cells' graph. No thresholds
live here.

Compiled on first use and cached on disk (``cache=True``); single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.planes.two_point_sort_kernels import sorted_runs


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _union(parent: np.ndarray, c: int, p: int) -> None:
    """Join the sets of ``c`` and ``p``; the smaller root stays the root."""
    a, b = _find(parent, c), _find(parent, p)
    if a < b:
        parent[b] = a
    elif b < a:
        parent[a] = b


@njit(cache=True)
def grid_component_labels(keys: np.ndarray, row: int, order: np.ndarray) -> np.ndarray:
    """Connected components of occupied cells, 8-connected, labelled per point.

    Args:
        keys: (N,) flat cell key per point, ``key = (group * rows + i) * row + j`` with a
            one-cell margin so that neighbour keys never wrap.
        row: Cells per grid row (``dims[1]``).
        order: (N,) a stable argsort of ``keys``
            (:func:`~perception.planes.two_point_sort_kernels.radix_argsort`).

    Returns:
        (N,) component index per point; components are numbered in the order of their
        smallest cell key (as ``scipy.sparse.csgraph.connected_components`` numbers the
        cells' graph).
    """
    n = len(keys)
    cells, cell_of, _ = sorted_runs(keys, order)
    m = len(cells)
    parent = np.arange(m)
    # Forward neighbours: j + 1 is the next occupied cell if any; (i + 1, j - 1 .. j + 1)
    # are three consecutive keys that grow with the cell's, so one moving pointer finds
    # them in O(m).
    p = 0
    for c in range(m):
        if c + 1 < m and cells[c + 1] == cells[c] + 1:
            _union(parent, c, c + 1)
        target = cells[c] + row - 1
        while p < m and cells[p] < target:
            p += 1
        q = p
        for d in range(3):
            if q < m and cells[q] == target + d:
                _union(parent, c, q)
                q += 1
    label = np.full(m, -1, np.int64)
    nxt = 0
    for c in range(m):
        r = _find(parent, c)
        if label[r] < 0:
            label[r] = nxt
            nxt += 1
        label[c] = label[r]
    out = np.empty(n, np.int64)
    for i in range(n):
        out[i] = label[cell_of[i]]
    return out
