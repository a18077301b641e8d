"""Compiled (numba) loops of the ``two_point`` slicing passes: same results, less Python.

Steps 3-5 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann, Hornung and
Bennewitz, Humanoids 2011, Sec. V-B: slices along a main direction, clusters of at least
20 points, the eigenvalue test) as :mod:`~perception.planes.two_point_slicing` describes
them, one kernel per pass (:func:`slice_pass`): the local-orientation veto, slices centred
on histogram peaks, 8-connected grid components (cells sorted by an LSD radix sort), the
in-slice strip test, the robust fits from the height mode (3x3 eigenvalues by Newton's
method, :mod:`~perception.planes.scanline_fit`) and the rejection tests. The labels equal
those of the numpy formulation they replaced (component numbering, tie-breaks and
summation order kept). No thresholds live here; callers pass theirs (values on
:class:`~perception.planes.two_point_config.TwoPointConfig`).

Kernels are compiled on first use and cached on disk (``cache=True``): the first call of a
process loads them (about 0.5 s) or, without a cache, compiles them (tens of seconds of
CPU on a loaded 2-core machine); that is not per-frame time. All are single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.planes.scanline_fit import eigenvector, largest_eigenvalue, smallest_eigenvalue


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
        order: (N,) a stable argsort of ``keys`` (:func:`radix_argsort`).

    Returns:
        (N,) component index per point; components are numbered in the order of their
        smallest cell key (as ``scipy.sparse.csgraph.connected_components`` numbers the
        cells' graph).
    """
    n = len(keys)
    cells = np.empty(n, np.int64)
    cell_of = np.empty(n, np.int64)
    m = 0
    for t in range(n):
        k = keys[order[t]]
        if m == 0 or cells[m - 1] != k:
            cells[m] = k
            m += 1
        cell_of[order[t]] = m - 1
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
def group_moments(pts: np.ndarray, group: np.ndarray, mask: np.ndarray, num: int):
    """Counts, means and covariances of the masked points of each group.

    The sums run in point order, as ``np.bincount`` with weights does, so the results equal
    the bincount formulation bit for bit.

    Args:
        pts: (N, 3) points [m].
        group: (N,) group index in [0, num).
        mask: (N,) which points count.
        num: Number of groups.

    Returns:
        (counts (G,), means (G, 3) [m], covariances (G, 3, 3) [m^2]); empty groups get
        zeros.
    """
    counts = np.zeros(num)
    sums = np.zeros((num, 3))
    prods = np.zeros((num, 6))
    for i in range(len(group)):
        if not mask[i]:
            continue
        g = group[i]
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        counts[g] += 1.0
        sums[g, 0] += x
        sums[g, 1] += y
        sums[g, 2] += z
        prods[g, 0] += x * x
        prods[g, 1] += x * y
        prods[g, 2] += x * z
        prods[g, 3] += y * y
        prods[g, 4] += y * z
        prods[g, 5] += z * z
    mean = np.empty((num, 3))
    cov = np.empty((num, 3, 3))
    for g in range(num):
        w = max(counts[g], 1.0)
        for a in range(3):
            mean[g, a] = sums[g, a] / w
        k = 0
        for a in range(3):
            for b in range(a, 3):
                v = prods[g, k] / w - mean[g, a] * mean[g, b]
                cov[g, a, b] = v
                cov[g, b, a] = v
                k += 1
    return counts, mean, cov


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
def _medians(values, group, mask, num, cap, bins):
    """Per-group median of the masked non-negative ``values`` from a histogram (bins of
    ``cap / bins``, an overflow bin returned as ``cap``), as ``group_medians``."""
    hist = np.zeros((num, bins + 1), np.int64)
    scale = bins / cap
    for i in range(len(values)):
        if mask[i]:
            hist[group[i], min(int(values[i] * scale), bins)] += 1
    out = np.empty(num)
    for g in range(num):
        total = 0
        for q in range(bins + 1):
            total += hist[g, q]
        half = 0.5 * total
        cum, k = 0, 0
        for q in range(bins + 1):
            cum += hist[g, q]
            if cum >= half:
                k = q
                break
        out[g] = min((k + 0.5) * (cap / bins), cap)
    return out


