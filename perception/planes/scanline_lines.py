"""Scan-line grouping, step 1: every scan line split into straight line segments (numba).

Jiang & Bunke (1994) and Oßwald et al. (2011), Sec. IV (thresholds in
:class:`perception.planes.scanline.ScanlineConfig`, paper values in brackets):

- a scan line (one image row) breaks into groups where consecutive valid points are more
  than ``gap_distance`` apart [5 cm];
- a least-squares line is fitted to each group, and the group is split at the point
  farthest from its chord (first to last point) while more than ``run_length`` consecutive
  points lie on one side of the fitted line (run test) [15], or (ours) while the farthest
  point is more than ``split_factor`` noise sigmas off the line [not in the paper: 5]; the
  noise is estimated per line from second differences of its points across the line, which
  a crease affects only next to it;
- pieces with fewer than ``min_line_points`` points [5] or whose end points are closer than
  ``min_line_length`` [5 cm] are dropped.

Each piece is split independently of the others, so the recursion runs depth first on one
piece at a time; the result does not depend on the order. The moments and second-difference
sums of a piece are differences of prefix sums computed once per group (bitwise the direct
sums for a piece that starts its group; rounding-level differences otherwise), so a split
costs the run test and the chord pass over the piece, not a new moment pass; the run and
distance tests stop at the first point that fails one of them (the decision is the same as
after a full pass). The points are the valid points of the organized cloud in row-major
order, with coordinates centred on their mean [m]
(:func:`perception.planes.scanline_valid.valid_centred`, re-exported here).
"""

from __future__ import annotations

import math

import numpy as np

from perception.planes.scanline_fit import (
    covariance,
    eigenvector,
    largest_eigenvalue,
    line_frame,
    njit,
)
from perception.planes.scanline_valid import valid_centred, valid_points

__all__ = ["extract_lines", "extract_lines_and_means", "valid_centred", "valid_points"]


@njit(cache=True, error_model="numpy")
def _group_prefix(x, y, z, g, i, pm, pd):
    """Prefix sums over the points ``g..i-1`` (local index t = p - g), in two passes.

    ``pm[t]`` (9 sums: x, y, z, xx, xy, xz, yy, yz, zz) over the points 0..t-1, and
    ``pd[t]`` (6 sums of the products of the second differences
    ``a_j = p_{j-1} + p_{j+1} - 2 p_j``) over the inner points 1..t-1 [m, m^2].
    """
    # Two loops, one per set of sums: 9 and 6 running sums each stay in registers (one
    # loop with all 15 spilled the second-difference sums to the stack every point).
    L = i - g
    # Views of the group indexed by the loop counter: numba's negative-index wraparound
    # code drops out of the loads (the compiler sees t >= 0; it cannot for g + t).
    x, y, z = x[g:i], y[g:i], z[g:i]
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = 0.0
    for t in range(L):
        qx, qy, qz = x[t], y[t], z[t]
        s0 += qx
        s1 += qy
        s2 += qz
        s3 += qx * qx
        s4 += qx * qy
        s5 += qx * qz
        s6 += qy * qy
        s7 += qy * qz
        s8 += qz * qz
        r = pm[t + 1]
        r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8] = s0, s1, s2, s3, s4, s5, s6, s7, s8
    pd[0, :] = 0.0
    pd[1, :] = 0.0
    dxx = dxy = dxz = dyy = dyz = dzz = 0.0
    for t in range(1, L - 1):
        ax = (x[t - 1] + x[t + 1]) - 2.0 * x[t]
        ay = (y[t - 1] + y[t + 1]) - 2.0 * y[t]
        az = (z[t - 1] + z[t + 1]) - 2.0 * z[t]
        dxx += ax * ax
        dxy += ax * ay
        dxz += ax * az
        dyy += ay * ay
        dyz += ay * az
        dzz += az * az
        r = pd[t + 1]
        r[0], r[1], r[2], r[3], r[4], r[5] = dxx, dxy, dxz, dyy, dyz, dzz


@njit(cache=True, error_model="numpy")
def extract_lines(
    x,
    y,
    z,
    row,
    gap_distance,
    run_length,
    split_factor,
    min_line_points,
    min_line_length,
    sigma_floor,
    max_split_rounds,
):
    """Scan lines -> kept line segments (see the module docstring).

    The first four results of :func:`extract_lines_and_means` (the same arguments).

    Returns:
        (st, en, m, sigma).
    """
    st, en, m, sigma, _ = extract_lines_and_means(
        x,
        y,
        z,
        row,
        gap_distance,
        run_length,
        split_factor,
        min_line_points,
        min_line_length,
        sigma_floor,
        max_split_rounds,
        False,
    )
    return st, en, m, sigma


