"""Compiled (numba) plane fits of the ``two_point`` clusters: moments, robust fits, tests.

Steps 4-5 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann, Hornung and
Bennewitz, Humanoids 2011, Sec. V-B): clusters of at least 20 points (paper's value) per
slice are plane segments, and thin long ones are rejected by their covariance
eigenvalues (``lambda3 > max_eigenvalue_ratio * lambda2``; the paper gives no ratio, ours
is 100). :func:`cluster_fits` is the part of a slicing pass after the slice labels: the
8-connected grid components (:mod:`~perception.planes.two_point_grid_kernels`), the
in-slice strip test, the robust fits from the height mode (3x3 eigenvalues by Newton's
method, :mod:`~perception.planes.scanline_fit`) and the rejection tests, as
:mod:`~perception.planes.two_point_slicing` describes them; :func:`group_planes` fits many
point groups at once from their moments. The results equal those of the numpy
formulation they replaced (component numbering, tie-breaks and summation order kept). No
thresholds live here; callers pass theirs (values on
:class:`~perception.planes.two_point_config.TwoPointConfig`).

Compiled on first use and cached on disk (``cache=True``); single-threaded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.planes.scanline_fit import eigenvector, largest_eigenvalue, smallest_eigenvalue
from perception.planes.two_point_grid_kernels import grid_component_labels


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
def trimmed_planes(
    pts, group, allowed, mask, num, iterations, trim_sigmas, trim_floor, mad_to_sigma, cap, bins
):
    """Total-least-squares planes per group, refit ``iterations`` times to the points within
    ``trim_sigmas`` robust sigmas of the last fit.

    Each round fits the masked points (:func:`group_planes`), takes the robust sigma of
    their plane distances (``mad_to_sigma`` x their median, from a histogram of ``bins``
    bins up to ``cap``, :func:`_medians`) and masks the ``allowed`` points of the group
    within ``max(trim_sigmas * sigma, trim_floor)`` [m]; the final fit is of the last mask.

    Args:
        pts: (N, 3) points [m], best centred; group: (N,) in [0, num).
        allowed: (N,) points that may take part in any fit.
        mask: (N,) points of the first fit; updated in place to the last mask.
        num: Number of groups; iterations: trimmed refits (>= 0).

    Returns:
        As :func:`group_planes`, plus the sigmas (G,) [m] of the last round (zeros
        without rounds).
    """
    sigma = np.zeros(num)
    for _ in range(iterations):
        counts, mean, normals, eigvals = group_planes(pts, group, mask, num)
        resid = np.abs(_plane_distances(pts, group, mean, normals))
        sigma = mad_to_sigma * _medians(resid, group, mask, num, cap, bins)
        for i in range(len(group)):
            mask[i] = allowed[i] and resid[i] <= max(trim_sigmas * sigma[group[i]], trim_floor)
    counts, mean, normals, eigvals = group_planes(pts, group, mask, num)
    return counts, mean, normals, eigvals, sigma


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
    counts, mean, normals, eigvals, sigma = trimmed_planes(
        pts, gcomp, everyone, mask, num, 2, trim_sigmas, trim_floor, mad_to_sigma, cap, median_bins
    )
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