@njit(cache=True)
def group_planes(pts, group, mask, num):
    """Counts, means, unit normals and ascending clipped eigenvalues per group (Newton
    eigenvalues of :mod:`~perception.planes.scanline_fit`)."""
    counts, mean, cov = group_moments(pts, group, mask, num)
    normals = np.empty((num, 3))
    eigvals = np.empty((num, 3))
    for g in range(num):
        a, b, c = cov[g, 0, 0], cov[g, 0, 1], cov[g, 0, 2]
        d, e, f = cov[g, 1, 1], cov[g, 1, 2], cov[g, 2, 2]
        lam0 = smallest_eigenvalue(a, b, c, d, e, f)
        lam2 = largest_eigenvalue(a, b, c, d, e, f)
        normals[g, 0], normals[g, 1], normals[g, 2] = eigenvector(a, b, c, d, e, f, lam0)
        eigvals[g, 0] = max(lam0, 0.0)
        eigvals[g, 1] = max(a + d + f - lam0 - lam2, 0.0)
        eigvals[g, 2] = max(lam2, 0.0)
    return counts, mean, normals, eigvals


@njit(cache=True)
def _plane_distances(pts, group, mean, normals):
    out = np.empty(len(group))
    for i in range(len(group)):
        g = group[i]
        out[i] = (
            (pts[i, 0] - mean[g, 0]) * normals[g, 0]
            + (pts[i, 1] - mean[g, 1]) * normals[g, 1]
            + (pts[i, 2] - mean[g, 2]) * normals[g, 2]
        )
    return out


