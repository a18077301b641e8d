"""Scan-line grouping, step 2: the seeds of region growing, three line segments (numba).

Gutmann et al. (2008) as compared by Oßwald et al. (2011), Sec. IV (thresholds in
:class:`perception.planes.scanline.ScanlineConfig`, paper values in brackets): a seed is
three segments in three neighbouring rows (a - b - c, each pair neighbours) whose joint
plane fit has ``sigma <= seed_factor * sigma_line`` for each of the three lines [2]; seeds
are tried best (lowest sigma floored at ``sigma_floor``, then most points) first.
:func:`seeds` lists them all in that order; :func:`_classify` tests one triple (for the
lazy seeding of :func:`perception.planes.scanline_regions.seed_and_grow`).
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import covariance, njit, smallest_eigenvalue
from perception.planes.scanline_sort import argsort_positive


def seeds(m, sigma, src, dst, down_ptr, seed_factor, sigma_floor):
    """Seed triples (K, 3) a - b - c in three neighbouring rows, best first.

    Kept when the joint plane sigma of the three lines is ``<= seed_factor`` times each
    line's sigma; ordered by the joint sigma floored at ``sigma_floor``, then by more
    points, then by enumeration order (edges a -> b, then b -> c, ascending).

    The reference form: :func:`~perception.planes.scanline_regions.seed_and_grow` tests
    the same triples lazily, as their turn comes (tests compare the two).
    """
    tri, key, minus_points = _seed_candidates(
        m, sigma, src, dst, down_ptr, seed_factor, sigma_floor
    )
    return _ordered(tri, key, minus_points, sigma_floor)


@njit(cache=True, error_model="numpy")
def _ordered(tri, key, minus_points, sigma_floor):
    """The seeds ``tri`` best first: the floored ones (:func:`_order_floored`), then the
    others by key, then by more points, then by index (the order of ``np.lexsort``): one
    stable sort by key, then an insertion sort by points within runs of equal keys (rare:
    keys are sigmas)."""
    floored, rest = _order_floored(key, minus_points, sigma_floor)
    rest = _by_key(rest, key, minus_points)
    nr = len(rest)
    out = np.empty((tri.shape[0], 3), np.int64)
    nf = len(floored)
    for i in range(nf):
        out[i, 0], out[i, 1], out[i, 2] = tri[floored[i], 0], tri[floored[i], 1], tri[floored[i], 2]
    for i in range(nr):
        j = rest[i]
        out[nf + i, 0], out[nf + i, 1], out[nf + i, 2] = tri[j, 0], tri[j, 1], tri[j, 2]
    return out


@njit(cache=True, error_model="numpy")
def _by_key(rest, key, minus_points):
    """The seeds ``rest`` (ascending) by key, then by more points, then by index (the order
    of ``np.lexsort``): one stable sort by key, then an insertion sort by points within runs
    of equal keys (rare: keys are sigmas)."""
    nr = len(rest)
    rest = rest[argsort_positive(key[rest])]  # keys are sigmas > sigma_floor > 0
    for i in range(1, nr):
        j = i
        while (
            j > 0
            and key[rest[j - 1]] == key[rest[j]]
            and minus_points[rest[j - 1]] > minus_points[rest[j]]
        ):
            rest[j - 1], rest[j] = rest[j], rest[j - 1]
            j -= 1
    return rest


@njit(cache=True, error_model="numpy")
def _order_floored(key, minus_points, sigma_floor):
    """Seeds whose sigma is floored (all keys equal: first), by more points then index, in
    O(K) by a counting sort; and the other seeds' indices (ascending) for a lexsort."""
    num = len(key)
    top = 0
    nf = 0
    for i in range(num):
        if key[i] == sigma_floor:
            top = max(top, int(-minus_points[i]))
            nf += 1
    count = np.zeros(top + 2, np.int64)
    for i in range(num):
        if key[i] == sigma_floor:
            count[top - int(-minus_points[i]) + 1] += 1
    for v in range(top + 1):
        count[v + 1] += count[v]
    floored = np.empty(nf, np.int64)
    rest = np.empty(num - nf, np.int64)
    r = 0
    for i in range(num):
        if key[i] == sigma_floor:
            slot = top - int(-minus_points[i])
            floored[count[slot]] = i
            count[slot] += 1
        else:
            rest[r] = i
            r += 1
    return floored, rest


@njit(cache=True, error_model="numpy")
def _positive_definite(a, b, c, d, e, f, tau):
    """Whether the symmetric [[a, b, c], [b, d, e], [c, e, f]] - tau I is positive definite,
    i.e. its smallest eigenvalue exceeds ``tau`` (all pivots of its LDL^T positive:
    Sylvester's criterion), at the cost of two divisions instead of eigenvalue iterations."""
    d1 = a - tau
    if not d1 > 0.0:
        return False
    m11 = (d - tau) - b * b / d1
    if not m11 > 0.0:
        return False
    m12 = e - b * c / d1
    m22 = (f - tau) - c * c / d1
    return m22 - m12 * m12 / m11 > 0.0


