"""Compiled loops of the stair reconstruction's outline batches (edges, gaps, extents).

Helpers of :mod:`perception.stairs_outline` (Oßwald et al. 2011, Sec. VI-B, stages 2 and
4: the convex outlines of the tread planes and how far apart they are). A reconstruction
handles tens of outlines of tens of vertices: numpy's per-call overhead (3-5 us a call,
tens of calls per batch) cost more than the arithmetic, so the batches are single numba
calls here. They do the same floating-point operations, in the same order, as the numpy
expressions they replace (quoted in each docstring), without fast-math, so the results
are bit-identical: no FMA contraction, no reassociation; ``math.hypot`` compiles to the C
library's ``hypot``, as ``numpy.hypot`` does. No thresholds of their own.

All functions are ``numba.njit(cache=True, error_model="numpy")``.

Conventions: vertices of all outlines concatenated, ``(n, 2)`` in xy [m]; outline ``k``
spans ``start[k] : start[k] + count[k]``.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit
except ImportError as e:  # pragma: no cover - numba is a declared dependency
    raise ImportError(
        "the stair reconstruction needs numba (pip install 'numba>=0.60'); it compiles "
        "the outline batches"
    ) from e


@njit(cache=True, error_model="numpy")
def monotone_chain(P):
    """Indices of the counter-clockwise convex hull of points (n, 2), Andrew's monotone chain.

    As the plain-Python chain it replaces: points sorted by x then y (equal points in
    input order, as ``numpy.lexsort``), a vertex kept when the turn to the next point is
    ``> 1e-15`` (collinear points dropped), the lower chain then the upper one, each
    without its last point.
    """
    n = P.shape[0]
    order = np.arange(n)
    for i in range(1, n):  # stable insertion sort by (x, y)
        cur = order[i]
        x, y = P[cur, 0], P[cur, 1]
        j = i - 1
        while j >= 0 and (P[order[j], 0] > x or (P[order[j], 0] == x and P[order[j], 1] > y)):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = cur
    out = np.empty(2 * n, dtype=np.intp)
    m = 0
    for half in range(2):
        base = m
        for t in range(n):
            i = order[t] if half == 0 else order[n - 1 - t]
            px, py = P[i, 0], P[i, 1]
            while m - base >= 2:
                o, a = out[m - 2], out[m - 1]
                ox, oy, ax, ay = P[o, 0], P[o, 1], P[a, 0], P[a, 1]
                if (ax - ox) * (py - oy) - (ay - oy) * (px - ox) > 1e-15:
                    break
                m -= 1
            out[m] = i
            m += 1
        m -= 1  # each chain without its last point (the other chain's first)
    return out[:m]


@njit(cache=True, error_model="numpy")
def outline_edges(V, start, count):
    """Orientation, edges, lengths, dents and outward normals of all outlines at once.

    Per outline: ``flip[k]``, its signed area is negative (clockwise: its vertices are taken
    in reverse order below); then for vertex ``i`` (in that order) and the next one
    ``W[i]``: ``E = W - V``, ``length = hypot(E)``, ``N = (E_y / length, -E_x / length)``,
    and ``dented[k]`` when some vertex is reflex,
    ``E[i] x E[i+1] < -1e-12 * length[i] * length[i+1]`` (the numpy batch of
    :func:`perception.stairs_outline.prepare_outlines` before this kernel).

    The signed area is summed left to right (numpy's ``add.reduceat`` may sum pairwise):
    only its sign is used, which differs only for outlines of (numerically) zero area.

    Args:
        V: Vertices (n, 2) [m], outlines concatenated.
        start, count: First vertex and number of vertices of each outline.

    Returns:
        ``(flip (L,), E (n, 2), length (n,), N (n, 2), dented (L,))``, E, length and N in
        the oriented order.
    """
    n, L = V.shape[0], start.shape[0]
    flip = np.zeros(L, dtype=np.bool_)
    dented = np.zeros(L, dtype=np.bool_)
    E = np.empty((n, 2))
    length = np.empty(n)
    N = np.empty((n, 2))
    for k in range(L):
        lo, c = start[k], count[k]
        area = 0.0
        for i in range(c):
            j = lo + (i + 1) % c
            area += V[lo + i, 0] * V[j, 1] - V[j, 0] * V[lo + i, 1]
        flip[k] = area < 0
        for i in range(c):
            # Vertex i of the oriented outline and the one after it, in V.
            if flip[k]:
                a, b = lo + c - 1 - i, (lo + c - 2 - i if i < c - 1 else lo + c - 1)
            else:
                a, b = lo + i, (lo + i + 1 if i < c - 1 else lo)
            ex, ey = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1]
            h = math.hypot(ex, ey)
            E[lo + i, 0], E[lo + i, 1], length[lo + i] = ex, ey, h
            N[lo + i, 0], N[lo + i, 1] = ey / h, -ex / h
        for i in range(c):
            p, q = lo + i, lo + (i + 1) % c
            if E[p, 0] * E[q, 1] - E[p, 1] * E[q, 0] < -1e-12 * length[p] * length[q]:
                dented[k] = True
    return flip, E, length, N, dented


@njit(cache=True, error_model="numpy")
def support_gaps(V, N, ang, phi, start, count):
    """Separations of every outline from every other's edges, and widths across own edges.

    The sorted support-vertex search of :func:`perception.stairs_outline.gaps_and_extents`
    (see there) with the same keys (``8 b + ang``, queries ``8 b + phi``: blocks of
    outlines, ascending angles), the same tie order (equal keys by vertex index, as
    numpy's stable sort), the same separation ``N_e . V_far - N_e . V_e`` and the same
    reductions (in edge order, NaN propagating, as ``numpy.maximum.reduceat``). Instead of
    numpy's global ``searchsorted``, each outline's sorted keys are walked once by the
    queries in ascending order (``8 b + phi`` rises with ``phi``): one pass per outline.

    Args:
        V: Vertices (n, 2) [m] of counter-clockwise convex outlines, concatenated.
        N: Unit outward normal (n, 2) of edge ``i`` (from vertex ``i``).
        ang: Angle of each normal in [0, 2 pi) [rad].
        phi: Angle of each reversed normal, ``(ang + pi) % 2 pi`` [rad].
        start, count: First vertex and number of vertices of each outline.

    Returns:
        ``(G (L, L), own (n,))``: ``G[a, b]``, the largest separation of outline ``b``
        beyond the edges of ``a`` [m]; ``own[i]``, the width of edge ``i``'s outline
        across that edge [m].
    """
    n, L = V.shape[0], start.shape[0]
    sup = np.empty(n)
    key = np.empty(n)
    for k in range(L):
        for i in range(start[k], start[k] + count[k]):
            sup[i] = N[i, 0] * V[i, 0] + N[i, 1] * V[i, 1]
            key[i] = k * 8.0 + ang[i]
    # Each outline's edges by ascending key, equal keys by index (insertion sort: stable),
    # with the vertex after each edge (the support vertex of the directions up to the next).
    srt = np.arange(n)
    for k in range(L):
        lo, c = start[k], count[k]
        for i in range(lo + 1, lo + c):
            cur = srt[i]
            j = i - 1
            while j >= lo and key[srt[j]] > key[cur]:
                srt[j + 1] = srt[j]
                j -= 1
            srt[j + 1] = cur
    skey = np.empty(n)
    far = np.empty((n, 2))
    for k in range(L):
        lo, hi = start[k], start[k] + count[k]
        for i in range(lo, hi):
            s = srt[i]
            f = s + 1 if s + 1 < hi else lo
            skey[i], far[i, 0], far[i, 1] = key[s], V[f, 0], V[f, 1]
    ps = np.argsort(phi, kind="mergesort")
    M = np.empty((L, n))  # M[b, e]: separation of outline b beyond edge e
    for b in range(L):
        lo, hi = start[b], start[b] + count[b]
        p = lo  # first sorted position with key > the query (searchsorted, side right)
        for t in range(n):
            e = ps[t]
            q = b * 8.0 + phi[e]
            while p < hi and skey[p] <= q:
                p += 1
            f = p - 1 if p > lo else hi - 1  # below the block's first key: wrap to its last
            M[b, e] = N[e, 0] * far[f, 0] + N[e, 1] * far[f, 1] - sup[e]
    G = np.empty((L, L))
    own = np.empty(n)
    for a in range(L):
        lo, hi = start[a], start[a] + count[a]
        for b in range(L):
            g = M[b, lo]
            for e in range(lo + 1, hi):
                v = M[b, e]
                if not (g >= v or g != g):  # numpy.maximum: NaN propagates
                    g = v
            G[a, b] = g
        for e in range(lo, hi):
            own[e] = -M[a, e]
    return G, own


__all__ = ["monotone_chain", "outline_edges", "support_gaps"]
