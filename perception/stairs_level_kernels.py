"""Compiled loops of the stair reconstruction's level grouping and chain of steps.

Helpers of :mod:`perception.stairs_levels` (Oßwald et al. 2011, Sec. VI-B, stage 2 and
the selection of stage 5: gaps between merged levels, the longest chain of levels); the
outline batches are in :mod:`perception.stairs_kernels`, the riser and edge passes in
:mod:`perception.stairs_edge_kernels`. As there: single numba calls instead of tens of
numpy calls (or Python loops) on tens of levels, with the same operations, comparisons
and reduction order as the code they replace (quoted in each docstring), so the results
are bit-identical. No thresholds of their own.

All functions are ``numba.njit(cache=True, error_model="numpy")``.

Conventions: levels bottom to top; gaps in xy [m].
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError as e:  # pragma: no cover - numba is a declared dependency
    raise ImportError(
        "the stair reconstruction needs numba (pip install 'numba>=0.60'); it compiles "
        "the level and chain loops"
    ) from e


@njit(cache=True, error_model="numpy")
def block_minima(G, perm, starts):
    """Gaps between merged levels: the smallest gap between their planes.

    ``numpy.minimum.reduceat(numpy.minimum.reduceat(G[perm][:, perm], starts, axis=0),
    starts, axis=1)`` of :func:`perception.stairs_levels.group_levels` before this kernel,
    in the same order (rows within a block first, then columns; NaN propagating).

    Args:
        G: Gaps between planes (P, P) [m].
        perm: The planes level by level (P,); level ``a`` spans ``starts[a]`` to the next.
        starts: First position of each level in ``perm`` (C,).

    Returns:
        (C, C) gaps between levels [m].
    """
    n, C = perm.shape[0], starts.shape[0]
    R = np.empty((C, n))
    for a in range(C):
        lo, hi = starts[a], (starts[a + 1] if a + 1 < C else n)
        for j in range(n):
            g = G[perm[lo], perm[j]]
            for i in range(lo + 1, hi):
                x = G[perm[i], perm[j]]
                if not (g <= x or g != g):
                    g = x
            R[a, j] = g
    out = np.empty((C, C))
    for a in range(C):
        for b in range(C):
            lo, hi = starts[b], (starts[b + 1] if b + 1 < C else n)
            g = R[a, lo]
            for j in range(lo + 1, hi):
                x = R[a, j]
                if not (g <= x or g != g):
                    g = x
            out[a, b] = g
    return out


@njit(cache=True, error_model="numpy")
def chain_path(z, w, gaps, cand, min_rise, max_rise, min_gap, max_gap):
    """Longest chain of levels with rises and gaps in range, most inlier points on ties.

    The dynamic programme of :func:`perception.stairs_levels.chain_levels` before this
    kernel, in the same order: for ``j`` ascending and ``i < j`` ascending, level ``j``
    extends the best chain ending at ``i`` when ``min_rise <= z[j] - z[i] <= max_rise``, the
    score ``(length + 1, weight + w[j])`` beats its own (lexicographic, strictly) and
    ``min_gap <= gaps[cand[i], cand[j]] <= max_gap``; the chain ends at the first level of
    the best score.

    Args:
        z: Heights of the candidate levels (n,) [m], ascending.
        w: Their inlier counts (n,).
        gaps: Gaps between all levels (L, L) [m]; ``cand`` (n,) indexes it.
        min_rise, max_rise, min_gap, max_gap: Bounds [m].

    Returns:
        Positions in ``cand`` of the chain, bottom to top.
    """
    n = z.shape[0]
    count = np.ones(n, dtype=np.int64)
    weight = w.copy()
    prev = np.full(n, -1, dtype=np.intp)
    for j in range(n):
        for i in range(j):
            dz = z[j] - z[i]
            if not (min_rise <= dz <= max_rise):
                continue
            c, s = count[i] + 1, weight[i] + w[j]
            if c > count[j] or (c == count[j] and s > weight[j]):
                g = gaps[cand[i], cand[j]]
                if min_gap <= g <= max_gap:
                    count[j], weight[j], prev[j] = c, s, i
    end = 0
    for j in range(1, n):
        if count[j] > count[end] or (count[j] == count[end] and weight[j] > weight[end]):
            end = j
    m = 0
    j = end
    while j >= 0:
        m += 1
        j = prev[j]
    out = np.empty(m, dtype=np.intp)
    j = end
    for t in range(m - 1, -1, -1):
        out[t] = j
        j = prev[j]
    return out


__all__ = ["block_minima", "chain_path"]