@njit(cache=True, error_model="numpy")
def _seed_candidates(m, sigma, src, dst, down_ptr, seed_factor, sigma_floor):
    """Seed triples (K, 3), their floored sigmas [m] and minus their point counts, in
    enumeration order (see :func:`seeds`)."""
    cnt = 0
    for k in range(len(src)):
        b = dst[k]
        cnt += down_ptr[b + 1] - down_ptr[b]
    tri = np.empty((cnt, 3), np.int64)
    key = np.empty(cnt)
    npts = np.empty(cnt)
    mw = np.empty(10)
    out = 0
    floor2 = sigma_floor * sigma_floor
    for k in range(len(src)):
        a, b = src[k], dst[k]
        for q in range(down_ptr[b], down_ptr[b + 1]):
            c = dst[q]
            for t in range(10):
                mw[t] = (m[a, t] + m[b, t]) + m[c, t]
            limit = seed_factor * min(sigma[a], min(sigma[b], sigma[c]))
            ca, cb, cc, cd, ce, cf, _, _, _ = covariance(mw)
            if limit >= sigma_floor and not _positive_definite(ca, cb, cc, cd, ce, cf, floor2):
                # sigma < sigma_floor: passes (limit >= floor) with the floored key, no
                # eigenvalue iterations needed.
                s = 0.0
            else:
                s = np.sqrt(max(smallest_eigenvalue(ca, cb, cc, cd, ce, cf), 0.0))
            if s <= limit:
                tri[out, 0], tri[out, 1], tri[out, 2] = a, b, c
                key[out], npts[out] = max(s, sigma_floor), -mw[0]
                out += 1
    return tri[:out], key[:out], npts[:out]


_FLOORED, _REST, _DROP = 0, 1, 2


@njit(cache=True, error_model="numpy")
def _seed_triples(m, src, dst, down_ptr):
    """All candidate seed triples a - b - c (K, 3) in enumeration order (as
    :func:`_seed_candidates` enumerates them) and minus their point counts."""
    cnt = 0
    for k in range(len(src)):
        b = dst[k]
        cnt += down_ptr[b + 1] - down_ptr[b]
    tri = np.empty((cnt, 3), np.int64)
    npts = np.empty(cnt)
    out = 0
    for k in range(len(src)):
        a, b = src[k], dst[k]
        for q in range(down_ptr[b], down_ptr[b + 1]):
            c = dst[q]
            tri[out, 0], tri[out, 1], tri[out, 2] = a, b, c
            npts[out] = -((m[a, 0] + m[b, 0]) + m[c, 0])
            out += 1
    return tri, npts


@njit(cache=True, error_model="numpy")
def _classify(m, sigma, a, b, c, seed_factor, sigma_floor):
    """(kind, key) of seed triple (a, b, c), with the operations of
    :func:`_seed_candidates`: ``_FLOORED`` (key ``sigma_floor``), ``_REST`` with its
    floored sigma [m], or NaN when it is clearly above the floor (``C - tau I`` positive
    definite at ``tau = 1.000001 sigma_floor**2``, a margin far above the rounding of the
    3x3 pivots and of the eigenvalue; its sigma and limit test are left to
    :func:`_seed_sigma`, when still needed), or ``_DROP`` (fails its limit)."""
    mw = np.empty(10)
    for t in range(10):
        mw[t] = (m[a, t] + m[b, t]) + m[c, t]
    limit = seed_factor * min(sigma[a], min(sigma[b], sigma[c]))
    floor2 = sigma_floor * sigma_floor
    ca, cb, cc, cd, ce, cf, _, _, _ = covariance(mw)
    if limit >= sigma_floor and not _positive_definite(ca, cb, cc, cd, ce, cf, floor2):
        return _FLOORED, sigma_floor
    if limit >= sigma_floor and _positive_definite(ca, cb, cc, cd, ce, cf, floor2 * 1.000001):
        return _REST, np.nan
    s = np.sqrt(max(smallest_eigenvalue(ca, cb, cc, cd, ce, cf), 0.0))
    if not s <= limit:
        return _DROP, np.nan
    key = max(s, sigma_floor)
    return (_FLOORED if key == sigma_floor else _REST), key


@njit(cache=True, error_model="numpy")
def _seed_sigma(m, sigma, a, b, c, seed_factor, sigma_floor):
    """The floored sigma [m] of seed triple (a, b, c), as :func:`_seed_candidates` computes
    it when the plane is not within the floor, or NaN when it fails its limit."""
    mw = np.empty(10)
    for t in range(10):
        mw[t] = (m[a, t] + m[b, t]) + m[c, t]
    limit = seed_factor * min(sigma[a], min(sigma[b], sigma[c]))
    ca, cb, cc, cd, ce, cf, _, _, _ = covariance(mw)
    s = np.sqrt(max(smallest_eigenvalue(ca, cb, cc, cd, ce, cf), 0.0))
    return max(s, sigma_floor) if s <= limit else np.nan


__all__ = ["seeds"]