@njit(cache=True)
def cluster_fits(
    chosen,
    coords,
    keys,
    row,
    order,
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
):
    """Clusters of the sliced points, their robust plane fits and the accepted segments.

    The loop form of ``two_point_slicing.direction_segments`` after slicing: 8-connected grid
    components per slice, strips dropped by their in-slice covariance,
    the robust fit from the height mode (``hist_bin``) and two trimmed total-least-squares
    refits, and the rejection tests (size, eigenvalue ratio, normal deviation, spread).

    Args:
        chosen: (N, 3) sliced points [m]; coords: (N, 2) their in-plane coordinates [m].
        keys, row, order: grid cells of the points (:func:`grid_component_labels`).
        local_height: (N,) height above the slice bottom [m].
        n: (3,) unit slicing direction.
        Thresholds as in :class:`~perception.planes.two_point_config.TwoPointConfig`;
        mad_to_sigma, median_bins: constants of ``two_point_slicing``; cos_dev: cosine
        of ``max_normal_deviation_deg``; max_var: ``(max_rms_fraction * thickness)^2``.

    Returns:
        (members: positions into ``chosen`` of the accepted segments' points, grouped by
        segment in order, point order kept within each; bounds (S + 1,); normals (S, 3);
        means (S, 3); eigenvalues (S, 3); sigmas (S,)).
    """
    npts = len(chosen)
    comp = grid_component_labels(keys, row, order)
    nc = comp.max() + 1
    cnt = np.zeros(nc)
    su, sv, suu, svv, suv = np.zeros(nc), np.zeros(nc), np.zeros(nc), np.zeros(nc), np.zeros(nc)
    for i in range(npts):
        c = comp[i]
        u, v = coords[i, 0], coords[i, 1]
        cnt[c] += 1.0
        su[c] += u
        sv[c] += v
        suu[c] += u**2
        svv[c] += v**2
        suv[c] += u * v
    rank = np.full(nc, -1, np.int64)
    num = 0
    for c in range(nc):
        mu, mv = su[c] / cnt[c], sv[c] / cnt[c]
        cuu = suu[c] / cnt[c] - mu**2
        cvv = svv[c] / cnt[c] - mv**2
        cuv = suv[c] / cnt[c] - mu * mv
        half_tr = 0.5 * (cuu + cvv)
        root = np.sqrt(max(half_tr**2 - (cuu * cvv - cuv**2), 0.0))
        wide = half_tr + root <= max_ratio * max(half_tr - root, 1e-12)
        if cnt[c] >= min_cluster_size and wide:
            rank[c] = num
            num += 1
    picked = np.flatnonzero(rank[comp] >= 0)
    empty = np.zeros((0, 3))
    if num == 0:
        return picked[:0], np.zeros(1, np.int64), empty, empty, empty, np.zeros(0)
    gcomp = rank[comp[picked]]
    pts = chosen[picked]
    local = local_height[picked]
    m = len(picked)
    # Robust fits (mode of the heights, then two trimmed refits).
    nb = int(np.ceil(thickness / hist_bin)) + 1
    hb = np.empty(m, np.int64)
    hist = np.zeros((num, nb), np.int64)
    for i in range(m):
        hb[i] = min(int(local[i] / hist_bin), nb - 1)
        hist[gcomp[i], hb[i]] += 1
    mode_bin = np.empty(num, np.int64)
    for g in range(num):
        mode_bin[g] = np.argmax(hist[g])
    msum, mcnt = np.zeros(num), np.zeros(num)
    for i in range(m):
        g = gcomp[i]
        if hb[i] == mode_bin[g]:
            msum[g] += local[i]
            mcnt[g] += 1.0
    cap = 0.5 * thickness
    resid = np.empty(m)
    for i in range(m):
        g = gcomp[i]
        resid[i] = abs(local[i] - msum[g] / max(mcnt[g], 1.0))
    everyone = np.ones(m, np.bool_)
    sigma = mad_to_sigma * _medians(resid, gcomp, everyone, num, cap, median_bins)
    mask = np.empty(m, np.bool_)
    for i in range(m):
        mask[i] = resid[i] <= max(trim_sigmas * sigma[gcomp[i]], trim_floor)
    for _ in range(2):
        counts, mean, normals, eigvals = group_planes(pts, gcomp, mask, num)
        resid = np.abs(_plane_distances(pts, gcomp, mean, normals))
        sigma = mad_to_sigma * _medians(resid, gcomp, mask, num, cap, median_bins)
        for i in range(m):
            mask[i] = resid[i] <= max(trim_sigmas * sigma[gcomp[i]], trim_floor)
    counts, mean, normals, eigvals = group_planes(pts, gcomp, mask, num)
    ok = np.empty(num, np.bool_)
    seg_of = np.full(num, -1, np.int64)
    ns = 0
    for g in range(num):
        centred = mode_bin[g] > 0 and mode_bin[g] < nb - 2
        dot = normals[g, 0] * n[0] + normals[g, 1] * n[1] + normals[g, 2] * n[2]
        ok[g] = (
            centred
            and counts[g] >= min_cluster_size
            and eigvals[g, 2] <= max_ratio * max(eigvals[g, 1], 1e-12)
            and abs(dot) >= cos_dev
            and eigvals[g, 0] <= max_var
        )
        if ok[g]:
            seg_of[g] = ns
            ns += 1
    bounds = np.zeros(ns + 1, np.int64)
    for i in range(m):
        s = seg_of[gcomp[i]]
        if mask[i] and s >= 0:
            bounds[s + 1] += 1
    for s in range(ns):
        bounds[s + 1] += bounds[s]
    fill = bounds[:-1].copy()
    members = np.empty(bounds[ns], np.int64)
    for i in range(m):
        s = seg_of[gcomp[i]]
        if mask[i] and s >= 0:
            members[fill[s]] = picked[i]
            fill[s] += 1
    sel = np.flatnonzero(ok)
    return members, bounds, normals[sel], mean[sel], eigvals[sel], sigma[sel]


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
