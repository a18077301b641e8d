"""Compiled (numba) voxel-neighbourhood loops of ``two_point``: same results, less Python.

Improved two-point random sampling (Oßwald, Gutmann, Hornung and Bennewitz, Humanoids
2011, Sec. V-B) plus our additions: the RANSAC candidate scoring on V
(:mod:`~perception.planes.two_point_sampling`), the local orientation of each voxel's
block of 27 voxels (:mod:`~perception.planes.two_point_local`), the adjacency of segments
for the merge (11 deg, 3 cm; :mod:`~perception.planes.two_point_refine`) and the final
reassignment of every point to its nearest nearby plane. Occupied voxels are found once
(:func:`voxel_neighbours`: keys sorted and numbered by
:mod:`~perception.planes.two_point_sort_kernels`, one moving pointer per block offset);
the labels equal those of the numpy formulation they replaced. No thresholds live here;
callers pass theirs (values on :class:`~perception.planes.two_point_config.TwoPointConfig`).

Compiled on first use and cached on disk (``cache=True``); single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.planes.scanline_fit import (
    covariance,
    eigenvector,
    largest_eigenvalue,
    smallest_eigenvalue,
)
from perception.planes.two_point_sort_kernels import sorted_runs


@njit(cache=True)
def flat_keys(points: np.ndarray, lower: np.ndarray, cell: float, d1: int, d2: int):
    """Flat voxel key per point, ``(i * d1 + j) * d2 + k`` with ``(i, j, k) =
    floor((p - lower) / cell) + 1`` (``two_point_local.voxel_keys``, one pass)."""
    out = np.empty(len(points), np.int64)
    for t in range(len(points)):
        i = np.int64(np.floor((points[t, 0] - lower[0]) / cell)) + 1
        j = np.int64(np.floor((points[t, 1] - lower[1]) / cell)) + 1
        k = np.int64(np.floor((points[t, 2] - lower[2]) / cell)) + 1
        out[t] = (i * d1 + j) * d2 + k
    return out


@njit(cache=True)
def cell_positions(cells: np.ndarray, keys: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Position of each key in the sorted unique ``cells``, -1 where absent.

    Args:
        cells: (V,) sorted distinct keys; keys: (Q,) keys; order: (Q,) an argsort of keys.
    """
    out = np.full(len(keys), -1, np.int64)
    p = 0
    for t in range(len(keys)):
        k = keys[order[t]]
        while p < len(cells) and cells[p] < k:
            p += 1
        if p < len(cells) and cells[p] == k:
            out[order[t]] = p
    return out


@njit(cache=True)
def voxel_neighbours(keys: np.ndarray, offsets: np.ndarray, order: np.ndarray):
    """Occupied voxels, the points of each, and each voxel's occupied 27-neighbourhood.

    Args:
        keys: (N,) flat voxel key per point (with a margin: neighbour keys never wrap).
        offsets: (27,) flat key offsets of the block.
        order: (N,) a stable argsort of ``keys``.

    Returns:
        (voxel (N,) index of each point's voxel in the sorted occupied voxels,
        order (N,) points sorted by voxel, starts (V + 1,) into ``order``,
        around (V, 27) occupied neighbour voxel indices, -1 where empty).
    """
    cells, voxel, starts = sorted_runs(keys, order)
    m = len(cells)
    around = np.full((m, len(offsets)), -1, np.int64)
    # Offsets in runs of three consecutive keys (the block's columns along the last
    # axis, as two_point_local builds them): one pointer per run, the run's other cells
    # follow it in the sorted cells.
    run = 3 if len(offsets) % 3 == 0 else 1
    for j in range(0, len(offsets), run):
        for q in range(1, run):
            if offsets[j + q] != offsets[j] + q:
                run = 1
    # Neighbour keys grow with the voxel's: one moving pointer per run, O(27 m).
    ptr = np.zeros(len(offsets), np.int64)
    for v in range(m):
        for j in range(0, len(offsets), run):
            target = cells[v] + offsets[j]
            p = ptr[j]
            while p < m and cells[p] < target:
                p += 1
            ptr[j] = p
            for q in range(run):
                if p < m and cells[p] == target + q:
                    around[v, j + q] = p
                    p += 1
    return voxel, order, starts, around


@njit(cache=True)
def voxel_planes(order, starts, label, num):
    """Per voxel the distinct planes of its labelled points and their counts.

    Args:
        order, starts: :func:`voxel_neighbours` (points sorted by voxel).
        label: (N,) plane per point, -1 for none; num: number of planes.

    Returns:
        (start (V + 1,) into the pairs (by voxel), plane (E,), count (E,)); within a
        voxel, planes in order of first appearance.
    """
    m = len(starts) - 1
    pair_start = np.zeros(m + 1, np.int64)
    pair_plane = np.empty(len(label), np.int64)
    pair_count = np.empty(len(label), np.int64)
    slot = np.full(num, -1, np.int64)
    e = 0
    for v in range(m):
        pair_start[v] = e
        for t in range(starts[v], starts[v + 1]):
            p = label[order[t]]
            if p < 0:
                continue
            if slot[p] < pair_start[v]:
                slot[p] = e
                pair_plane[e] = p
                pair_count[e] = 0
                e += 1
            pair_count[slot[p]] += 1
    pair_start[m] = e
    return pair_start, pair_plane[:e], pair_count[:e]


