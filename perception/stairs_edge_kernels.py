"""Compiled loops of the stair reconstruction's riser and edge passes.

Helpers of :mod:`perception.stairs_edges` (Oßwald et al. 2011, Sec. VI-B, stages 3 and
4: risers, outline sides and the edges bounded by the outlines); see
:mod:`perception.stairs_kernels` for the outline batches. A reconstruction
handles tens of outlines of tens of vertices: numpy's per-call overhead (3-5 us a call,
tens of calls per batch) cost more than the arithmetic, so the batches are single numba
calls here. They do the same floating-point operations, in the same order, as the numpy
expressions they replace (quoted in each docstring), without fast-math, so the results
are bit-identical: no FMA contraction, no reassociation; ``math.hypot`` compiles to the C
library's ``hypot``, as ``numpy.hypot`` does. No thresholds of their own.

All functions are ``numba.njit(cache=True, error_model="numpy")``.

Conventions: polygons concatenated, polygon ``k`` spans ``start[k] : start[k] + count[k]``;
lines ``n . q = c`` in xy with unit ``n`` [m].
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError as e:  # pragma: no cover - numba is a declared dependency
    raise ImportError(
        "the stair reconstruction needs numba (pip install 'numba>=0.60'); it compiles "
        "the riser and edge passes"
    ) from e


@njit(cache=True, error_model="numpy")
def riser_heights(P, start, count, heights, max_height, tolerance):
    """Lowest and highest vertex of each vertical plane's polygon and which may be risers:
    ``z1 - z0 <= max_height`` and ``min |z1 - heights| <= tolerance``.

    As the numpy batch of :func:`perception.stairs_edges.make_risers` before this kernel
    (``minimum`` / ``maximum.reduceat`` and the ``min`` over heights, NaN propagating),
    with ``numpy.flatnonzero`` of the test.

    Args:
        P: Polygon vertices (n, 3) [m], polygons concatenated.
        start, count: First vertex and number of vertices of each polygon.
        heights: Tread heights (H,) [m], H >= 1.
        max_height, tolerance: ``StairConfig.max_riser_height``, ``riser_top_tolerance`` [m].

    Returns:
        ``(z, keep)``: ``z`` (M, 2) the lowest and highest vertex height of each polygon
        [m], ``keep`` (K,) the indices of the polygons passing the test, ascending.
    """
    M = start.shape[0]
    z = np.empty((M, 2))
    keep = np.empty(M, dtype=np.intp)
    K = 0
    for k in range(M):
        lo, hi = start[k], start[k] + count[k]
        a = b = P[lo, 2]
        for i in range(lo + 1, hi):
            zi = P[i, 2]
            if not (a <= zi or a != a):
                a = zi
            if not (b >= zi or b != b):
                b = zi
        z[k, 0], z[k, 1] = a, b
        near = abs(b - heights[0])
        for h in heights[1:]:
            d = abs(b - h)
            if not (near <= d or near != near):
                near = d
        if (b - a <= max_height) and (near <= tolerance):
            keep[K] = k
            K += 1
    return z, keep[:K]


@njit(cache=True, error_model="numpy")
def riser_extents(P, start, count, keep, px, py, z, band):
    """Extents along each kept riser's line of its polygon, of its top and of its bottom
    vertices.

    Per kept polygon ``k = keep[j]``: ``t = px[j] x + py[j] y`` of every vertex; its
    smallest and largest over all vertices, over those with ``z >= z[k, 1] - band`` (top)
    and those with ``z <= z[k, 0] + band`` (bottom), as the plain-Python loop of
    :func:`perception.stairs_edges.make_risers` before this kernel (Python's ``min`` and
    ``max``: the first of equal values kept).

    Returns:
        (K, 6): ``t0, t1, top0, top1, bottom0, bottom1`` [m].
    """
    K = keep.shape[0]
    out = np.empty((K, 6))
    for j in range(K):
        k = keep[j]
        lo, hi = start[k], start[k] + count[k]
        top, bottom = z[k, 1] - band, z[k, 0] + band
        a0 = a1 = b0 = b1 = c0 = c1 = np.nan
        first_top = first_bottom = True
        for i in range(lo, hi):
            t = px[j] * P[i, 0] + py[j] * P[i, 1]
            if i == lo:
                a0 = a1 = t
            else:
                if t < a0:
                    a0 = t
                if t > a1:
                    a1 = t
            if P[i, 2] >= top:
                if first_top:
                    b0 = b1 = t
                    first_top = False
                else:
                    if t < b0:
                        b0 = t
                    if t > b1:
                        b1 = t
            if P[i, 2] <= bottom:
                if first_bottom:
                    c0 = c1 = t
                    first_bottom = False
                else:
                    if t < c0:
                        c0 = t
                    if t > c1:
                        c1 = t
        out[j, 0], out[j, 1], out[j, 2], out[j, 3], out[j, 4], out[j, 5] = a0, a1, b0, b1, c0, c1
    return out


@njit(cache=True, error_model="numpy")
def band_extent(P, nx, ny, c, band):
    """Extent along the line ``n . q = c`` of the outline vertices within ``band`` of it.

    For outline vertices ``P`` (V, 2): ``s = nx x + ny y - c`` and ``t = nx y - ny x``;
    the smallest and largest ``t`` of the vertices with ``-band <= s <= band``, of all
    vertices, and the largest ``s``, as the plain-Python loop of
    :func:`perception.stairs_edges.edge_segment` before this kernel (Python's ``min`` and
    ``max``: the first of equal values kept).

    Returns:
        ``(found, t0, t1, all0, all1, far)``: ``found`` False when no vertex is in the band
        (then ``t0``, ``t1`` are NaN) [m].
    """
    found = False
    t0 = t1 = a0 = a1 = np.nan
    far = -np.inf
    for i in range(P.shape[0]):
        x, y = P[i, 0], P[i, 1]
        s = nx * x + ny * y - c
        t = nx * y - ny * x
        if i == 0:
            a0 = a1 = t
        else:
            if t < a0:
                a0 = t
            if t > a1:
                a1 = t
        if -band <= s <= band:
            if not found:
                t0 = t1 = t
                found = True
            else:
                if t < t0:
                    t0 = t
                if t > t1:
                    t1 = t
        if s > far:
            far = s
    return found, t0, t1, a0, a1, far


@njit(cache=True, error_model="numpy")
def bounded_edge(P, nx, ny, c, band, has_riser, rnx, rny, rc, r0, r1):
    """Stage 4's edge segment: :func:`band_extent` of the line ``n . q = c``, bounded by a
    riser's ends (``has_riser``), and its end points.

    The Python of :func:`perception.stairs_edges.edge_segment` before this kernel, in the
    same operations and order: the riser's ends along ``d = (-ny, nx)`` (``b = r_n c_r``,
    ``e = (b_x - r_ny t) d_x + (b_y + r_nx t) d_y``
    for ``t`` = ``r0``, ``r1``), ``t0, t1 = min(t0, e0, e1), max(t1, e0, e1)`` with Python's
    ``min`` / ``max`` (``min(e0, e1)`` ... without band vertices; all vertices' extent
    without a riser either), and the end points ``(nx c - ny t, ny c + nx t)``.

    Args:
        P: Outline vertices (V, 2) [m].
        nx, ny, c: The edge line (unit ``n``) [m].
        band: ``StairConfig.edge_band`` [m].
        has_riser: Whether the riser arguments are used.
        rnx, rny, rc: The riser's xy line ``r_n . q = c_r`` [m].
        r0, r1: Extent of its top (front edge) or bottom (back edge) along its line [m].

    Returns:
        ``(x0, y0, x1, y1, far)``: the end points ordered along ``d`` and the outline's
        largest distance beyond the line [m].
    """
    found, t0, t1, a0, a1, far = band_extent(P, nx, ny, c, band)
    if has_riser:
        dx, dy = -ny, nx
        bx, by = rnx * rc, rny * rc
        e0 = (bx - rny * r0) * dx + (by + rnx * r0) * dy
        e1 = (bx - rny * r1) * dx + (by + rnx * r1) * dy
        if not found:
            t0 = t1 = e0
        elif e0 < t0:
            t0 = e0
        if e1 < t0:
            t0 = e1
        if found and e0 > t1:
            t1 = e0
        if e1 > t1:
            t1 = e1
    elif not found:
        t0, t1 = a0, a1
    return nx * c - ny * t0, ny * c + nx * t0, nx * c - ny * t1, ny * c + nx * t1, far


@njit(cache=True, error_model="numpy")
def straight_side(N, length, ox, oy, window, merge):
    """The straight side of an outline facing ``(ox, oy)``: its edges' summed normal and length.

    The pass of :func:`perception.stairs_edges.hull_line` before this kernel, in the same
    order: candidate edges have ``N . o >= window``; each candidate scores the summed
    length of the candidates within ``N_a . N_b >= merge`` of it (left to right); the first
    best-scoring one's similar candidates are the side, their length-weighted normal and
    total length summed left to right (Python's ``sum`` from 0, which adds the same way).

    Args:
        N: Unit outward edge normals (E, 2).
        length: Edge lengths (E,) [m].
        ox, oy: The direction the side should face (unit).
        window, merge: Cosines of ``edge_search_deg`` (or the given window) and of
            ``edge_merge_deg``.

    Returns:
        ``(found, nx, ny, total)``: ``found`` False when no edge is a candidate; ``(nx,
        ny)`` the unnormalized summed normal, ``total`` the side's length [m].
    """
    E = N.shape[0]
    cand = np.empty(E, dtype=np.intp)
    m = 0
    for i in range(E):
        if N[i, 0] * ox + N[i, 1] * oy >= window:
            cand[m] = i
            m += 1
    if m == 0:
        return False, 0.0, 0.0, 0.0
    best, best_score = 0, 0.0
    for a in range(m):
        i = cand[a]
        score = 0.0
        for b in range(m):
            j = cand[b]
            if N[i, 0] * N[j, 0] + N[i, 1] * N[j, 1] >= merge:
                score += length[j]
        if a == 0 or score > best_score:
            best, best_score = a, score
    i = cand[best]
    nx = ny = total = 0.0
    for b in range(m):
        j = cand[b]
        if N[i, 0] * N[j, 0] + N[i, 1] * N[j, 1] >= merge:
            nx += length[j] * N[j, 0]
            ny += length[j] * N[j, 1]
            total += length[j]
    return True, nx, ny, total


@njit(cache=True, error_model="numpy")
def line_offsets(P, nx, ny, c):
    """Signed distances ``d = nx x + ny y - c`` of outline vertices ``P`` (V, 2) from a line:
    the smallest ``|d|`` and the mean ``d`` [m], as the plain-Python
    ``min(abs(v) for v in d)`` and ``sum(d) / len(d)`` of
    :func:`perception.stairs_edges.attach_risers` before this kernel (summed left to right
    from 0)."""
    near = np.inf
    total = 0.0
    for i in range(P.shape[0]):
        d = nx * P[i, 0] + ny * P[i, 1] - c
        a = abs(d)
        if i == 0 or a < near:
            near = a
        total += d
    return near, total / P.shape[0]


@njit(cache=True, error_model="numpy")
def support_offset(P, nx, ny):
    """The largest ``nx x + ny y`` over outline vertices ``P`` (V >= 1, 2) [m]: the offset
    ``c`` of the supporting line ``n . q = c``, as the plain-Python
    ``max([nx * x + ny * y for x, y in poly])`` of :func:`perception.stairs_edges.hull_line`
    and :func:`perception.stairs_treads.edge_lines` before this kernel (the first of equal
    values; a later value replaces it only when greater, so a leading NaN stays). NaN for
    an empty outline (numba does not check bounds)."""
    if P.shape[0] == 0:
        return np.nan
    best = nx * P[0, 0] + ny * P[0, 1]
    for i in range(1, P.shape[0]):
        v = nx * P[i, 0] + ny * P[i, 1]
        if v > best:
            best = v
    return best


__all__ = [
    "band_extent",
    "bounded_edge",
    "line_offsets",
    "riser_extents",
    "riser_heights",
    "straight_side",
    "support_offset",
]
