"""Least-squares line and plane fits from moment sums, closed form (numba kernels).

Scan-line grouping (Oßwald et al. 2011, Sec. IV; :mod:`perception.planes.scanline`) fits a
line to every scan-line piece and a plane to every candidate union of lines. Each set of
points is summarised by its moment vector ``m = [n, Σx, Σy, Σz, Σxx, Σxy, Σxz, Σyy, Σyz,
Σzz]`` (coordinates in metres, centred on the cloud's mean to limit cancellation), so the
fit of a union is the fit of a sum of moment vectors, O(1) per test.

The fits are the total-least-squares ones, from the eigen-decomposition of the covariance
``C = S / n - mean mean^T``, in closed form rather than by LAPACK (a LAPACK call costs more
than the whole fit for a 3x3 matrix):

- the smallest and the largest eigenvalue by Newton's method on the characteristic cubic
  of ``C - q I`` (q: mean of the diagonal), started at Smith's (1961, "Eigenvalues of a
  symmetric 3x3 matrix", CACM 4(4)) bounds ``-2p`` / ``2p``, from where the iterates move
  monotonically to the root; absolute error about 1e-16 times the largest eigenvalue, far
  below ``sigma_floor**2`` (0.1 mm squared) for clouds of a few metres, as for the
  trigonometric solution, at a fraction of its cost (no acos / cos);
- the eigenvector of an eigenvalue ``lam`` as the longest cross product of two rows of
  ``C - lam I`` (exact up to rounding while ``lam`` is simple: the plane normal of a set
  that is not a line, the direction of a set that is not a disc);
- for a line, the second axis (largest spread across the line, used by the run test) from
  the 2x2 eigenproblem of ``C`` restricted to the plane orthogonal to the direction.

All functions are ``numba.njit(cache=True, error_model="numpy")`` (no zero-division
checks in the inner loops: every denominator here is a positive count or norm); the
per-fit ones take and return floats and allocate nothing. The other scan-line kernel
modules use the same options.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit
except ImportError as e:  # pragma: no cover - numba is a declared dependency
    raise ImportError(
        "scan-line grouping needs numba (pip install 'numba>=0.60'); it compiles the "
        "per-line and per-point kernels"
    ) from e


@njit(cache=True, error_model="numpy")
def covariance(m):
    """(a, b, c, d, e, f) = (Cxx, Cxy, Cxz, Cyy, Cyz, Czz) [m^2] and the mean (3 floats) of a
    moment vector ``m`` (10,)."""
    n = m[0]
    mx, my, mz = m[1] / n, m[2] / n, m[3] / n
    a = m[4] / n - mx * mx
    b = m[5] / n - mx * my
    c = m[6] / n - mx * mz
    d = m[7] / n - my * my
    e = m[8] / n - my * mz
    f = m[9] / n - mz * mz
    return a, b, c, d, e, f, mx, my, mz


@njit(cache=True, error_model="numpy")
def smallest_eigenvalue(a, b, c, d, e, f):
    """Smallest eigenvalue [m^2] of the symmetric positive semi-definite matrix
    [[a, b, c], [b, d, e], [c, e, f]].

    Newton's method on the characteristic cubic ``g(t) = t^3 - 3 p^2 t - det(B)`` of
    ``B = C - q I`` (q: mean of the diagonal, ``p**2 = tr(B^2) / 6``), where ``g`` is
    concave and increasing on ``[-2p, -p]`` so that iterates started left of the root
    increase monotonically to it. The start is the larger of Smith's (1961) bound ``-2p``
    (exact for a disc: two equal large eigenvalues) and ``det(C) / M2(C) - q`` (M2: sum of
    the principal 2x2 minors), a lower bound of the smallest eigenvalue of a PSD matrix
    that is close to it for a plane (``lam0 << lam1``); as accurate as the trigonometric
    solution and cheaper.
    """
    q = (a + d + f) / 3.0
    a0, d0, f0 = a - q, d - q, f - q
    p2 = (a0 * a0 + d0 * d0 + f0 * f0 + 2.0 * (b * b + c * c + e * e)) / 6.0
    if p2 <= 0.0:
        return q
    det = a0 * (d0 * f0 - e * e) - b * (b * f0 - e * c) + c * (b * e - d0 * c)
    t = -2.0 * math.sqrt(p2)
    m2 = a * d + a * f + d * f - b * b - c * c - e * e
    if m2 > 0.0:
        det_c = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
        t = max(t, min(det_c / m2 - q, -math.sqrt(p2)))
    for _ in range(64):
        dg = 3.0 * (t * t - p2)
        if dg <= 0.0:
            break
        step = ((t * t - 3.0 * p2) * t - det) / dg
        t -= step
        if not -step > 1e-15 * abs(t):
            break
    return q + t


@njit(cache=True, error_model="numpy")
def min_eigenvalue(m):
    """Smallest covariance eigenvalue [m^2] (>= 0) of a moment vector (10,)."""
    a, b, c, d, e, f, _, _, _ = covariance(m)
    return max(smallest_eigenvalue(a, b, c, d, e, f), 0.0)


@njit(cache=True, error_model="numpy")
def eigenvector(a, b, c, d, e, f, lam):
    """Unit eigenvector (3 floats) of eigenvalue ``lam``: the longest cross product of two
    rows of ``C - lam I``; (0, 0, 1) when all three vanish (``C = lam I``)."""
    r0x, r0y, r0z = a - lam, b, c
    r1x, r1y, r1z = b, d - lam, e
    r2x, r2y, r2z = c, e, f - lam
    bx, by, bz, best = 0.0, 0.0, 1.0, 0.0
    for k in range(3):
        if k == 0:
            ux, uy, uz, vx, vy, vz = r0x, r0y, r0z, r1x, r1y, r1z
        elif k == 1:
            ux, uy, uz, vx, vy, vz = r0x, r0y, r0z, r2x, r2y, r2z
        else:
            ux, uy, uz, vx, vy, vz = r1x, r1y, r1z, r2x, r2y, r2z
        wx = uy * vz - uz * vy
        wy = uz * vx - ux * vz
        wz = ux * vy - uy * vx
        w2 = wx * wx + wy * wy + wz * wz
        if w2 > best:
            bx, by, bz, best = wx, wy, wz, w2
    if best <= 0.0:
        return 0.0, 0.0, 1.0
    s = 1.0 / math.sqrt(best)
    return bx * s, by * s, bz * s


@njit(cache=True, error_model="numpy")
def plane_of(m):
    """Total-least-squares plane of a moment vector (10,): (nx, ny, nz, offset, sigma).

    ``n . p = offset`` on the plane (coordinates of the moments) [m]; ``sigma`` is the RMS
    point-to-plane distance, ``sqrt(lam0)`` [m].
    """
    a, b, c, d, e, f, mx, my, mz = covariance(m)
    lam0 = smallest_eigenvalue(a, b, c, d, e, f)
    nx, ny, nz = eigenvector(a, b, c, d, e, f, lam0)
    return nx, ny, nz, nx * mx + ny * my + nz * mz, math.sqrt(max(lam0, 0.0))


@njit(cache=True, error_model="numpy")
def largest_eigenvalue(a, b, c, d, e, f):
    """Largest eigenvalue [m^2] of the symmetric matrix [[a, b, c], [b, d, e], [c, e, f]].

    Newton's method on the characteristic cubic of ``B = C - q I`` (q: mean of the
    diagonal), started at the bound ``2 p`` of Smith (1961) (``p**2 = tr(B^2) / 6``), from
    where it decreases monotonically to the root; cheaper than the trigonometric solution
    and as accurate. Exact at the start for a line (two equal small eigenvalues).
    """
    q = (a + d + f) / 3.0
    a0, d0, f0 = a - q, d - q, f - q
    p2 = (a0 * a0 + d0 * d0 + f0 * f0 + 2.0 * (b * b + c * c + e * e)) / 6.0
    if p2 <= 0.0:
        return q
    c1 = -3.0 * p2  # sum of the principal 2x2 minors of B (tr B = 0)
    det = a0 * (d0 * f0 - e * e) - b * (b * f0 - e * c) + c * (b * e - d0 * c)
    lam = 2.0 * math.sqrt(p2)
    for _ in range(64):
        g = (lam * lam + c1) * lam - det
        dg = 3.0 * lam * lam + c1
        if dg <= 0.0:
            break
        step = g / dg
        lam -= step
        if not step > 1e-15 * lam:
            break
    return q + lam


@njit(cache=True, error_model="numpy")
def line_of(m):
    """Total-least-squares line of a moment vector (10,).

    Returns:
        (mean x, y, z, direction d x, y, z, second axis e2 x, y, z, sigma) as floats: ``d`` is
        the unit direction of largest spread, ``e2`` the unit direction of largest spread
        across the line and ``sigma = sqrt(lam0 + lam1)`` the RMS point-to-line distance [m].
    """
    a, b, c, d, e, f, mx, my, mz = covariance(m)
    lam2 = largest_eigenvalue(a, b, c, d, e, f)
    dx, dy, dz = eigenvector(a, b, c, d, e, f, lam2)
    return line_frame(a, b, c, d, e, f, mx, my, mz, dx, dy, dz)


@njit(cache=True, error_model="numpy")
def line_frame(a, b, c, d, e, f, mx, my, mz, dx, dy, dz):
    """:func:`line_of` from the covariance ``(a, ..., f)`` [m^2], mean [m] and unit
    direction of a moment vector (for callers that also need the largest eigenvalue)."""
    # Orthonormal basis (u, v) of the plane orthogonal to the direction.
    if abs(dx) <= abs(dy) and abs(dx) <= abs(dz):
        ux, uy, uz = 0.0, -dz, dy
    elif abs(dy) <= abs(dz):
        ux, uy, uz = dz, 0.0, -dx
    else:
        ux, uy, uz = -dy, dx, 0.0
    s = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux * s, uy * s, uz * s
    vx, vy, vz = dy * uz - dz * uy, dz * ux - dx * uz, dx * uy - dy * ux
    # C restricted to span(u, v): [[buu, buv], [buv, bvv]]; e2 is its larger axis.
    cux, cuy, cuz = a * ux + b * uy + c * uz, b * ux + d * uy + e * uz, c * ux + e * uy + f * uz
    buu = ux * cux + uy * cuy + uz * cuz
    buv = vx * cux + vy * cuy + vz * cuz
    bvv = (
        vx * (a * vx + b * vy + c * vz)
        + vy * (b * vx + d * vy + e * vz)
        + vz * (c * vx + e * vy + f * vz)
    )
    h = math.sqrt(0.25 * (buu - bvv) ** 2 + buv * buv)
    if buu >= bvv:
        cu, cv = 0.5 * (buu - bvv) + h, buv
    else:
        cu, cv = buv, 0.5 * (bvv - buu) + h
    norm = math.sqrt(cu * cu + cv * cv)
    if norm > 0.0:
        cu, cv = cu / norm, cv / norm
    else:
        cu, cv = 1.0, 0.0
    ex, ey, ez = cu * ux + cv * vx, cu * uy + cv * vy, cu * uz + cv * vz
    return mx, my, mz, dx, dy, dz, ex, ey, ez, math.sqrt(max(buu + bvv, 0.0))


@njit(cache=True, error_model="numpy")
def plane_weights(nx, ny, nz, offset, w):
    """Fill ``w`` (2, 10): ``m @ w[0]`` is the sum of squared distances [m^2] and ``m @ w[1]``
    the sum of signed distances [m] to plane ``n . p = offset`` of a set with moments m."""
    d = -2.0 * offset
    w[0, 0] = offset * offset
    w[0, 1], w[0, 2], w[0, 3] = d * nx, d * ny, d * nz
    w[0, 4], w[0, 5], w[0, 6] = nx * nx, 2.0 * nx * ny, 2.0 * nx * nz
    w[0, 7], w[0, 8], w[0, 9] = ny * ny, 2.0 * ny * nz, nz * nz
    w[1, 0], w[1, 1], w[1, 2], w[1, 3] = -offset, nx, ny, nz
    for k in range(4, 10):
        w[1, k] = 0.0


@njit(cache=True, error_model="numpy")
def distance_sums(m, j, w):
    """(sum of squared distances [m^2], sum of signed distances [m]) of row ``j`` of moment
    vectors ``m`` (S, 10) to the plane of weights ``w`` (2, 10)."""
    q, s = 0.0, 0.0
    for k in range(10):
        q += w[0, k] * m[j, k]
    for k in range(4):
        s += w[1, k] * m[j, k]
    return q, s


@njit(cache=True, error_model="numpy")
def region_planes(R, floor):
    """Planes of region moments R (K, 10): normals (K, 3), offsets (K,), sigmas (K,) [m] and
    floored sigmas ``max(sigma, floor)`` (K,)."""
    num = R.shape[0]
    normals = np.zeros((num, 3))
    offsets = np.zeros(num)
    sigmas = np.zeros(num)
    for k in range(num):
        nx, ny, nz, off, sig = plane_of(R[k])
        normals[k, 0], normals[k, 1], normals[k, 2] = nx, ny, nz
        offsets[k], sigmas[k] = off, sig
    return normals, offsets, sigmas, np.maximum(sigmas, floor)


@njit(cache=True, error_model="numpy")
def _jacobi_rotate(A, V, p, q):
    """One Jacobi rotation of the symmetric 3x3 ``A`` zeroing ``A[p, q]`` (Rutishauser's
    update, as in Golub & Van Loan, "Matrix Computations", Sec. 8.5), accumulated in
    ``V``."""
    apq = A[p, q]
    if apq == 0.0:
        return
    theta = (A[q, q] - A[p, p]) / (2.0 * apq)
    if abs(theta) > 1e150:
        t = 0.5 / theta
    else:
        t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
        if theta < 0.0:
            t = -t
    c = 1.0 / math.sqrt(t * t + 1.0)
    s = t * c
    tau = s / (1.0 + c)
    A[p, p] -= t * apq
    A[q, q] += t * apq
    A[p, q] = A[q, p] = 0.0
    r = 3 - p - q
    arp, arq = A[r, p], A[r, q]
    A[r, p] = A[p, r] = arp - s * (arq + tau * arp)
    A[r, q] = A[q, r] = arq + s * (arp - tau * arq)
    for i in range(3):
        vip, viq = V[i, p], V[i, q]
        V[i, p] = vip - s * (viq + tau * vip)
        V[i, q] = viq + s * (vip - tau * viq)


@njit(cache=True, error_model="numpy")
def covariance_eigen(covs):
    """Eigen-decomposition of the planes' covariances (K, 3, 3) [m^2] in one compiled loop.

    What ``numpy.linalg.eigh`` (LAPACK) gives, to rounding, without its per-call and
    per-matrix overhead for a few dozen 3x3 matrices: cyclic Jacobi rotations (Golub & Van
    Loan, Sec. 8.5; backward stable like LAPACK's, so accurate also for close eigenvalues,
    unlike Newton on the characteristic cubic) until the off-diagonal is below 1e-16 of
    the diagonal (at most 30 sweeps; 3 to 5 in practice).

    Returns:
        (eigenvalues (K, 3) ascending and clipped at 0 [m^2], eigenvectors (K, 3, 1): the
        unit eigenvector of the smallest eigenvalue as column 0 (sign arbitrary, as
        LAPACK's), sqrt of the smallest eigenvalue (K,) [m]).
    """
    K = covs.shape[0]
    vals, vecs, root = np.empty((K, 3)), np.empty((K, 3, 1)), np.empty(K)
    A, V = np.empty((3, 3)), np.empty((3, 3))
    for k in range(K):
        for i in range(3):
            for j in range(3):
                A[i, j] = covs[k, i, j]
                V[i, j] = 1.0 if i == j else 0.0
        trace = A[0, 0] + A[1, 1] + A[2, 2]
        if not math.isfinite(trace + A[0, 1] + A[0, 2] + A[1, 2]):  # NaN out, as eigh's
            for i in range(3):
                vals[k, i] = vecs[k, i, 0] = np.nan
            root[k] = np.nan
            continue
        for _ in range(30):
            off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
            diag = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
            if not off > 1e-32 * diag:
                break
            _jacobi_rotate(A, V, 0, 1)
            _jacobi_rotate(A, V, 0, 2)
            _jacobi_rotate(A, V, 1, 2)
        i0 = 0
        if A[1, 1] < A[i0, i0]:
            i0 = 1
        if A[2, 2] < A[i0, i0]:
            i0 = 2
        i2 = 2 if i0 != 2 else 1
        i1 = 3 - i0 - i2
        if A[i1, i1] > A[i2, i2]:
            i1, i2 = i2, i1
        vals[k, 0] = max(A[i0, i0], 0.0)
        vals[k, 1] = max(A[i1, i1], 0.0)
        vals[k, 2] = max(A[i2, i2], 0.0)
        vecs[k, 0, 0], vecs[k, 1, 0], vecs[k, 2, 0] = V[0, i0], V[1, i0], V[2, i0]
        root[k] = math.sqrt(vals[k, 0])
    return vals, vecs, root
