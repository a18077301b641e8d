"""Compiled loops of the stair reconstruction's outline batches (edges, gaps, extents).

Helpers of :mod:`perception.stairs_outline` (Oßwald et al. 2011, Sec. VI-B, stages 2 and
4: the convex outlines of the tread planes and how far apart they are); the level and
chain loops are in :mod:`perception.stairs_level_kernels`, the riser and edge passes in
:mod:`perception.stairs_edge_kernels`. A reconstruction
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


PREPARED, REPEATED, NOT_HULLED, STILL_DENTED = 0, 1, 2, 3
"""Outcomes of :func:`prepare_batch`: edges stored; a repeated vertex (length < 1e-9 m);
a dented outline the kernel does not hull (more than ``hull_max`` vertices; never from
:func:`perception.stairs_outline.prepare_outlines`, which passes every outline's size);
a hull still dented or with a repeated vertex."""


@njit(cache=True, error_model="numpy")
def _orient(P, lo, c, out):
    """Copy outline ``P[lo : lo + c]`` to the same rows of ``out``, reversed when its signed
    area (summed left to right) is negative; True when reversed."""
    area = 0.0
    for i in range(c):
        j = lo + i + 1 if i < c - 1 else lo
        area += P[lo + i, 0] * P[j, 1] - P[j, 0] * P[lo + i, 1]
    flip = area < 0
    for i in range(c):
        src = lo + c - 1 - i if flip else lo + i
        out[lo + i, 0], out[lo + i, 1] = P[src, 0], P[src, 1]
    return flip


@njit(cache=True, error_model="numpy")
def _edges(P, lo, c, E, length, N):
    """Edges, lengths and outward normals of outline ``P[lo : lo + c]`` into the same rows;
    returns (some length < 1e-9, some vertex reflex)."""
    repeated = False
    for i in range(c):
        b = lo + i + 1 if i < c - 1 else lo
        ex, ey = P[b, 0] - P[lo + i, 0], P[b, 1] - P[lo + i, 1]
        h = math.hypot(ex, ey)
        E[lo + i, 0], E[lo + i, 1], length[lo + i] = ex, ey, h
        N[lo + i, 0], N[lo + i, 1] = ey / h, -ex / h
        repeated |= h < 1e-9
    dented = False
    for i in range(c):
        p, q = lo + i, (lo + i + 1 if i < c - 1 else lo)
        if E[p, 0] * E[q, 1] - E[p, 1] * E[q, 0] < -1e-12 * length[p] * length[q]:
            dented = True
    return repeated, dented


@njit(cache=True, error_model="numpy")
def _pack(status, flip, dented, fixed, start, count, O, length, N):
    """Two arrays instead of eight: each array a compiled function returns is boxed with
    its own unpickled dtype (about 1 us a call)."""
    L, m = start.shape[0], O.shape[0]
    ints = np.empty((L, 5), dtype=np.int64)
    for k in range(L):
        ints[k, 0], ints[k, 1], ints[k, 2] = flip[k], dented[k], fixed[k]
        ints[k, 3], ints[k, 4] = start[k], count[k]
    geom = np.empty((m, 5))
    for i in range(m):
        geom[i, 0], geom[i, 1], geom[i, 2], geom[i, 3] = O[i, 0], O[i, 1], N[i, 0], N[i, 1]
        geom[i, 4] = length[i]
    return status, ints, geom


@njit(cache=True, error_model="numpy")
def prepare_batch(V, start, count, hull_max):
    """Orientation, edges, lengths and outward normals of all outlines; dented ones hulled.

    The numpy batch of :func:`perception.stairs_outline.prepare_outlines` before this
    kernel, with its second pass: per outline, ``flip[k]`` when its signed area is
    negative (clockwise: its vertices are taken in reverse order); for vertex ``i`` of the
    oriented outline and the next one ``W[i]``: ``E = W - V``, ``length = hypot(E)``,
    ``N = (E_y / length, -E_x / length)``; ``dented[k]`` when some vertex is reflex,
    ``E[i] x E[i+1] < -1e-12 * length[i] * length[i+1]``. Then, when no length is below
    1e-9 m and some outline is dented (all with at most ``hull_max`` vertices), each dented
    outline is replaced by its :func:`monotone_chain` hull (when it has 3 vertices or more)
    and the same pass runs again over all outlines.

    The signed areas are summed left to right (numpy's ``add.reduceat`` may sum pairwise):
    only their signs are used, which differ only for outlines of (numerically) zero area.
    "Some length < 1e-9" is tested per edge (numpy tested the minimum; the same unless a
    length is NaN).

    Args:
        V: Vertices (n, 2) [m], outlines concatenated.
        start, count: First vertex and number of vertices of each outline.
        hull_max: Largest dented outline hulled here (-1: none).

    Returns:
        ``(status, ints, geom)``: the outcome (:data:`PREPARED`, ...); per outline (L, 5)
        ``flip``, ``dented`` (the first pass's), ``fixed`` (its final vertices are
        ``O[start2 : start2 + count2]``: hulled, or reversed in the second pass),
        ``start2``, ``count2``; per final vertex (m, 5) the oriented vertices ``O`` (x, y),
        their edges' outward normals ``N`` (x, y) and lengths.
    """
    n, L = V.shape[0], start.shape[0]
    O = np.empty((n, 2))
    E = np.empty((n, 2))
    length = np.empty(n)
    N = np.empty((n, 2))
    flip = np.zeros(L, dtype=np.bool_)
    dented = np.zeros(L, dtype=np.bool_)
    fixed = np.zeros(L, dtype=np.bool_)
    repeated = False
    for k in range(L):
        flip[k] = _orient(V, start[k], count[k], O)
        r, d = _edges(O, start[k], count[k], E, length, N)
        repeated |= r
        dented[k] = d
    if repeated:
        return _pack(REPEATED, flip, dented, fixed, start, count, O, length, N)
    if not dented.any():
        return _pack(PREPARED, flip, dented, fixed, start, count, O, length, N)
    for k in range(L):
        if dented[k] and count[k] > hull_max:
            return _pack(NOT_HULLED, flip, dented, fixed, start, count, O, length, N)
    V2 = np.empty((n, 2))
    start2 = np.empty(L, dtype=np.intp)
    count2 = np.empty(L, dtype=np.intp)
    m = 0
    for k in range(L):
        lo, c = start[k], count[k]
        start2[k] = m
        idx = monotone_chain(O[lo : lo + c]) if dented[k] else np.arange(c)
        if dented[k] and len(idx) >= 3:
            fixed[k] = True
        else:
            idx = np.arange(c)  # not dented, or a degenerate hull: the outline as it is
        for t in range(len(idx)):
            V2[m + t, 0], V2[m + t, 1] = O[lo + idx[t], 0], O[lo + idx[t], 1]
        count2[k] = len(idx)
        m += len(idx)
    O2 = np.empty((m, 2))
    E2 = np.empty((m, 2))
    length2 = np.empty(m)
    N2 = np.empty((m, 2))
    bad = False
    for k in range(L):
        if _orient(V2, start2[k], count2[k], O2):
            fixed[k] = True
        elif not dented[k]:
            # The first pass's outline, not reversed again: its edges are the first pass's
            # (the same vertices and operations; neither repeated nor dented there).
            lo, lo2 = start[k], start2[k]
            for i in range(count2[k]):
                E2[lo2 + i, 0], E2[lo2 + i, 1] = E[lo + i, 0], E[lo + i, 1]
                length2[lo2 + i] = length[lo + i]
                N2[lo2 + i, 0], N2[lo2 + i, 1] = N[lo + i, 0], N[lo + i, 1]
            continue
        r, d = _edges(O2, start2[k], count2[k], E2, length2, N2)
        bad |= r or d
    status = STILL_DENTED if bad else PREPARED
    return _pack(status, flip, dented, fixed, start2, count2, O2, length2, N2)


@njit(cache=True, error_model="numpy", inline="always")
def _float_mod(x, w):
    """Python's float ``x % w`` for ``w > 0`` [same unit], with no ``fmod`` for
    ``-w < x < 2 w``: there ``fmod(x, w)`` is ``x`` or exactly ``x - w`` (Sterbenz),
    and Python's sign fix-up adds ``w`` to a negative remainder and makes a zero ``+0.0``;
    anything else (NaN too) by ``%`` itself."""
    if -w < x < 2.0 * w:
        m = x - w if x >= w else x
        if m < 0.0:
            return m + w
        if m == 0.0:
            return 0.0
        return m
    return x % w


@njit(cache=True, error_model="numpy")
def support_gaps(V, N, atan, start, count):
    """Separations of every outline from every other's edges, and widths across own edges.

    The sorted support-vertex search of :func:`perception.stairs_outline.gaps_and_extents`
    (see there) with the same keys (``8 b + ang``, queries ``8 b + phi``: blocks of
    outlines, ascending angles), the same tie order (equal keys by vertex index, as
    numpy's stable sort), the same separation ``N_e . V_far - N_e . V_e`` and the same
    reductions (in edge order, NaN propagating, as ``numpy.maximum.reduceat``). Instead of
    numpy's global ``searchsorted``, each outline's sorted keys are walked once by the
    queries in ascending order (``8 b + phi`` rises with ``phi``): one pass per outline.

    The angles' remainders (``% 2 pi``) are taken here with Python's float modulo, the
    same algorithm as numpy's ``remainder`` (fmod, then the sign fix-up); the gaps are
    symmetrised (``numpy.maximum(G, G.T)``) and the widths reduced per outline
    (``minimum`` / ``maximum.reduceat``) here too, with numpy's NaN rules.

    Args:
        V: Vertices (n, 2) [m] of counter-clockwise convex outlines, concatenated.
        N: Unit outward normal (n, 2) of edge ``i`` (from vertex ``i``).
        atan: ``numpy.arctan2(N[:, 1], N[:, 0])`` [rad] (numpy's, as before this kernel).
        start, count: First vertex and number of vertices of each outline.

    Returns:
        (L + 2, L), one array (one boxed result): rows ``0 .. L - 1`` are ``G``, where
        ``G[a, b]`` is the larger of the largest separation of outline ``b`` beyond the
        edges of ``a`` and of ``a`` beyond those of ``b`` [m]; rows ``L`` and ``L + 1`` the
        narrowest and longest width of each outline across its own edges [m].
    """
    n, L = V.shape[0], start.shape[0]
    two_pi = 2.0 * np.pi
    ang = np.empty(n)
    phi = np.empty(n)  # the direction -n_e of every edge
    for i in range(n):
        ang[i] = _float_mod(atan[i], two_pi)
        phi[i] = _float_mod(ang[i] + np.pi, two_pi)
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
    out = np.empty((L + 2, L))  # G symmetrised, narrow, longest
    for a in range(L):  # numpy.minimum / maximum.reduceat of own
        lo, hi = start[a], start[a] + count[a]
        mn = mx = own[lo]
        for e in range(lo + 1, hi):
            v = own[e]
            if not (mn <= v or mn != mn):
                mn = v
            if not (mx >= v or mx != mx):
                mx = v
        out[L, a], out[L + 1, a] = mn, mx
    for a in range(L):  # numpy.maximum(G, G.T)
        for b in range(L):
            g, h = G[a, b], G[b, a]
            out[a, b] = g if (g >= h or g != g) else h
    return out


@njit(cache=True, error_model="numpy")
def projection_extents(proj):
    """(narrowest, longest) width of a projection table ``proj`` (V, E) [m]: per column
    ``e`` the width ``max_v proj - min_v proj``, then the smallest and largest width, as
    numpy's ``proj.max(axis=0) - proj.min(axis=0)`` and ``.min()``, ``.max()`` (NaN
    propagating)."""
    narrow = longest = 0.0
    for e in range(proj.shape[1]):
        hi = lo = proj[0, e]
        for v in range(1, proj.shape[0]):
            x = proj[v, e]
            if not (hi >= x or hi != hi):
                hi = x
            if not (lo <= x or lo != lo):
                lo = x
        w = hi - lo
        if e == 0:
            narrow = longest = w
        else:
            if not (narrow <= w or narrow != narrow):
                narrow = w
            if not (longest >= w or longest != longest):
                longest = w
    return narrow, longest


__all__ = [
    "NOT_HULLED",
    "PREPARED",
    "REPEATED",
    "STILL_DENTED",
    "monotone_chain",
    "prepare_batch",
    "projection_extents",
    "support_gaps",
]