@njit(cache=True)
def planes_around(v, around, start, plane, stamp, cand):
    """The distinct planes with points in voxel ``v``'s block into ``cand[:nc]``; returns
    ``nc``. ``around[v]``: the voxel and its neighbours (-1 for none); ``start`` / ``plane``:
    :func:`voxel_planes`' planes per voxel; ``stamp`` (num,): ``stamp[q] == v`` once plane
    ``q`` is taken for ``v`` (call with increasing ``v``, ``stamp`` at -1 first)."""
    nc = 0
    for j in range(around.shape[1]):
        u = around[v, j]
        if u < 0:
            continue
        for t in range(start[u], start[u + 1]):
            q = plane[t]
            if stamp[q] != v:
                stamp[q] = v
                cand[nc] = q
                nc += 1
    return nc


@njit(cache=True)
def nearest_planes(
    points,
    voxel,
    order,
    starts,
    around,
    label,
    num,
    normals,
    plane_offsets,
    bound,
    local_normals,
    planar,
    cos_max,
    trim_floor,
):
    """Per point the nearest candidate plane within its bound (``two_point_refine.reassign``).

    A plane is a candidate for a point when one of its labelled points lies in the
    point's voxel or one of the 26 neighbours; it is accepted when the point is within
    ``bound`` of it and either within ``trim_floor`` of it or not vetoed by its planar
    neighbourhood (``|local normal . n| < cos_max``). Ties go to the lower plane index.

    Args:
        points: (N, 3) points [m]; voxel, order, starts, around: :func:`voxel_neighbours`.
        label: (N,) plane of each point of the groups, -1 otherwise.
        num: Number of planes; normals (P, 3), plane_offsets (P,) [m], bound (P,) [m].
        local_normals: (N, 3); planar: (N,) of the local orientation.
        cos_max: Cosine of ``local_normal_deg``; trim_floor: [m].

    Returns:
        (N,) chosen plane, -1 for none.
    """
    m = len(starts) - 1
    code_start, code_plane, _ = voxel_planes(order, starts, label, num)
    stamp = np.full(num, -1, np.int64)
    cand = np.empty(num, np.int64)
    out = np.full(len(points), -1, np.int64)
    for v in range(m):
        nc = planes_around(v, around, code_start, code_plane, stamp, cand)
        if nc == 0:
            continue
        for t in range(starts[v], starts[v + 1]):
            i = order[t]
            best, best_d = -1, np.inf
            for c in range(nc):
                p = cand[c]
                d = abs(
                    points[i, 0] * normals[p, 0]
                    + points[i, 1] * normals[p, 1]
                    + points[i, 2] * normals[p, 2]
                    - plane_offsets[p]
                )
                if d > bound[p]:
                    continue
                if d > trim_floor and planar[i]:
                    dot = (
                        local_normals[i, 0] * normals[p, 0]
                        + local_normals[i, 1] * normals[p, 1]
                        + local_normals[i, 2] * normals[p, 2]
                    )
                    if abs(dot) < cos_max:
                        continue
                if d < best_d or (d == best_d and p < best):
                    best, best_d = p, d
            out[i] = best
    return out


@njit(cache=True)
def dense_groups(voxel, order, starts, around, chosen, num, min_neighbours):
    """The points of each plane that have at least ``min_neighbours`` points of their
    plane (themselves included) in their voxel and its 26 neighbours.

    Per voxel the (plane, count) pairs of its points, summed over its block; the kept
    points come out sorted by plane, then by index (a counting sort).

    Args:
        voxel, order, starts, around: :func:`voxel_neighbours` over all points.
        chosen: (N,) plane of each point, -1 for none (:func:`nearest_planes`).
        num: Number of planes; min_neighbours: smallest count kept.

    Returns:
        (members: point indices grouped by plane, ascending within each; bounds (num + 1,)
        into ``members``).
    """
    m = len(starts) - 1
    n = len(chosen)
    pair_start, pair_plane, pair_count = voxel_planes(order, starts, chosen, num)
    keep = np.zeros(n, np.bool_)
    total = np.zeros(num, np.int64)
    for v in range(m):
        for q in range(pair_start[v], pair_start[v + 1]):
            total[pair_plane[q]] = 0
        for j in range(around.shape[1]):
            u = around[v, j]
            if u < 0:
                continue
            for r in range(pair_start[u], pair_start[u + 1]):
                total[pair_plane[r]] += pair_count[r]
        for t in range(starts[v], starts[v + 1]):
            i = order[t]
            p = chosen[i]
            # total[p] holds the block's count for every plane of this voxel's points.
            keep[i] = p >= 0 and total[p] >= min_neighbours
    bounds = np.zeros(num + 1, np.int64)
    for i in range(n):
        if keep[i]:
            bounds[chosen[i] + 1] += 1
    for p in range(num):
        bounds[p + 1] += bounds[p]
    fill = bounds[:-1].copy()
    members = np.empty(bounds[num], np.int64)
    for i in range(n):
        if keep[i]:
            p = chosen[i]
            members[fill[p]] = i
            fill[p] += 1
    return members, bounds


