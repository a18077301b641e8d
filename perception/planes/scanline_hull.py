"""Scan-line grouping, output: convex hulls of the planes' inliers on their planes (numba).

The polygon :func:`perception.planes.base.hull_polygon` computes (with Qhull), for all the
planes of a segmentation in one compiled call: Andrew's monotone chain (Andrew 1979) on
the points left after discarding those strictly inside the octagon of the extreme points
in 8 directions (Akl & Toussaint 1978) of all the points (its vertices are points of the
set, so the hull is exact), and then those strictly inside the octagon refined by one
quickhull step per edge (:func:`_quickhull_step`). The in-plane coordinates are computed
once per point, in the octagon pass, and kept for the inside test (without loop-carried
state, SIMD code) and the gather of the survivors (about an eighth of the points, those
near straight noisy edges; a fifth of them are left after the quickhull step), which are
sorted. Like Qhull's 2-D hull it is counter-clockwise and has no collinear vertices (its
first vertex may differ); when all projected points are collinear the polygon is their two
extreme points along the first in-plane axis, as in
:func:`perception.planes.base.hull_polygon`. Used by
:mod:`perception.planes.scanline_planes` and the two-point border refit.
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import njit


@njit(cache=True, error_model="numpy")
def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True, error_model="numpy")
def hull(points, members, normal, offset):
    """Convex hull of ``points[members]`` projected on the plane: (K, 3), counter-clockwise.

    The points gathered into coordinate arrays, then :func:`hull_xyz` (through
    :func:`hulls_xyz`).
    """
    n = len(members)
    X, Y, Z = np.empty(n), np.empty(n), np.empty(n)
    for t in range(n):
        i = members[t]
        X[t], Y[t], Z[t] = points[i, 0], points[i, 1], points[i, 2]
    normals = np.empty((1, 3))
    normals[0, 0], normals[0, 1], normals[0, 2] = normal[0], normal[1], normal[2]
    offsets = np.full(1, offset)
    bounds = np.zeros(2, np.int64)
    bounds[1] = n
    return hulls_xyz(X, Y, Z, bounds, normals, offsets)[0]  # one compiled hull_xyz


@njit(cache=True, error_model="numpy")
def _quickhull_step(uv, keep, nk, ou, ov, margin, work):
    """Discard the survivors strictly inside the octagon refined by one quickhull step.

    One step of quickhull (Eddy 1977, "A new convex hull algorithm for planar sets", ACM
    TOMS 3(4)) on each edge of the octagon (vertices ``ou, ov`` counter-clockwise): the
    survivor farthest outside the edge is extreme in the edge's outward normal direction,
    so it is a point of the hull lying between the edge's two vertices in counter-clockwise
    order. The octagon with these points inserted (up to 16 vertices, all points of the set)
    lies inside the hull, and a survivor strictly inside all its edges (by the same
    ``margin`` [m^2] as the octagon) is strictly inside the hull: not a hull vertex. On the
    bench sweeps this keeps about one survivor in five, so the sort and the chain that
    follow handle about 1 000 points per sweep instead of 5 000. The survivors left are
    compacted in place in their order; returns their number. ``work``: (5, 16) float
    scratch (the refined polygon and its edges).
    """
    pu, pv = work[0], work[1]
    nv = 0
    for k in range(8):
        pu[nv], pv[nv] = ou[k], ov[k]
        nv += 1
        du, dv = ou[(k + 1) % 8] - ou[k], ov[(k + 1) % 8] - ov[k]
        if du == 0.0 and dv == 0.0:
            continue
        a, b, c = -dv, du, du * ov[k] - dv * ou[k]  # inside: a u + b v > c
        best, tb = 0.0, -1
        for t in range(nk):
            w = c - (a * uv[t, 0] + b * uv[t, 1])  # > 0: outside the edge
            if w > best:
                best, tb = w, t
        if tb >= 0:
            pu[nv], pv[nv] = uv[tb, 0], uv[tb, 1]
            nv += 1
    A, B, C = work[2], work[3], work[4]
    A[:] = 0.0
    B[:] = 0.0
    C[:] = -np.inf
    for k in range(nv):
        du, dv = pu[(k + 1) % nv] - pu[k], pv[(k + 1) % nv] - pv[k]
        if du == 0.0 and dv == 0.0:
            continue
        A[k], B[k], C[k] = -dv, du, du * pv[k] - dv * pu[k] + margin
    out = 0
    for t in range(nk):
        u, v = uv[t, 0], uv[t, 1]
        inside = True
        for k in range(16):
            inside &= A[k] * u + B[k] * v > C[k]
        if not inside:
            keep[out] = keep[t]
            uv[out, 0], uv[out, 1] = u, v
            out += 1
    return out


@njit(cache=True, error_model="numpy")
def hull_xyz(X, Y, Z, normal, offset, inside, U, V):
    """Convex hull of the points ``(X, Y, Z)`` projected on the plane: (K, 3), counter-clockwise.

    :func:`_hull_into` with its own scratch and output (``inside``, ``U``, ``V``: (n,)
    scratch as there).
    """
    n = len(X)
    keep, uv, chain = np.empty(n, np.int64), np.empty((n, 2)), np.empty(2 * n + 1, np.int64)
    out = np.empty((max(n, 2), 3))
    small, work = np.empty(15, np.int64), np.empty((8, 16))
    h = _hull_into(X, Y, Z, normal, offset, inside, U, V, keep, uv, chain, small, work, out, 0)
    return out[:h].copy()


@njit(cache=True, error_model="numpy")
def _hull_into(X, Y, Z, normal, offset, inside, U, V, keep, uv, chain, small, work, out, o0):
    """Convex hull of the points ``(X, Y, Z)`` projected on the plane, counter-clockwise,
    written to ``out`` from row ``o0``.

    Same projection and in-plane basis ``(u, v)`` as :func:`base.hull_polygon` (in-plane
    coordinates as ``p . u``, equal to ``proj(p) . u`` since ``u`` is orthogonal to the
    normal). The octagon of the extreme points in 8 directions (over all the points: a
    subsample's octagon is smaller and leaves more points to sort, which costs more than
    the extra pass) has vertices that are points of the set, so a point strictly
    inside it is strictly inside the hull and is discarded; the hull of the survivors is the
    hull of all points. The inside test runs on the contiguous coordinate arrays without
    loop-carried state (so that it compiles to SIMD code), then the survivors are
    gathered.

    Args:
        X, Y, Z: Coordinates of the points [m], (n,) each.
        normal, offset: The plane ``normal . p = offset`` [m].
        inside: (n,) bool scratch.
        U, V: (n,) float scratch: the in-plane coordinates [m], computed once in the
            octagon pass and read by the inside test and the gather.
        keep, uv, chain: (n,) int, (n, 2) float and (2 n + 1,) int scratch (the survivors,
            their projections, the chain), at least these sizes; small: (15,) int scratch
            (the sort order of up to 15 survivors).
        work: (8, 16) float scratch (the octagon, its edges, the quickhull step's).
        out, o0: The vertices [m] are written to ``out[o0:o0 + h]`` (``h <= max(n, 2)``).

    Returns:
        The number of vertices ``h``.
    """
    n = len(X)
    nx, ny, nz = normal[0], normal[1], normal[2]
    if abs(nx) < 0.9:
        ax, ay, az = 1.0, 0.0, 0.0
    else:
        ax, ay, az = 0.0, 1.0, 0.0
    ux, uy, uz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
    s = np.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / s, uy / s, uz / s
    vx, vy, vz = ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux
    # Extreme points in 8 directions, counter-clockwise from +u
    # (Akl-Toussaint octagon).
    ou, ov = work[0, :8], work[0, 8:]
    # One running extreme per direction, in registers (first point of ties): the maxima of
    # -u, -u - v, -v and u - v are the minima of u, u + v, v and v - u (negation is exact),
    # so four scores per point, each with a maximum and a minimum.
    b0 = b1 = b2 = b3 = -np.inf
    b4 = b5 = b6 = b7 = np.inf
    i0 = i1 = i2 = i3 = i4 = i5 = i6 = i7 = 0
    for t in range(n):
        px, py, pz = X[t], Y[t], Z[t]
        u = px * ux + py * uy + pz * uz
        v = px * vx + py * vy + pz * vz
        U[t], V[t] = u, v
        w, d = u + v, v - u
        if u > b0:
            b0, i0 = u, t
        if w > b1:
            b1, i1 = w, t
        if v > b2:
            b2, i2 = v, t
        if d > b3:
            b3, i3 = d, t
        if u < b4:
            b4, i4 = u, t
        if w < b5:
            b5, i5 = w, t
        if v < b6:
            b6, i6 = v, t
        if d < b7:
            b7, i7 = d, t
    for k in range(8):
        t = (i0, i1, i2, i3, i4, i5, i6, i7)[k]
        ou[k], ov[k] = U[t], V[t]
    # Edges of the octagon as half-planes A u + B v > C (inside); degenerate edges skipped.
    A, B, C = work[1, :8], work[1, 8:], work[2, :8]
    A[:] = 0.0
    B[:] = 0.0
    C[:] = -np.inf
    edges = 0
    scale = 0.0
    for k in range(8):
        du, dv = ou[(k + 1) % 8] - ou[k], ov[(k + 1) % 8] - ov[k]
        scale = max(scale, abs(du) + abs(dv))
        if du == 0.0 and dv == 0.0:
            continue
        A[edges], B[edges], C[edges] = -dv, du, du * ov[k] - dv * ou[k]
        edges += 1
    margin = 1e-9 * scale * scale  # [m^2]: keep points within rounding of an edge
    for k in range(edges):
        C[k] += margin
    if edges < 3:  # degenerate octagon: nothing is strictly inside
        for k in range(8):
            A[k], B[k], C[k] = 0.0, 0.0, np.inf
    # Inside test of every point (branch-free over the 8 edges; an unused edge slot is
    # A = B = 0 > C = -inf): no state carried between iterations, so it vectorizes.
    a0, a1, a2, a3, a4, a5, a6, a7 = A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7]
    b0, b1, b2, b3, b4, b5, b6, b7 = B[0], B[1], B[2], B[3], B[4], B[5], B[6], B[7]
    c0, c1, c2, c3, c4, c5, c6, c7 = C[0], C[1], C[2], C[3], C[4], C[5], C[6], C[7]
    for t in range(n):
        u, v = U[t], V[t]
        inside[t] = (
            (a0 * u + b0 * v > c0)
            & (a1 * u + b1 * v > c1)
            & (a2 * u + b2 * v > c2)
            & (a3 * u + b3 * v > c3)
            & (a4 * u + b4 * v > c4)
            & (a5 * u + b5 * v > c5)
            & (a6 * u + b6 * v > c6)
            & (a7 * u + b7 * v > c7)
        )
    # The survivors' projections, gathered without branches (each point is written at
    # slot nk, which only a survivor keeps; keep and uv have room for all n points).
    nk = 0
    for t in range(n):
        keep[nk] = t
        uv[nk, 0], uv[nk, 1] = U[t], V[t]
        nk += np.int64(not inside[t])
    if edges >= 3:
        nk = _quickhull_step(uv, keep, nk, ou, ov, margin, work[3:])
    # Andrew's monotone chain on the survivors (indices into keep), sorted by (u, v). Up
    # to 15 survivors numba's np.argsort (quicksort) is a plain insertion sort of
    # arange(nk): done here in the scratch ``small`` (the same order, without
    # np.argsort's allocations).
    if nk <= 15:
        order = small[:nk]
        for t in range(nk):
            order[t] = t
        for t in range(1, nk):
            r = order[t]
            key = uv[r, 0]
            j = t
            while j > 0 and key < uv[order[j - 1], 0]:
                order[j] = order[j - 1]
                j -= 1
            order[j] = r
    else:
        order = np.argsort(uv[:nk, 0])
    for t in range(1, nk):  # ties in u (exact data): insertion sort by v
        j = t
        while (
            j > 0
            and uv[order[j - 1], 0] == uv[order[j], 0]
            and uv[order[j - 1], 1] > uv[order[j], 1]
        ):
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    h = 0
    for t in order:  # lower hull
        while (
            h >= 2
            and _cross(
                uv[chain[h - 2], 0],
                uv[chain[h - 2], 1],
                uv[chain[h - 1], 0],
                uv[chain[h - 1], 1],
                uv[t, 0],
                uv[t, 1],
            )
            <= 0.0
        ):
            h -= 1
        chain[h] = t
        h += 1
    low = h + 1
    for t in order[::-1][1:]:  # upper hull
        while (
            h >= low
            and _cross(
                uv[chain[h - 2], 0],
                uv[chain[h - 2], 1],
                uv[chain[h - 1], 0],
                uv[chain[h - 1], 1],
                uv[t, 0],
                uv[t, 1],
            )
            <= 0.0
        ):
            h -= 1
        chain[h] = t
        h += 1
    h -= 1  # the last point repeats the first
    if h < 3:  # collinear: the two extremes along u, first of ties (as base.hull_polygon)
        lo, hi = 0, 0
        for t in range(nk):
            if uv[t, 0] < uv[lo, 0]:
                lo = t
            if uv[t, 0] > uv[hi, 0]:
                hi = t
        chain[0], chain[1] = lo, hi
        h = 2
    for t in range(h):
        i = keep[chain[t]]
        px, py, pz = X[i], Y[i], Z[i]
        d = px * nx + py * ny + pz * nz - offset
        out[o0 + t, 0] = px - d * nx
        out[o0 + t, 1] = py - d * ny
        out[o0 + t, 2] = pz - d * nz
    return h


@njit(cache=True, error_model="numpy")
def hulls_xyz(X, Y, Z, bounds, normals, offsets):
    """:func:`hull_xyz` of every plane (points ``bounds[k]:bounds[k + 1]`` of the coordinate
    arrays): vertices (P, 3) [m] concatenated, and their bounds."""
    K = len(bounds) - 1
    vb = np.zeros(K + 1, np.int64)
    out = np.empty((len(X) + 2 * K, 3))  # a hull has at most max(n, 2) vertices
    # Scratch for the largest plane, reused by all: small enough to stay in the allocator's
    # heap (scratch for all the points, 2 x 8 bytes each, was mapped afresh per call: about
    # 130 page faults, 0.17 ms of system CPU per bench sweep).
    largest = 0
    for k in range(K):
        largest = max(largest, bounds[k + 1] - bounds[k])
    # The other scratch too (survivors, chain, octagon and edges: about 15 small arrays
    # per plane when each hull allocated its own).
    inside = np.empty(largest, np.bool_)
    U, V = np.empty(largest), np.empty(largest)
    keep, uv = np.empty(largest, np.int64), np.empty((largest, 2))
    chain = np.empty(2 * largest + 1, np.int64)
    small, work = np.empty(15, np.int64), np.empty((8, 16))
    for k in range(K):
        b0, b1 = bounds[k], bounds[k + 1]
        n = b1 - b0
        h = _hull_into(
            X[b0:b1],
            Y[b0:b1],
            Z[b0:b1],
            normals[k],
            offsets[k],
            inside[:n],
            U[:n],
            V[:n],
            keep,
            uv,
            chain,
            small,
            work,
            out,
            vb[k],
        )
        vb[k + 1] = vb[k] + h
    return out[: vb[K]].copy(), vb
