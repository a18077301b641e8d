"""Scan-line grouping, step 4: refinement of the grown regions (numba).

Oßwald et al. (2011), Sec. IV, end the segmentation with a refinement that reassigns lines
and points to better-fitting neighbours, merges co-planar planes and trims the borders; the
paper gives no thresholds for it, so all of these are ours (fields of
:class:`perception.planes.scanline.ScanlineConfig`):

- :func:`merge`: neighbouring regions (sharing a row edge, or pieces of one split scan line
  touching in a row) merge, best-fitting pair first, when their joint plane sigma is
  ``<= merge_factor`` [1.5] times the larger of their sigmas (each floored at
  ``sigma_floor``, 0.1 mm); a merged region keeps the larger sigma, so merges do not
  compound; planes whose normals are more than ``merge_angle_deg`` [11, two-point's merge
  angle] apart never merge.
- :func:`reassign`: each line next to (or in) a region moves to the passing plane (growth
  test of :mod:`perception.planes.scanline_regions`: ``grow_factor`` 2.5, ``offset_factor``
  1) that fits it best, by its mean signed distance (``reassign_by="offset"``) or its RMS
  distance; regions left with fewer than 3 lines are dropped. It runs ``reassign_passes``
  [2] times, each with the planes of :func:`core_moments`: the regions without their
  border lines, those within ``core_band`` [2 cm, two-point's ``border_band``] of a
  neighbouring region's plane at more than ``core_angle_deg`` [11] (regions whose core
  keeps fewer than ``core_min_lines`` [2] lines keep all).
- :func:`refine_points`: points farther than ``trim_factor`` [3] plane sigmas (floored)
  from their plane are trimmed; then, ``border_passes`` [1] times, unlabelled points and
  segment ends take the label of an image neighbour (same row or column, no gap larger
  than ``gap_distance``) whose plane is within that distance and nearer than their own.
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import (
    distance_sums,
    min_eigenvalue,
    njit,
    plane_of,
    plane_weights,
    region_planes,
)
from perception.planes.scanline_sort import argsort_positive


@njit(cache=True, error_model="numpy")
def region_moments(m, label, num):
    """Summed moment vectors (num, 10) of the segments of each region."""
    R = np.zeros((num, 10))
    for i in range(m.shape[0]):
        k = label[i]
        if k >= 0:
            for t in range(10):
                R[k, t] += m[i, t]
    return R


@njit(cache=True, error_model="numpy")
def compact(label):
    """Renumber region labels to 0..R-1 in ascending order; -1 stays -1. Returns (labels, R)."""
    top = -1
    for k in label:
        top = max(top, k)
    new_id = np.full(top + 2, -1, np.int64)
    for k in label:
        if k >= 0:
            new_id[k] = 0
    num = 0
    for k in range(top + 1):
        if new_id[k] == 0:
            new_id[k] = num
            num += 1
    out = np.full(len(label), -1, np.int64)
    for i in range(len(label)):
        if label[i] >= 0:
            out[i] = new_id[label[i]]
    return out, num


@njit(cache=True, error_model="numpy")
def _distinct(codes, bound=0):
    """The distinct values of int64 ``codes`` (< 2**53), ascending.

    With ``bound`` (all codes in ``[0, bound)``) not much larger than the number of codes,
    by marks in a table of ``bound`` flags and one scan (O(bound), no sort); else by a
    sort.
    """
    n = len(codes)
    if 0 < bound <= 32 * n + 8192:
        seen = np.zeros(bound, np.bool_)
        for t in range(n):
            seen[codes[t]] = True
        out = np.empty(n, np.int64)
        k = 0
        for v in range(bound):
            if seen[v]:
                out[k] = v
                k += 1
        return out[:k]
    out = np.empty(len(codes), np.int64)
    k = 0
    for t in argsort_positive(codes.astype(np.float64)):  # codes a * num + b > 0
        if k == 0 or codes[t] != out[k - 1]:
            out[k] = codes[t]
            k += 1
    return out[:k]


@njit(cache=True, error_model="numpy")
def merge(m, label, num, src, dst, st, en, merge_factor, sigma_floor, cos_merge):
    """Merge co-planar neighbouring regions, best-fitting pair first (module docstring).

    Rounds of merges: each round tests every pair of neighbouring regions, then merges the
    passing pairs in order of their joint sigma ratio, each region at most once. The pairs
    are found once from the segment edges (row edges, touching pieces) and then carried
    from round to round with the merged labels, so a round costs O(pairs), not
    O(edges + regions**2).

    Returns:
        (labels per segment, number of regions), compacted.
    """
    label = label.copy()
    R = region_moments(m, label, num)
    sigma = region_planes(R, sigma_floor)[3]
    nc = 0
    codes = np.empty(len(src) + len(st), np.int64)
    for e in range(len(src) + len(st) - 1):
        if e < len(src):
            i, j = src[e], dst[e]
        else:  # pieces of one split scan line that touch
            i = e - len(src)
            j = i + 1
            if en[i] != st[j]:
                continue
        la, lb = label[i], label[j]
        if la >= 0 and lb >= 0 and la != lb:
            codes[nc] = min(la, lb) * num + max(la, lb)
            nc += 1
    pairs = _distinct(codes[:nc], num * num)  # a * num + b, a < b, ascending
    root = np.arange(num)  # region each label has merged into
    mw = np.empty(10)
    # Each region's plane normal, fitted when first needed and again after its moments
    # change (the same fits as one per pair and round, far fewer).
    normal = np.empty((num, 3))
    fresh = np.zeros(num, np.bool_)
    while len(pairs) > 0:
        ratio = np.empty(len(pairs))
        for p in range(len(pairs)):
            a, b = pairs[p] // num, pairs[p] % num
            for t in range(10):
                mw[t] = R[a, t] + R[b, t]
            ratio[p] = np.sqrt(min_eigenvalue(mw)) / max(sigma[a], sigma[b])
            if cos_merge > -1.0:  # planes at an angle never merge
                for k in (a, b):
                    if not fresh[k]:
                        nk = plane_of(R[k])
                        normal[k, 0], normal[k, 1], normal[k, 2] = nk[0], nk[1], nk[2]
                        fresh[k] = True
                dot = normal[a, 0] * normal[b, 0] + normal[a, 1] * normal[b, 1]
                if abs(dot + normal[a, 2] * normal[b, 2]) < cos_merge:
                    ratio[p] = np.inf
        done = np.zeros(num, np.bool_)
        into = np.arange(num)
        merged = False
        for p in argsort_positive(ratio):  # stable: as np.argsort(kind='mergesort')
            if ratio[p] > merge_factor:
                break
            a, b = pairs[p] // num, pairs[p] % num
            if done[a] or done[b]:
                continue
            done[a], done[b] = True, True
            for t in range(10):
                R[a, t] += R[b, t]
            fresh[a] = False
            sigma[a] = max(sigma[a], sigma[b])  # not the joint sigma: merges must not compound
            into[b] = a
            merged = True
        if not merged:
            break
        for k in range(num):
            root[k] = into[root[k]]
        nc = 0
        for p in range(len(pairs)):  # the pairs between the merged regions
            a, b = into[pairs[p] // num], into[pairs[p] % num]
            if a != b:
                codes[nc] = min(a, b) * num + max(a, b)
                nc += 1
        pairs = _distinct(codes[:nc], num * num)
    for i in range(len(label)):
        if label[i] >= 0:
            label[i] = root[label[i]]
    return compact(label)


@njit(cache=True, error_model="numpy")
def core_moments(m, mf, label, num, src, dst, st, en, band, cos_apart, min_lines):
    """Region moments (num, 10) without their border lines (module docstring, core fits).

    A line of region a is a border line when it neighbours (row edge, or touching piece of
    its scan line) a line of region b whose plane is at an angle to a's
    (``|n_a . n_b| < cos_apart``) and its RMS distance to b's plane is ``<= band`` [m]: it
    lies along the crease and fits both planes. A region whose core keeps fewer than
    ``min_lines`` lines keeps all its moments. ``band <= 0``: the plain region moments.
    The planes are fits of the moments ``mf`` (``m`` or their line-mean version); the
    distances are those of the raw moments ``m``; the sums returned are of ``mf``.
    """
    R = region_moments(mf, label, num)
    if band <= 0.0 or num == 0:
        return R
    normals, offsets, _, _ = region_planes(R, 0.0)
    W = np.empty((num, 2, 10))
    for k in range(num):
        plane_weights(normals[k, 0], normals[k, 1], normals[k, 2], offsets[k], W[k])
    num_seg = m.shape[0]
    border = np.zeros(num_seg, np.bool_)
    band2 = band * band
    ne = len(src)
    tot = ne + num_seg
    for e in range(2 * tot):
        f = e if e < tot else e - tot  # not e % tot: an integer division per pair
        if f < ne:
            i, j = src[f], dst[f]
        else:  # pieces of one split scan line that touch
            i = f - ne
            j = i + 1
            if j >= num_seg or en[i] != st[j]:
                continue
        if e >= tot:  # the same pair the other way round
            i, j = j, i
        a, b = label[i], label[j]
        if a < 0 or b < 0 or a == b or border[i]:
            continue
        dot = normals[a, 0] * normals[b, 0] + normals[a, 1] * normals[b, 1]
        dot += normals[a, 2] * normals[b, 2]
        if abs(dot) >= cos_apart:
            continue
        q, _ = distance_sums(m, i, W[b])
        if q <= band2 * m[i, 0]:
            border[i] = True
    C = np.zeros((num, 10))
    lines = np.zeros(num, np.int64)
    for i in range(num_seg):
        k = label[i]
        if k >= 0 and not border[i]:
            lines[k] += 1
            for t in range(10):
                C[k, t] += mf[i, t]
    for k in range(num):
        if lines[k] < min_lines:
            for t in range(10):
                C[k, t] = R[k, t]
    return C


@njit(cache=True, error_model="numpy")
def reassign(m, sigma, label, num, src, dst, grow_factor, offset_factor, R, by_offset):
    """Move each line next to (or in) a region to the passing plane that fits it best.

    Candidates are, in this order, (src, region of dst) and (dst, region of src) over the row
    edges, then (line, own region); the smallest sum of squared distances wins (with
    ``by_offset``: the smallest absolute mean signed distance), the first candidate on
    ties. Lines without a passing candidate keep their label. Regions left with fewer than
    3 lines are dropped. The planes are the fits of the moments ``R``
    (num, 10): :func:`region_moments`, or :func:`core_moments`.

    Returns:
        (labels per segment, number of regions), compacted.
    """
    if num == 0:
        return label.copy(), num
    normals, offsets, _, _ = region_planes(R, 0.0)
    W = np.empty((num, 2, 10))
    for k in range(num):
        plane_weights(normals[k, 0], normals[k, 1], normals[k, 2], offsets[k], W[k])
    num_seg = m.shape[0]
    best = np.full(num_seg, np.inf)
    new = label.copy()
    tried = np.full(num_seg, -1, np.int64)  # region each line was last scored against
    ne = len(src)
    for c in range(2 * ne + num_seg):
        if c < ne:
            i, k = src[c], label[dst[c]]
        elif c < 2 * ne:
            i, k = dst[c - ne], label[src[c - ne]]
        else:
            i = c - 2 * ne
            k = label[i]
        if k < 0 or k == tried[i]:
            continue  # (i, k) again: the same score, which best[i] already ruled on
        tried[i] = k
        q, s = distance_sums(m, i, W[k])
        n = m[i, 0]
        lim = grow_factor * sigma[i]
        score = abs(s) if by_offset else q
        if q <= lim * lim * n and abs(s) <= offset_factor * sigma[i] * n and score < best[i]:
            best[i], new[i] = score, k
    lines = np.zeros(num, np.int64)
    for i in range(num_seg):
        if new[i] >= 0:
            lines[new[i]] += 1
    for i in range(num_seg):
        if new[i] >= 0 and lines[new[i]] < 3:
            new[i] = -1
    return compact(new)


@njit(cache=True, error_model="numpy")
def refine_points(
    x, y, z, idx, col, cols, where, st, en, m, label, num, trim_factor, sigma_floor, gap, passes, mf
):
    """Per-valid-point labels (-1: none): trim far points, then grow plane borders.

    Each border pass reads the labels of the previous one (Jacobi style) and writes only
    the points whose label or distance changes, from a list of changes, instead of copying
    all the labels and distances twice per pass.

    Args:
        x, y, z: Valid points [m]; ``idx`` their row-major image index, ``col`` their column.
        cols: Image width [px].
        where: The valid point at each cloud index, -1 for none (at least ``idx[-1] + 1``
            entries; from :func:`perception.planes.scanline_lines.valid_centred`).
        st, en, m, label, num: Segments, their moments and region labels.
        mf: The moments the planes are fitted to (``m`` or their line-mean version).
        trim_factor, sigma_floor, gap, passes: ``trim_factor``, ``sigma_floor``,
            ``gap_distance`` [m] and ``border_passes`` of the config.
    """
    npts = len(x)
    lab = np.full(npts, -1, np.int64)
    if num == 0:
        return lab
    normals, offsets, _, floored = region_planes(region_moments(mf, label, num), sigma_floor)
    R = region_moments(m, label, num)
    w = np.empty((2, 10))
    for k in range(num):  # sigma: RMS distance of the region's points to its (mf) plane
        plane_weights(normals[k, 0], normals[k, 1], normals[k, 2], offsets[k], w)
        q = 0.0
        for t in range(10):
            q += w[0, t] * R[k, t]
        floored[k] = max(np.sqrt(max(q, 0.0) / R[k, 0]), sigma_floor)
    thr = trim_factor * floored
    dist = np.full(npts, np.inf)
    is_end = np.zeros(npts, np.bool_)
    for i in range(len(st)):
        k = label[i]
        if k < 0:
            continue
        nx, ny, nz, off = normals[k, 0], normals[k, 1], normals[k, 2], offsets[k]
        # Views of the segment indexed from 0: no negative-index wraparound code.
        s0, s1 = st[i], en[i]
        xs, ys, zs, ls, ds = x[s0:s1], y[s0:s1], z[s0:s1], lab[s0:s1], dist[s0:s1]
        tk = thr[k]
        # Branch-free (each point is in one segment: the else values are the initial
        # ones), so that the loop compiles to SIMD code.
        for p in range(s1 - s0):
            d = abs(xs[p] * nx + ys[p] * ny + zs[p] * nz - off)
            keep = d <= tk
            ls[p] = k if keep else -1
            ds[p] = d if keep else np.inf
        is_end[st[i]], is_end[en[i] - 1] = True, True
    gap2 = gap * gap
    nw = len(where)
    chg_p = np.empty(npts, np.int64)
    chg_k = np.empty(npts, np.int64)
    chg_d = np.empty(npts)
    for _ in range(passes):
        nc = 0
        for p in range(npts):
            if lab[p] >= 0 and not is_end[p]:
                continue
            bk, bd = lab[p], dist[p]
            changed = False
            for o in range(4):
                if o < 2:  # same row: the previous / next valid point, if adjacent
                    nb = p + 1 if o == 0 else p - 1
                    if nb < 0 or nb >= npts or idx[nb] != idx[p] + (1 if o == 0 else -1):
                        continue
                    if not (0 <= col[p] + (1 if o == 0 else -1) < cols):
                        continue
                else:
                    qi = idx[p] + (cols if o == 2 else -cols)
                    if qi < 0 or qi >= nw:
                        continue
                    nb = where[np.uint64(qi)]
                    if nb < 0:
                        continue
                nu = np.uint64(nb)  # >= 0 here: no wraparound code in the loads
                k = lab[nu]
                if k < 0 or k == bk:
                    continue
                dx, dy, dz = x[p] - x[nu], y[p] - y[nu], z[p] - z[nu]
                if dx * dx + dy * dy + dz * dz > gap2:
                    continue
                d = abs(
                    x[p] * normals[k, 0] + y[p] * normals[k, 1] + z[p] * normals[k, 2] - offsets[k]
                )
                if d <= thr[k] and d < bd:
                    bk, bd = k, d
                    changed = True
            if changed:
                chg_p[nc], chg_k[nc], chg_d[nc] = p, bk, bd
                nc += 1
        for c in range(nc):
            lab[chg_p[c]], dist[chg_p[c]] = chg_k[c], chg_d[c]
    return lab
