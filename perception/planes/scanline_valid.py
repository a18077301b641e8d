"""Scan-line grouping, input: the valid points of an organized cloud, centred (numba).

Oßwald et al. (2011), Sec. IV, group the points of each scan line (image row) of a range
image; the kernels of :mod:`perception.planes.scanline` work on the valid (finite) points
in row-major order, as flat arrays, with coordinates centred on their mean [m] so that the
moment-based fits (:mod:`perception.planes.scanline_fit`) lose less to cancellation. No
thresholds here. The means are numpy's pairwise sums, bit for bit, so that the centred
coordinates equal ``v - v.mean()``.
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import njit


@njit(cache=True, error_model="numpy")
def _finite(px, py, pz):
    """Whether all three coordinates are finite: ``v - v`` is 0 for a finite ``v`` and NaN
    for NaN or +-inf (branch-free; about a tenth less CPU than three ``math.isfinite``)."""
    return (px - px == 0.0) & (py - py == 0.0) & (pz - pz == 0.0)


@njit(cache=True, error_model="numpy")
def valid_points(points, cols):
    """Valid (finite) points of a row-major organized cloud.

    Args:
        points: (N, 3) [m], NaN rows for no return.
        cols: Image width [px].

    Returns:
        (idx, row, col, x, y, z): cloud index (int64, ascending), image row and column
        (int32) of each valid point and its coordinates [m] (to be centred by the caller,
        with numpy's pairwise mean so that splits tie-break exactly as before).
    """
    n = points.shape[0]
    k = 0
    for i in range(n):  # count first: exact allocations
        k += np.int64(_finite(points[i, 0], points[i, 1], points[i, 2]))
    idx, row, col = np.empty(k, np.int64), np.empty(k, np.int32), np.empty(k, np.int32)
    x, y, z = np.empty(k), np.empty(k), np.empty(k)
    j = 0
    for r in range(n // cols):
        for c in range(cols):
            i = r * cols + c
            px, py, pz = points[i, 0], points[i, 1], points[i, 2]
            if _finite(px, py, pz):
                idx[j], row[j], col[j], x[j], y[j], z[j] = i, r, c, px, py, pz
                j += 1
    return idx, row, col, x, y, z


@njit(cache=True, error_model="numpy")
def _block_sum(a, lo, n):
    """Sum of ``a[lo:lo + n]``, ``n <= 128``, as numpy's pairwise sum does a leaf: a plain
    loop below 8 values, else 8 accumulators combined as ``((r0 + r1) + (r2 + r3)) +
    ((r4 + r5) + (r6 + r7))`` and then the remainder. Indexes a view of the block from 0
    (no negative-index wraparound code in the loads: half the CPU)."""
    b = a[lo : lo + n]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += b[i]
        return res
    r0, r1, r2, r3 = b[0], b[1], b[2], b[3]
    r4, r5, r6, r7 = b[4], b[5], b[6], b[7]
    stop = n - n % 8
    for i in range(8, stop, 8):
        r0 += b[i]
        r1 += b[i + 1]
        r2 += b[i + 2]
        r3 += b[i + 3]
        r4 += b[i + 4]
        r5 += b[i + 5]
        r6 += b[i + 6]
        r7 += b[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(stop, n):
        res += b[i]
    return res


@njit(cache=True, error_model="numpy")
def _pairwise_sum(a, n):
    """Sum of ``a[:n]`` in numpy's pairwise order (``DOUBLE_pairwise_sum``: a range of more
    than 128 values is split at half its length rounded down to a multiple of 8, leaves by
    :func:`_block_sum`), so that ``_pairwise_sum(a, n) / n`` is bitwise ``a[:n].mean()``
    (checked against numpy on random arrays of 1..120 000 values). The recursion runs on an
    explicit stack: numba's cache cannot reload recursive functions."""
    lo_s, n_s, st_s = np.empty(200, np.int64), np.empty(200, np.int64), np.empty(200, np.int64)
    vals = np.empty(100)
    top, nv = 1, 0
    lo_s[0], n_s[0], st_s[0] = 0, n, 0
    while top > 0:
        top -= 1
        lo, m, state = lo_s[top], n_s[top], st_s[top]
        if m <= 128:
            vals[nv] = _block_sum(a, lo, m)
            nv += 1
        elif state == 1:  # both halves summed: combine them (left + right)
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        else:
            m2 = m // 2
            m2 -= m2 % 8
            lo_s[top], n_s[top], st_s[top] = lo, m, 1
            lo_s[top + 1], n_s[top + 1], st_s[top + 1] = lo + m2, m - m2, 0
            lo_s[top + 2], n_s[top + 2], st_s[top + 2] = lo, m2, 0
            top += 3
    return vals[0]


@njit(cache=True, error_model="numpy")
def valid_centred(points, cols):
    """Valid points of a row-major organized cloud, centred, and the image-to-point map.

    :func:`valid_points` followed by ``v -= v.mean()`` for each coordinate, bit for bit, in
    one pass over the cloud instead of three (count, copy; numpy's mean and subtraction):
    the outputs are filled at the cloud's size and returned as views of their first
    ``k`` entries (no count pass), the means are numpy's pairwise sums
    (:func:`_pairwise_sum`).

    Args:
        points: (N, 3) [m], NaN rows for no return.
        cols: Image width [px].

    Returns:
        (idx, row, col, x, y, z, where): as :func:`valid_points` with the coordinates
        centred on their mean [m], and ``where`` (N,) int32: the valid point at each cloud
        index, -1 for none.
    """
    n = points.shape[0]
    idx, row, col = np.empty(n, np.int64), np.empty(n, np.int32), np.empty(n, np.int32)
    x, y, z = np.empty(n), np.empty(n), np.empty(n)
    where = np.empty(n, np.int32)
    # Row views indexed by the column and an unsigned output counter: no negative-index
    # wraparound code in the loads and stores (the compiler cannot see r * cols + c >= 0).
    j = np.uint64(0)
    for r in range(n // cols):
        prow, wrow = points[r * cols : (r + 1) * cols], where[r * cols : (r + 1) * cols]
        for c in range(cols):
            px, py, pz = prow[c, 0], prow[c, 1], prow[c, 2]
            if _finite(px, py, pz):
                idx[j], row[j], col[j], x[j], y[j], z[j] = r * cols + c, r, c, px, py, pz
                wrow[c] = j
                j += np.uint64(1)
            else:
                wrow[c] = -1
    for i in range(n // cols * cols, n):
        where[i] = -1
    if j > 0:
        mx = (0.0 + _pairwise_sum(x, j)) / j
        my = (0.0 + _pairwise_sum(y, j)) / j
        mz = (0.0 + _pairwise_sum(z, j)) / j
        for t in range(j):
            x[t] -= mx
            y[t] -= my
            z[t] -= mz
    return idx[:j], row[:j], col[:j], x[:j], y[:j], z[:j], where
