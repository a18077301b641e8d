"""Scan-line grouping, steps 2-3: neighbouring line segments, seeds and region growing (numba).

Gutmann et al. (2008) as compared by Oßwald et al. (2011), Sec. IV (thresholds in
:class:`perception.planes.scanline.ScanlineConfig`, paper values in brackets):

- Line segments of neighbouring image rows are neighbours where they overlap in column
  range and (ours) their points at the middle column of the overlap are closer than
  ``row_gap_distance`` [not in the paper: 10 cm]; column overlap alone links surfaces
  across a depth jump.
- A seed is three segments in three neighbouring rows (a - b - c, each pair neighbours)
  whose joint plane fit has ``sigma <= seed_factor * sigma_line`` for each of the three
  lines [2]; seeds are tried best (lowest sigma floored at ``sigma_floor``, then most
  points) first.
- A region grows by every neighbouring segment whose RMS distance to the region's plane is
  ``<= grow_factor * sigma_line`` [2.5] and (ours) whose mean signed distance is
  ``<= offset_factor * sigma_line`` [not in the paper: 1], the latter once the region has
  more than its 3 seed lines (whose plane is too uncertain for it). With the plane fixed,
  growth reaches exactly the connected component of passing segments around the seed; the
  plane is then refitted and the component recomputed until at most 1 % of its lines
  change, at most ``max_grow_iterations`` times [ours: 20]. Regions of fewer than
  ``min_plane_lines`` lines [ours: 4] (seeds that did not grow) are kept only afterwards,
  when none of their lines joined a larger region: three parallel scan lines always fit a
  plane, also across an edge. Regions of fewer than ``min_plane_points`` points [ours: 30]
  are dropped.

A segment is its moment vector (:mod:`perception.planes.scanline_fit`), so every test of a
segment against a plane is O(1); the growing loop touches segments, never points. The
seeds are in :mod:`perception.planes.scanline_seeds` (:func:`seeds` re-exported here).
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import distance_sums, njit, plane_of, plane_weights
from perception.planes.scanline_seeds import (  # noqa: F401 - seeds re-exported
    _DROP,
    _FLOORED,
    _by_key,
    _classify,
    _order_floored,
    _seed_sigma,
    _seed_triples,
    seeds,
)


@njit(cache=True, error_model="numpy")
def _first_at_or_after(col, lo, hi, c):
    """First index in [lo, hi) with ``col[i] >= c`` (col strictly ascending there, ``c >=
    col[lo]`` or none), else hi.

    The columns of a segment's points increase by at least 1 per point, so that index is
    at most ``lo + (c - col[lo])``; the search walks down from there (a gap of invalid
    points costs one step each), usually zero or one step instead of a binary search's
    mispredicted halvings (the same index).
    """
    top = min(lo + max(c - col[lo], 0), hi)
    while top > lo and col[top - 1] >= c:
        top -= 1
    return top


@njit(cache=True, error_model="numpy")
def neighbours(st, en, row, col, x, y, z, row_gap_distance):
    """Row neighbours of the line segments (see the module docstring).

    Args:
        st, en: Segment point ranges (ascending, so segments are sorted by row, column).
        row, col: Image row and column per valid point.
        x, y, z: Valid points [m].
        row_gap_distance: :attr:`ScanlineConfig.row_gap_distance` [m].

    Returns:
        (src, dst, down_ptr, nbr, ptr): down edges src -> dst (dst in the next row, sorted
        by src then dst); ``dst[down_ptr[i]:down_ptr[i + 1]]`` are the down neighbours of
        segment i; ``nbr[ptr[i]:ptr[i + 1]]`` all its neighbours (down ones, then up ones,
        each ascending).
    """
    num = len(st)
    gap2 = row_gap_distance * row_gap_distance
    r = np.empty(num, np.int64)
    c0, c1 = np.empty(num, np.int64), np.empty(num, np.int64)
    for i in range(num):
        r[i], c0[i], c1[i] = row[st[i]], col[st[i]], col[en[i] - 1]
    # Segments of row r + 1 start at first_of[...]: walk both rows with one pointer.
    src_l, dst_l = [], []
    j0 = 0
    for i in range(num):
        while j0 < num and (r[j0] < r[i] + 1 or (r[j0] == r[i] + 1 and c1[j0] < c0[i])):
            j0 += 1
        j = j0
        while j < num and r[j] == r[i] + 1 and c0[j] <= c1[i]:
            if c1[j] >= c0[i]:
                mid = (max(c0[i], c0[j]) + min(c1[i], c1[j])) // 2
                ia = min(_first_at_or_after(col, st[i], en[i], mid), en[i] - 1)
                ib = min(_first_at_or_after(col, st[j], en[j], mid), en[j] - 1)
                dx, dy, dz = x[ia] - x[ib], y[ia] - y[ib], z[ia] - z[ib]
                if dx * dx + dy * dy + dz * dz <= gap2:
                    src_l.append(i)
                    dst_l.append(j)
            j += 1
    ne = len(src_l)
    src, dst = np.empty(ne, np.int64), np.empty(ne, np.int64)
    for k in range(ne):
        src[k], dst[k] = src_l[k], dst_l[k]
    down_ptr = np.zeros(num + 1, np.int64)
    deg = np.zeros(num + 1, np.int64)
    for k in range(ne):
        down_ptr[src[k] + 1] += 1
        deg[src[k] + 1] += 1
        deg[dst[k] + 1] += 1
    for i in range(num):
        down_ptr[i + 1] += down_ptr[i]
        deg[i + 1] += deg[i]
    ptr = deg.copy()
    fill = deg[:-1].copy()
    nbr = np.empty(2 * ne, np.int64)
    for k in range(ne):  # down neighbours first (edges sorted by src, then dst) ...
        nbr[fill[src[k]]] = dst[k]
        fill[src[k]] += 1
    for k in range(ne):  # ... then up neighbours (sorted by src)
        nbr[fill[dst[k]]] = src[k]
        fill[dst[k]] += 1
    return src, dst, down_ptr, nbr, ptr


@njit(cache=True, error_model="numpy")
def grow(
    m,
    sigma,
    nbr,
    ptr,
    tri,
    grow_factor,
    offset_factor,
    min_plane_points,
    min_plane_lines,
    max_grow_iterations,
):
    """Region growing from the seeds ``tri`` (best first); see the module docstring.

    The reference form of the growing: :func:`segment` runs :func:`seed_and_grow`, which
    gives the same labels (tests compare the two).

    Args:
        m: Segment moment vectors (S, 10).
        sigma: Segment sigmas (floored) [m].
        nbr, ptr: Neighbour lists (:func:`neighbours`).
        tri: Seed triples (:func:`seeds`).
        grow_factor, offset_factor, min_plane_points, min_plane_lines, max_grow_iterations:
            The :class:`ScanlineConfig` fields of these names.

    Returns:
        (label per segment, -1 for none; number of regions).
    """
    none, nothing = np.empty(0, np.int64), np.empty(0)
    return _grow_seeds(
        m,
        sigma,
        nbr,
        ptr,
        tri,
        np.arange(tri.shape[0]),
        none,
        nothing,
        nothing,
        1.0,
        0.0,
        grow_factor,
        offset_factor,
        min_plane_points,
        min_plane_lines,
        max_grow_iterations,
    )


@njit(cache=True, error_model="numpy")
def seed_and_grow(
    m,
    sigma,
    src,
    dst,
    down_ptr,
    nbr,
    ptr,
    seed_factor,
    sigma_floor,
    grow_factor,
    offset_factor,
    min_plane_points,
    min_plane_lines,
    max_grow_iterations,
):
    """:func:`grow` from :func:`seeds`, in one call: the same labels, with each candidate
    triple tested only when its turn comes with its lines untried, and the seeds whose
    sigma is not floored ordered only when still untried after the floored ones
    (:func:`_grow_seeds` with ``lazy``; on the bench sweeps about 100 of 900-1700).

    Args:
        m, sigma: As :func:`grow`.
        src, dst, down_ptr, nbr, ptr: :func:`neighbours`.
        seed_factor, sigma_floor, grow_factor, offset_factor, min_plane_points,
        min_plane_lines, max_grow_iterations: The :class:`ScanlineConfig` fields.

    Returns:
        (label per segment, -1 for none; number of regions).
    """
    tri, minus_points = _seed_triples(m, src, dst, down_ptr)
    key = np.full(len(tri), sigma_floor)
    by_points, _ = _order_floored(key, minus_points, sigma_floor)  # all: by points, index
    return _grow_seeds(
        m,
        sigma,
        nbr,
        ptr,
        tri,
        by_points,
        np.empty(len(tri), np.int64),
        key,
        minus_points,
        seed_factor,
        sigma_floor,
        grow_factor,
        offset_factor,
        min_plane_points,
        min_plane_lines,
        max_grow_iterations,
        True,
    )


@njit(cache=True, error_model="numpy")
def _grow_seeds(
    m,
    sigma,
    nbr,
    ptr,
    tri,
    first,
    rest,
    key,
    minus_points,
    seed_factor,
    sigma_floor,
    grow_factor,
    offset_factor,
    min_plane_points,
    min_plane_lines,
    max_grow_iterations,
    lazy=False,
):
    """:func:`grow` from the seeds ``tri[first]`` in this order, then those of
    ``tri[rest]`` (``rest`` ascending, overwritten) ordered as :func:`seeds` orders them by
    ``key`` and ``minus_points`` (per row of ``tri``), of which only those whose three lines
    are all untried after the first ones are ordered and tried: a seed with a tried line is
    skipped whenever its turn comes, as lines never become untried (the same regions as
    :func:`grow` on the fully ordered seeds, without ordering the thousand or so seeds the
    first ones already covered). A NaN key in ``rest`` (:func:`_classify`) is computed
    here by :func:`_seed_sigma` (``seed_factor``, ``sigma_floor``),
    and the seed dropped when it fails its limit.

    ``lazy``: ``first`` holds all candidate triples by more points, then by index (the
    order of the floored seeds among themselves); each is classified
    (:func:`_classify`) only when its turn comes with its lines untried: a floored one
    grows, another one goes to ``rest`` (a buffer, filled here) with its key or NaN, a
    failing one is dropped; a triple with a tried line is skipped unclassified, as it
    would be skipped in either phase.
    """
    n_rest = 0
    num_seg = m.shape[0]
    label = np.full(num_seg, -1, np.int64)
    tried = np.zeros(num_seg, np.bool_)
    lim0 = (grow_factor * sigma) ** 2 * m[:, 0]
    lim1 = offset_factor * sigma * m[:, 0]
    mark = np.zeros(num_seg, np.int64)  # == stamp: in the current component
    was = np.zeros(num_seg, np.int64)  # == stamp: in the previous members
    stamp = 0
    members = np.empty(num_seg, np.int64)
    border = np.empty(num_seg, np.int64)
    stack = np.empty(num_seg, np.int64)
    added = np.empty(num_seg, np.int64)
    small = np.empty(num_seg, np.int64)  # members of small regions, concatenated
    small_ptr = np.zeros(num_seg + 1, np.int64)  # each region marks its untried seed lines
    num_small = 0
    msum = np.empty(10)
    w = np.empty((2, 10))
    num = 0
    seq = first
    for phase in range(2):
        if phase == 1:  # the rest: only seeds whose lines are all untried can still grow
            if lazy:  # met untried in the first phase, in index order again
                rest = np.sort(rest[:n_rest])
            nr = 0
            for i in range(len(rest)):
                t = rest[i]
                if not (tried[tri[t, 0]] or tried[tri[t, 1]] or tried[tri[t, 2]]):
                    if np.isnan(key[t]):  # deferred by _classify: now needed
                        key[t] = _seed_sigma(
                            m, sigma, tri[t, 0], tri[t, 1], tri[t, 2], seed_factor, sigma_floor
                        )
                        if np.isnan(key[t]):  # fails its limit: not a seed
                            continue
                    rest[nr] = t
                    nr += 1
            seq = _by_key(rest[:nr], key, minus_points)
        for i_seq in range(len(seq)):
            t = seq[i_seq]
            a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
            if tried[a] or tried[b] or tried[c]:
                continue
            if lazy and phase == 0:  # a floored seed grows now, another one waits
                kind, kt = _classify(m, sigma, a, b, c, seed_factor, sigma_floor)
                if kind != _FLOORED:
                    if kind != _DROP:
                        key[t] = kt
                        rest[n_rest] = t
                        n_rest += 1
                    continue
            members[0], members[1], members[2] = a, b, c
            border[0], border[1], border[2] = a, b, c
            nm, nb = 3, 3
            for k in range(10):
                msum[k] = (m[a, k] + m[b, k]) + m[c, k]
            for _ in range(max_grow_iterations):
                nx, ny, nz, off, _s = plane_of(msum)
                plane_weights(nx, ny, nz, off, w)
                use_offset = nm > 3  # a 3-line seed's plane is too uncertain for it
                # passing(j): a seed line, or a free line within the growth limits.
                ok_all = True
                for i in range(nm):
                    j = members[i]
                    if j != a and j != b and j != c:
                        if label[j] >= 0:
                            ok_all = False
                            break
                        q, s = distance_sums(m, j, w)
                        if q > lim0[j] or (use_offset and abs(s) > lim1[j]):
                            ok_all = False
                            break
                stamp += 1
                if ok_all:  # the region can only grow: continue from its border
                    for i in range(nm):
                        mark[members[i]] = stamp
                    top = nb
                    for i in range(nb):
                        stack[i] = border[i]
                else:  # restart from the seed
                    mark[a], mark[b], mark[c] = stamp, stamp, stamp
                    stack[0], stack[1], stack[2] = a, b, c
                    top = 3
                nb, na = 0, 0
                while top > 0:
                    top -= 1
                    i = stack[top]
                    outside = False
                    for p in range(ptr[i], ptr[i + 1]):
                        j = nbr[p]
                        if mark[j] == stamp:
                            continue
                        passing = label[j] < 0
                        if passing:
                            q, s = distance_sums(m, j, w)
                            passing = q <= lim0[j] and (not use_offset or abs(s) <= lim1[j])
                        if passing:
                            mark[j] = stamp
                            stack[top] = j
                            top += 1
                            added[na] = j
                            na += 1
                        else:
                            outside = True
                    if outside:
                        border[nb] = i
                        nb += 1
                if ok_all:
                    changed = na
                    for i in range(na):
                        members[nm + i] = added[i]
                        for k in range(10):
                            msum[k] += m[added[i], k]
                    nm += na
                else:
                    for i in range(nm):
                        was[members[i]] = stamp
                    common = 0
                    if was[a] == stamp:
                        common += 1
                    if was[b] == stamp:
                        common += 1
                    if was[c] == stamp:
                        common += 1
                    for i in range(na):
                        if was[added[i]] == stamp:
                            common += 1
                    grown = 3 + na
                    changed = grown + nm - 2 * common
                    # The new members ascending: those marked with this stamp, found by a scan
                    # over their index range (a few times the members) instead of a sort.
                    lo, hi = min(a, min(b, c)), max(a, max(b, c))
                    for i in range(na):
                        lo, hi = min(lo, added[i]), max(hi, added[i])
                    nm = 0
                    for j in range(lo, hi + 1):
                        if mark[j] == stamp:
                            members[nm] = j
                            nm += 1
                    for k in range(10):
                        msum[k] = 0.0
                    for i in range(nm):
                        for k in range(10):
                            msum[k] += m[members[i], k]
                # Converged when at most 1 % of the lines changed (boundary lines may flip).
                if changed <= nm // 100:
                    break
            points = 0.0
            for i in range(nm):
                tried[members[i]] = True
                points += m[members[i], 0]
            if points < min_plane_points:
                continue
            if nm >= min_plane_lines:
                for i in range(nm):
                    label[members[i]] = num
                num += 1
            else:
                start = small_ptr[num_small]
                if start + nm > len(small):  # small regions may share lines: grow the buffer
                    bigger = np.empty(2 * len(small) + nm, np.int64)
                    bigger[:start] = small[:start]
                    small = bigger
                for i in range(nm):
                    small[start + i] = members[i]
                num_small += 1
                small_ptr[num_small] = start + nm
    for k in range(num_small):
        free = True
        for i in range(small_ptr[k], small_ptr[k + 1]):
            free = free and label[small[i]] < 0
        if free:
            for i in range(small_ptr[k], small_ptr[k + 1]):
                label[small[i]] = num
            num += 1
    return label, num
