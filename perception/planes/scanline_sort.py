"""Scan-line grouping: the stable sort kernels shared by the other kernels (numba).

numba compiles each numpy sorting routine it meets (``np.argsort`` for each ``kind``,
``np.unique``) as generic code once per kernel that calls it, which costs seconds on the
first call of a fresh checkout; the scan-line kernels
(:mod:`perception.planes.scanline_refine`, :mod:`perception.planes.scanline_regions`) sort
with this one function instead, compiled once for float64 keys.

:func:`argsort` is a bottom-up merge sort of indices: stable, so it gives the order of
``np.argsort(keys, kind="mergesort")`` (ties by index), O(n log n) time, 2 n extra indices and keys.
:func:`argsort_positive` gives the same order for positive keys (the seed sigmas) by a
radix sort, without data-dependent branches.
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import njit


@njit(cache=True, error_model="numpy")
def argsort(keys):
    """Indices (int64) that sort float64 ``keys`` ascending; ties keep their index order.

    Args:
        keys: (n,) float64 (no NaN).

    Returns:
        (n,) int64, as ``np.argsort(keys, kind="mergesort")``.
    """
    n = len(keys)
    a = np.arange(n)
    if n < 2:
        return a
    ka = keys.copy()  # keys travel with their indices: contiguous comparisons
    b, kb = np.empty(n, np.int64), np.empty(n)
    # Runs of 16 by insertion sort, then merges of doubling width.
    width = 16
    for lo in range(0, n, width):
        hi = min(lo + width, n)
        for i in range(lo + 1, hi):
            v, kv = a[i], ka[i]
            j = i
            while j > lo and ka[j - 1] > kv:
                a[j], ka[j] = a[j - 1], ka[j - 1]
                j -= 1
            a[j], ka[j] = v, kv
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if ka[j] < ka[i]:
                    b[k], kb[k] = a[j], ka[j]
                    j += 1
                else:
                    b[k], kb[k] = a[i], ka[i]
                    i += 1
                k += 1
            while i < mid:
                b[k], kb[k] = a[i], ka[i]
                i += 1
                k += 1
            while j < hi:
                b[k], kb[k] = a[j], ka[j]
                j += 1
                k += 1
        a, b = b, a
        ka, kb = kb, ka
        width *= 2
    return a


@njit(cache=True, error_model="numpy")
def argsort_positive(keys):
    """:func:`argsort` of positive finite float64 ``keys``, by an LSD radix sort.

    The bit patterns of positive finite doubles, read as unsigned 64-bit integers, sort as
    the values do, so a stable radix sort of the patterns (8 bits per pass, passes whose
    byte is the same for all keys skipped) gives the same permutation as the stable merge
    sort (ties by index), in O(n) without branches on the data: for the few thousand seed
    sigmas of a sweep the merge sort's comparisons mispredict about half the time. Other
    keys (zero, negative, inf, NaN) fall back to :func:`argsort`.

    Args:
        keys: (n,) float64.

    Returns:
        (n,) int64, as ``np.argsort(keys, kind="mergesort")``.
    """
    n = len(keys)
    for i in range(n):
        if not (0.0 < keys[i] < np.inf):
            return argsort(keys)
    bits = np.ascontiguousarray(keys).view(np.uint64)
    a, b = np.arange(n), np.empty(n, np.int64)
    count = np.empty(257, np.int64)
    for shift in range(0, 64, 8):
        count[:] = 0
        for i in range(n):
            count[np.int64((bits[i] >> np.uint64(shift)) & np.uint64(255)) + 1] += 1
        if count.max() == n:  # one byte value: this pass keeps the order
            continue
        for d in range(256):
            count[d + 1] += count[d]
        for i in range(n):
            t = a[i]
            d = np.int64((bits[t] >> np.uint64(shift)) & np.uint64(255))
            b[count[d]] = t
            count[d] += 1
        a, b = b, a
    return a