@njit(cache=True, error_model="numpy")
def extract_lines_and_means(
    x,
    y,
    z,
    row,
    gap_distance,
    run_length,
    split_factor,
    min_line_points,
    min_line_length,
    sigma_floor,
    max_split_rounds,
    line_mean,
):
    """Scan lines -> kept line segments (see the module docstring).

    Args:
        x, y, z: Valid points in row-major order [m].
        row: Image row of each point.
        gap_distance, run_length, split_factor, min_line_points, min_line_length,
        sigma_floor, max_split_rounds: The :class:`ScanlineConfig` fields of these names.

        line_mean: Also return the line-mean moments (``line_mean_fits``).

    Returns:
        (st, en, m, sigma, mf): segments as point ranges ``[st, en)`` (ascending, disjoint),
        their moment vectors (S, 10), line sigmas ``max(sqrt(lam0 + lam1), sigma_floor)``
        [m] and, with ``line_mean``, the moments of their points moved onto their fitted
        lines (S, 10), exactly
        :func:`perception.planes.scanline_denoise.line_moments` of ``m`` from the
        eigen-decomposition the split test already made (else (0, 10)). Recursion depth
        (rounds of splitting) is bounded by ``max_split_rounds``.
    """
    num = len(x)
    cap = num // min_line_points + 1
    st_out, en_out = np.empty(cap, np.int64), np.empty(cap, np.int64)
    m_out, sig_out = np.empty((cap, 10)), np.empty(cap)
    mf_out = np.empty((cap if line_mean else 0, 10))
    stack = np.empty((num + 1, 3), np.int64)
    mw = np.empty(10)
    # Prefix sums over the current group (local index t): pm[t] moments of its points
    # 0..t-1 (count left out), pd[t] second-difference products of its inner points 1..t-1.
    pm, pd = np.zeros((1025, 9)), np.zeros((1025, 6))
    gap2, len2 = gap_distance * gap_distance, min_line_length * min_line_length
    floor2, split2 = sigma_floor * sigma_floor, split_factor * split_factor
    # Group breaks first, in a loop without branches (SIMD code): a break before point i
    # where it is more than gap_distance from point i - 1 or in another row, and at the end.
    brk = np.empty(num + 1, np.bool_)
    for i in range(1, num):
        dx, dy, dz = x[i] - x[i - 1], y[i] - y[i - 1], z[i] - z[i - 1]
        brk[i] = (dx * dx + dy * dy + dz * dz > gap2) | (row[i] != row[i - 1])
    brk[num] = True
    out = 0
    g0 = 0
    for i in range(1, num + 1):
        if not brk[i]:
            continue
        g, g0 = g0, i
        if i - g < min_line_points:
            continue
        abx, aby, abz = x[i - 1] - x[g], y[i - 1] - y[g], z[i - 1] - z[g]
        if abx * abx + aby * aby + abz * abz < len2:
            continue
        if i - g + 1 > pm.shape[0]:
            pm, pd = np.zeros((2 * (i - g) + 1, 9)), np.zeros((2 * (i - g) + 1, 6))
        _group_prefix(x, y, z, g, i, pm, pd)
        stack[0, 0], stack[0, 1], stack[0, 2] = g, i, 0
        top = 1
        while top > 0:
            top -= 1
            s, e, depth = stack[top, 0], stack[top, 1], stack[top, 2]
            n = e - s
            if n < min_line_points:
                continue
            abx, aby, abz = x[e - 1] - x[s], y[e - 1] - y[s], z[e - 1] - z[s]
            if abx * abx + aby * aby + abz * abz < len2:
                continue
            # Moments of the piece and second differences of its inner points: differences
            # of the group's prefix sums (exactly the direct sums for a piece that starts
            # the group, as the prefix accumulates in the same order from zero).
            ls, le = s - g, e - g
            mw[0] = n
            for k in range(9):
                mw[k + 1] = pm[le, k] - pm[ls, k]
            dxx = pd[le - 1, 0] - pd[ls + 1, 0]
            dxy = pd[le - 1, 1] - pd[ls + 1, 1]
            dxz = pd[le - 1, 2] - pd[ls + 1, 2]
            dyy = pd[le - 1, 3] - pd[ls + 1, 3]
            dyz = pd[le - 1, 4] - pd[ls + 1, 4]
            dzz = pd[le - 1, 5] - pd[ls + 1, 5]
            # line_of(mw), keeping its largest eigenvalue for the line-mean moments.
            ca, cb, cc, cd, ce, cf, mx, my, mz = covariance(mw)
            lam2 = largest_eigenvalue(ca, cb, cc, cd, ce, cf)
            ux, uy, uz = eigenvector(ca, cb, cc, cd, ce, cf, lam2)
            mx, my, mz, ux, uy, uz, ex, ey, ez, sig = line_frame(
                ca, cb, cc, cd, ce, cf, mx, my, mz, ux, uy, uz
            )
            sigma = max(sig, sigma_floor)
            along_dd = (
                ux * (ux * dxx + uy * dxy + uz * dxz)
                + uy * (ux * dxy + uy * dyy + uz * dyz)
                + uz * (ux * dxz + uy * dyz + uz * dzz)
            )
            noise2 = max(((dxx + dyy + dzz) - along_dd) / (6.0 * (n - 2)), floor2)
            # Run test (a run of more than run_length points on one side of the line along
            # e2) and the distance test (a point farther than split_factor noise sigmas from
            # the fitted line), stopping at the first point that fails either: a piece
            # that splits (a crease, a corner) usually fails within its first run.
            far_limit = split2 * noise2
            cur, prev, split = 0, 2, False
            xs, ys, zs = x[s:e], y[s:e], z[s:e]  # indexed from 0: no wraparound code
            for j in range(n):
                qx, qy, qz = xs[j] - mx, ys[j] - my, zs[j] - mz
                a2 = qx * ex + qy * ey + qz * ez
                along = qx * ux + qy * uy + qz * uz
                fit2 = qx * qx + qy * qy + qz * qz - along * along
                # Branch-free: side in {-1, 0, 1}; cur = length of the current run.
                side = np.int64(a2 > sigma_floor) - np.int64(a2 < -sigma_floor)
                cur = cur * np.int64(side == prev) + 1
                prev = side
                if (cur * np.int64(side != 0) > run_length) | (fit2 > far_limit):
                    split = True
                    break
            if not split or depth >= max_split_rounds - 1:
                st_out[out], en_out[out], sig_out[out] = s, e, sigma
                m_out[out, :] = mw
                if line_mean:  # as line_moments: n (mu mu^T + lam2 d d^T)
                    nf = mw[0]
                    mf_out[out, 0], mf_out[out, 1] = nf, mw[1]
                    mf_out[out, 2], mf_out[out, 3] = mw[2], mw[3]
                    mf_out[out, 4] = nf * (mx * mx + lam2 * ux * ux)
                    mf_out[out, 5] = nf * (mx * my + lam2 * ux * uy)
                    mf_out[out, 6] = nf * (mx * mz + lam2 * ux * uz)
                    mf_out[out, 7] = nf * (my * my + lam2 * uy * uy)
                    mf_out[out, 8] = nf * (my * mz + lam2 * uy * uz)
                    mf_out[out, 9] = nf * (mz * mz + lam2 * uz * uz)
                out += 1
                continue
            # Split at the point farthest from the chord (first to last point).
            norm = max(math.sqrt(abx * abx + aby * aby + abz * abz), 1e-300)
            cx, cy, cz = abx / norm, aby / norm, abz / norm
            best, kbest = -np.inf, 0
            x0, y0, z0 = x[s], y[s], z[s]
            for j in range(n):
                qx, qy, qz = xs[j] - x0, ys[j] - y0, zs[j] - z0
                along = qx * cx + qy * cy + qz * cz
                chord = qx * qx + qy * qy + qz * qz - along * along
                if chord > best:
                    best, kbest = chord, j
            kbest += s
            k = min(max(kbest, s), e - 2)
            stack[top, 0], stack[top, 1], stack[top, 2] = k + 1, e, depth + 1
            stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2] = s, k + 1, depth + 1
            top += 2
    # Views of the first rows, not copies (the buffers, sized for the most segments
    # possible, live as long as the results).
    mf = mf_out[:out] if line_mean else mf_out
    return st_out[:out], en_out[:out], m_out[:out], sig_out[:out], mf