@njit(cache=True)
def best_candidate(sub: np.ndarray, candidates: np.ndarray, sin_tol: float) -> int:
    """Index of the candidate normal most of the unit vectors ``sub`` are perpendicular to
    (``|n . v| < sin_tol``); the first on ties."""
    best, best_count = 0, -1
    for c in range(len(candidates)):
        n0, n1, n2 = candidates[c, 0], candidates[c, 1], candidates[c, 2]
        count = 0
        for i in range(len(sub)):
            count += abs(sub[i, 0] * n0 + sub[i, 1] * n1 + sub[i, 2] * n2) < sin_tol
        if count > best_count:
            best, best_count = c, count
    return best


@njit(cache=True)
def perpendicular(unit: np.ndarray, rows: np.ndarray, n: np.ndarray, sin_tol: float):
    """Mask over ``rows`` of the unit vectors ``unit[rows]`` with ``|n . v| < sin_tol``."""
    n0, n1, n2 = n[0], n[1], n[2]
    out = np.empty(len(rows), np.bool_)
    for t in range(len(rows)):
        i = rows[t]
        out[t] = abs(unit[i, 0] * n0 + unit[i, 1] * n1 + unit[i, 2] * n2) < sin_tol
    return out


@njit(cache=True)
def block_orientation(pts, keys, order, offsets, planarity, line_ratio, min_support):
    """Per occupied voxel: the orientation of the points in its block of 27 voxels.

    The loop form of ``two_point_local.local_orientation``: per-voxel moments summed over
    the block, their covariance (:func:`~perception.planes.scanline_fit.covariance`), its
    smallest and largest eigenvalues by Newton's method on the
    characteristic cubic (:mod:`~perception.planes.scanline_fit`), the middle one from the
    trace.

    Args:
        pts: (N, 3) points [m], best centred; keys: (N,) voxel keys (with a margin);
            order: (N,) a stable argsort of ``keys``; offsets: (27,) block key offsets.
        planarity: ``local_planarity``; line_ratio: ``lambda1 >= line_ratio * lambda2``
            or the block is a line; min_support: fewest points of a block that vetoes.

    Returns:
        (cells (V,) sorted voxel keys, cell (N,) index of each point's voxel,
        normals (V, 3) unit, planar (V,) bool).
    """
    n = len(keys)
    cells, cell, _ = sorted_runs(keys, order)
    m = len(cells)
    mom = np.zeros((m, 10))
    for i in range(n):
        c = cell[i]
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        mom[c, 0] += 1.0
        mom[c, 1] += x
        mom[c, 2] += y
        mom[c, 3] += z
        mom[c, 4] += x * x
        mom[c, 5] += x * y
        mom[c, 6] += x * z
        mom[c, 7] += y * y
        mom[c, 8] += y * z
        mom[c, 9] += z * z
    normals = np.zeros((m, 3))
    planar = np.zeros(m, np.bool_)
    ptr = np.zeros(len(offsets), np.int64)
    block = np.empty(10)
    for v in range(m):
        block[:] = 0.0
        for j in range(len(offsets)):
            target = cells[v] + offsets[j]
            p = ptr[j]
            while p < m and cells[p] < target:
                p += 1
            ptr[j] = p
            if p < m and cells[p] == target:
                for q in range(10):
                    block[q] += mom[p, q]
        a, b, c, d, e, f, _, _, _ = covariance(block)
        lam0 = smallest_eigenvalue(a, b, c, d, e, f)
        lam2 = largest_eigenvalue(a, b, c, d, e, f)
        lam1 = a + d + f - lam0 - lam2
        nx, ny, nz = eigenvector(a, b, c, d, e, f, lam0)
        normals[v, 0], normals[v, 1], normals[v, 2] = nx, ny, nz
        flat = lam0 <= planarity * lam1 and lam1 >= line_ratio * lam2
        planar[v] = flat and block[0] >= min_support
    return cells, cell, normals, planar


@njit(cache=True)
def segment_adjacency(order, starts, around, seg, num):
    """(S, S) mask of segments occupying neighbouring (26-connected) or the same voxels.

    Args:
        order, starts, around: :func:`voxel_neighbours` over the segment points.
        seg: (M,) segment of each point; num: number of segments.
    """
    m = around.shape[0]
    start, plane, _ = voxel_planes(order, starts, seg, num)
    adj = np.zeros((num, num), np.bool_)
    for v in range(m):
        for j in range(around.shape[1]):
            u = around[v, j]
            if u < 0:
                continue
            for a in range(start[v], start[v + 1]):
                for b in range(start[u], start[u + 1]):
                    adj[plane[a], plane[b]] = True
    return adj
