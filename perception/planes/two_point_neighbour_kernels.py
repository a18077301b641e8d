"""Compiled (numba) neighbour search of the difference vectors V of ``two_point``.

Step 1 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann, Hornung and
Bennewitz, Humanoids 2011, Sec. V-B): the second point of each difference vector is drawn
among the neighbours of the first that lie 2-7 cm away (paper's values), here among the
``neighbour_k`` nearest voxel centroids closer than ``neighbour_max``
(:mod:`~perception.planes.two_point_sampling`). These kernels replace the KD-tree
(``scipy.spatial.cKDTree``, build and ``query(k, distance_upper_bound)``) by a uniform
grid of cells ``neighbour_max`` wide: every neighbour closer than ``neighbour_max`` lies in
the query's cell or one of its 26 neighbours, which are nine runs of consecutive keys
(the three cells along the last axis) in the centroids sorted by cell key. Same answer as
the KD-tree (the k nearest, ascending distance, ``inf`` and index ``len(centres)`` where
fewer were in range), found in under half the CPU time (about 9 ms instead of 21 ms
for |V| = 10000 on a 15000-point subset of a bench frame).

:func:`finite_centred` prepares the points all steps work on (finite rows, centred).

No thresholds live here; callers pass theirs (values on
:class:`~perception.planes.two_point_config.TwoPointConfig`). Compiled on first use and
cached on disk (``cache=True``); single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.planes.two_point_sort_kernels import radix_argsort, sorted_runs


@njit(cache=True)
def grid_centroids(points: np.ndarray, size: float) -> np.ndarray:
    """Centroids of the occupied cells of a voxel grid, ordered by voxel key.

    The loop form of ``two_point_sampling.voxel_centroids`` (``np.unique`` and weighted
    ``np.bincount``): the sums run in point order, so the centroids equal it bit for bit.

    Args:
        points: (N, 3) finite points [m], N >= 1.
        size: Voxel edge length [m].

    Returns:
        (M, 3) centroids [m].
    """
    n = len(points)
    ijk = np.empty((n, 3), np.int64)
    for i in range(n):
        for a in range(3):
            ijk[i, a] = np.int64(np.floor(points[i, a] / size))
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for a in range(3):
        lo[a], hi[a] = ijk[0, a], ijk[0, a]
        for i in range(1, n):
            lo[a] = min(lo[a], ijk[i, a])
            hi[a] = max(hi[a], ijk[i, a])
    d1, d2 = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    flat = np.empty(n, np.int64)
    for i in range(n):
        flat[i] = ((ijk[i, 0] - lo[0]) * d1 + ijk[i, 1] - lo[1]) * d2 + ijk[i, 2] - lo[2]
    cells, cell, _ = sorted_runs(flat, radix_argsort(flat))
    m = len(cells)
    sums = np.zeros((m, 3))
    counts = np.zeros(m)
    for i in range(n):
        c = cell[i]
        counts[c] += 1.0
        for a in range(3):
            sums[c, a] += points[i, a]
    for c in range(m):
        for a in range(3):
            sums[c, a] /= counts[c]
    return sums


@njit(cache=True)
def nearest_in_cells(query, qkeys, qorder, centres, ckeys, corder, steps, lower, k, radius):
    """The ``k`` nearest ``centres`` of each query point closer than ``radius``.

    As ``cKDTree(centres).query(query, k=k, distance_upper_bound=radius)``: distances
    ascending (ties: lower index first), ``inf`` and index ``len(centres)`` in the columns
    beyond the neighbours found. Candidates are the centres in the query's cell of a grid
    of ``radius`` and its 26 neighbours: nine runs of three consecutive keys.

    Args:
        query: (Q, 3) points [m]; qkeys: (Q,) their flat cell keys (a one-cell margin, so
            that neighbour keys never wrap); qorder: (Q,) an argsort of ``qkeys``.
        centres: (M, 3) points searched [m], M >= 1; ckeys: (M,) their cell keys (same
            grid); corder: (M,) an argsort of ``ckeys``.
        steps: (9,) key offsets of the cells (i + di, j + dj, l), di, dj in {-1, 0, 1}
            (di outer).
        lower: (3,) lower corner of the grid [m] (cell (1, 1, 1) starts there).
        k: Neighbours per query point.
        radius: Upper bound on the distance (exclusive) [m], the grid's cell size.

    Returns:
        (dist (Q, k) [m], index (Q, k) into ``centres``).
    """
    nq, nc = len(query), len(centres)
    sorted_keys = ckeys[corder]
    sorted_centres = np.empty((nc, 3))
    for t in range(nc):
        for a in range(3):
            sorted_centres[t, a] = centres[corder[t], a]
    # Queries in key order: the start of each of the nine runs only moves forward.
    ptr = np.zeros(9, np.int64)
    r2 = radius * radius
    dist = np.full((nq, k), np.inf)
    index = np.full((nq, k), nc, np.int64)
    best_d = np.empty(k)
    best_i = np.empty(k, np.int64)
    for s in range(nq):
        q = qorder[s]
        x, y, z = query[q, 0], query[q, 1], query[q, 2]
        # Squared distance from the query to the slabs of its neighbour cells per axis.
        fx = (x - lower[0]) / radius
        fy = (y - lower[1]) / radius
        gx = (fx - np.floor(fx)) * radius
        gy = (fy - np.floor(fy)) * radius
        found = 0
        for r in range(9):
            base = qkeys[q] + steps[r]
            t = ptr[r]
            while t < nc and sorted_keys[t] < base - 1:
                t += 1
            ptr[r] = t
            di, dj = r // 3 - 1, r % 3 - 1
            ex = gx if di < 0 else (radius - gx if di > 0 else 0.0)
            ey = gy if dj < 0 else (radius - gy if dj > 0 else 0.0)
            if ex * ex + ey * ey >= r2:
                continue  # the whole column of cells is out of range
            while t < nc and sorted_keys[t] <= base + 1:
                dx = sorted_centres[t, 0] - x
                dy = sorted_centres[t, 1] - y
                dz = sorted_centres[t, 2] - z
                d = dx * dx + dy * dy + dz * dz
                c = corder[t]
                t += 1
                if d >= r2 or (found == k and d >= best_d[k - 1]):
                    continue
                # Insert into the sorted best list (ties: lower index first).
                p = min(found, k - 1)
                while p > 0 and (best_d[p - 1] > d or (best_d[p - 1] == d and best_i[p - 1] > c)):
                    best_d[p] = best_d[p - 1]
                    best_i[p] = best_i[p - 1]
                    p -= 1
                best_d[p] = d
                best_i[p] = c
                found = min(found + 1, k)
        for p in range(found):
            dist[q, p] = np.sqrt(best_d[p])
            index[q, p] = best_i[p]
    return dist, index


@njit(cache=True)
def band_vectors(points, first, centres, dist, index, score, min_dist):
    """Difference vectors to the best-scored neighbour at least ``min_dist`` away.

    Per first point, among its neighbours (:func:`nearest_in_cells`) with a finite
    distance >= ``min_dist``, the one of highest ``score`` (the first on ties); first
    points without such a neighbour give no vector.

    Args:
        points: (N, 3) points [m]; first: (Q,) index of each query's first point.
        centres: (M, 3) [m]; dist, index: (Q, k) of :func:`nearest_in_cells`.
        score: (Q, k) random scores in [0, 1).
        min_dist: Smallest distance of the second point [m].

    Returns:
        (vectors (V, 3) ``centre - point`` [m], first (V,) their first points).
    """
    nq, k = dist.shape
    pick = np.full(nq, -1, np.int64)
    m = 0
    for q in range(nq):
        best = -1.0
        for c in range(k):
            d = dist[q, c]
            if np.isfinite(d) and d >= min_dist and score[q, c] > best:
                best = score[q, c]
                pick[q] = index[q, c]
        if pick[q] >= 0:
            m += 1
    vectors = np.empty((m, 3))
    kept = np.empty(m, np.int64)
    t = 0
    for q in range(nq):
        if pick[q] >= 0:
            i = first[q]
            for a in range(3):
                vectors[t, a] = centres[pick[q], a] - points[i, a]
            kept[t] = i
            t += 1
    return vectors, kept


@njit(cache=True)
def finite_centred(points: np.ndarray):
    """Indices of the finite rows and those rows minus their mean.

    As ``valid = np.flatnonzero(np.isfinite(points).all(axis=1))``, ``p = points[valid]``,
    ``p - p.mean(axis=0)`` (the mean summed row after row, as numpy reduces the first
    axis of an (N, 3) array: the same bits) in one pass instead of five.

    Args:
        points: (N, 3) points [m], NaN rows for no return.

    Returns:
        (valid (M,) int64, centred (M, 3) [m]).
    """
    n = len(points)
    valid = np.empty(n, np.int64)
    m = 0
    s0, s1, s2 = 0.0, 0.0, 0.0
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
            valid[m] = i
            m += 1
            s0 += x
            s1 += y
            s2 += z
    valid = valid[:m]
    centred = np.empty((m, 3))
    if m == 0:
        return valid, centred
    m0, m1, m2 = s0 / m, s1 / m, s2 / m
    for t in range(m):
        i = valid[t]
        centred[t, 0] = points[i, 0] - m0
        centred[t, 1] = points[i, 1] - m1
        centred[t, 2] = points[i, 2] - m2
    return valid, centred
