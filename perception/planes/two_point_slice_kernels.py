"""Compiled (numba) slicing passes of ``two_point``: same results, less Python.

Step 3 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann, Hornung and
Bennewitz, Humanoids 2011, Sec. V-B: slices perpendicular to a main direction) as
:mod:`~perception.planes.two_point_slicing` describes it, one kernel per pass
(:func:`slice_pass`): the local-orientation veto, slices centred on histogram peaks
(:func:`slice_labels`), in-plane grid cells sorted by an LSD radix sort
(:mod:`~perception.planes.two_point_sort_kernels`), then the clusters and their robust
fits (:func:`~perception.planes.two_point_fit_kernels.cluster_fits`: clusters of at least
20 points, the eigenvalue test). The labels equal those of the numpy formulation they
replaced (component numbering, tie-breaks and summation order kept). No thresholds live
here; callers pass theirs (values on
:class:`~perception.planes.two_point_config.TwoPointConfig`).

Kernels are compiled on first use and cached on disk (``cache=True``): the first call of a
process loads them (about 0.5 s) or, without a cache, compiles them (tens of seconds of
CPU on a loaded 2-core machine); that is not per-frame time. All are single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.planes.two_point_fit_kernels import cluster_fits
from perception.planes.two_point_sort_kernels import radix_argsort


@njit(cache=True)
def pick_centres(cand: np.ndarray, num_bins: int, half: int) -> np.ndarray:
    """Greedy non-maximum suppression of histogram bins in the given order.

    Args:
        cand: Candidate bins, best first.
        num_bins: Histogram length.
        half: Half a slice in bins; a picked bin blocks the ``2 * half`` bins either side.

    Returns:
        The picked bins, in picking order.
    """
    taken = np.zeros(num_bins, np.bool_)
    out = np.empty(len(cand), np.int64)
    m = 0
    for c in cand:
        if not taken[c]:
            out[m] = c
            m += 1
            taken[max(0, c - 2 * half) : c + 2 * half + 1] = True
    return out[:m]


@njit(cache=True)
def slice_labels(heights: np.ndarray, b: float, t: float, min_cluster_size: int):
    """Slice index per point, slices centred on sharp histogram peaks (``_slices``).

    Args:
        heights: (N,) projections ``n . p`` [m].
        b: Histogram bin [m]; t: slice thickness [m].
        min_cluster_size: Fewest points in a window of one thickness around a centre.

    Returns:
        (labels (N,) int64, -1 for points in no slice; centres [m] ascending).
    """
    n = len(heights)
    labels = np.full(n, -1, np.int64)
    if n == 0:
        return labels, np.zeros(0)
    lo = heights.min() - 0.5 * b
    binned = ((heights - lo) / b).astype(np.int64)
    nbins = binned.max() + 1
    hist = np.zeros(nbins, np.int64)
    for v in binned:
        hist[v] += 1
    half = max(0, int(round(0.5 * t / b)))
    csum = np.zeros(nbins + 1, np.int64)
    for j in range(nbins):
        csum[j + 1] = csum[j] + hist[j]
    cand = np.empty(nbins, np.int64)
    key = np.empty(nbins, np.int64)
    m = 0
    for j in range(nbins):
        window = csum[min(j + half + 1, nbins)] - csum[max(j - half, 0)]
        if window >= min_cluster_size:
            near = csum[min(j + 2, nbins)] - csum[max(j - 1, 0)]
            cand[m] = j
            key[m] = -(near * (n + 1) + hist[j])  # most near, then most in the bin
            m += 1
    cand = cand[:m][np.argsort(key[:m], kind="mergesort")]  # stable: ties by bin
    picked = pick_centres(cand, nbins, half)
    if len(picked) == 0:
        return labels, np.zeros(0)
    picked = np.sort(picked)
    centres = lo + (picked + 0.5) * b
    k = len(centres)
    # np.searchsorted(centres, h) per point from its bin: the centres of lower bins lie
    # below h and those of higher bins above it (by half a bin at least), so only the
    # centre of h's own bin needs a comparison.
    below = np.zeros(nbins + 1, np.int64)
    own = np.full(nbins, -1, np.int64)
    for q in range(k):
        below[picked[q] + 1] += 1
        own[picked[q]] = q
    for j in range(nbins):
        below[j + 1] += below[j]
    for i in range(n):
        h = heights[i]
        if k == 1:
            p = 0
        else:
            j = binned[i]
            pos = below[j]
            if own[j] >= 0 and centres[own[j]] < h:
                pos += 1
            p = min(max(pos, 1), k - 1)
            if h - centres[p - 1] < centres[p] - h:
                p -= 1
        if abs(h - centres[p]) <= 0.5 * t:
            labels[i] = p
    return labels, centres


@njit(cache=True)
def slice_pass(
    points,
    cand,
    local_normals,
    planar,
    cos_local,
    n,
    basis,
    cell,
    min_cluster_size,
    max_ratio,
    hist_bin,
    thickness,
    trim_sigmas,
    trim_floor,
    mad_to_sigma,
    median_bins,
    cos_dev,
    max_var,
):
    """One slicing pass along ``n`` over the points ``cand`` (``direction_segments``).

    The local-orientation veto (``|local normal . n| >= cos_local`` or not planar),
    heights along ``n``, :func:`slice_labels`, in-plane coordinates in ``basis`` (3, 2),
    the grid cells of ``cell`` and :func:`cluster_fits`.

    Returns:
        As :func:`cluster_fits`, with ``members`` indices into ``points``.
    """
    n0, n1, n2 = n[0], n[1], n[2]
    keep = np.empty(len(cand), np.int64)
    k = 0
    for t in range(len(cand)):
        i = cand[t]
        if planar[i]:
            dot = local_normals[i, 0] * n0 + local_normals[i, 1] * n1 + local_normals[i, 2] * n2
            if abs(dot) < cos_local:
                continue
        keep[k] = i
        k += 1
    keep = keep[:k]
    heights = np.empty(k)
    for t in range(k):
        i = keep[t]
        heights[t] = points[i, 0] * n0 + points[i, 1] * n1 + points[i, 2] * n2
    slices, centres = slice_labels(heights, hist_bin, thickness, min_cluster_size)
    inside = np.flatnonzero(slices >= 0)
    empty = np.zeros((0, 3))
    if len(inside) < min_cluster_size:
        return inside[:0], np.zeros(1, np.int64), empty, empty, empty, np.zeros(0)
    m = len(inside)
    sel = keep[inside]
    chosen = np.empty((m, 3))
    coords = np.empty((m, 2))
    local_height = np.empty(m)
    sl = slices[inside]
    for t in range(m):
        i = sel[t]
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        chosen[t, 0], chosen[t, 1], chosen[t, 2] = x, y, z
        coords[t, 0] = x * basis[0, 0] + y * basis[1, 0] + z * basis[2, 0]
        coords[t, 1] = x * basis[0, 1] + y * basis[1, 1] + z * basis[2, 1]
        local_height[t] = heights[inside[t]] - centres[sl[t]] + 0.5 * thickness
    ij = np.empty((m, 2), np.int64)
    for t in range(m):
        ij[t, 0] = int(np.floor(coords[t, 0] / cell))
        ij[t, 1] = int(np.floor(coords[t, 1] / cell))
    lo0, lo1 = ij[:, 0].min() - 1, ij[:, 1].min() - 1
    d0 = ij[:, 0].max() - lo0 + 2
    d1 = ij[:, 1].max() - lo1 + 2
    keys = np.empty(m, np.int64)
    for t in range(m):
        keys[t] = (sl[t] * d0 + ij[t, 0] - lo0) * d1 + ij[t, 1] - lo1
    members, bounds, normals, means, eigvals, sigmas = cluster_fits(
        chosen,
        coords,
        keys,
        d1,
        radix_argsort(keys),
        local_height,
        n,
        min_cluster_size,
        max_ratio,
        hist_bin,
        thickness,
        trim_sigmas,
        trim_floor,
        mad_to_sigma,
        median_bins,
        cos_dev,
        max_var,
    )
    return sel[members], bounds, normals, means, eigvals, sigmas
