"""Scan-line grouping: plane fits from the lines' means and directions, not their scatter.

Ours, in the refinement of Oßwald et al. (2011), Sec. IV (the paper fits planes by least
squares to all points of a region). A lidar's range noise moves each point along its beam.
A scan line crossing a riser meets it nearly head-on, so the noise lies along the riser's
normal; a riser of 12 cm seen by a few scan lines 1.3 cm apart spans little more height
than that noise (on the bench frames, ``stairclimb bench perception --frames 4 --seed 0``,
riser lines have 13-18 mm RMS scatter about their own fitted line), and the
total-least-squares plane of all its points tilts towards the beams (one pure riser region
of four lines came out 35 deg from vertical). The mean of a line's points is precise
(noise / sqrt(n), about 2 mm for 80 points) and so is its direction; only the scatter
across the line is noise. :func:`line_moments` replaces each line's moment vector by that
of its points moved onto its fitted line (same count and sum; the second moments keep
only the spread along the line), so a plane fitted to a union of such moments is the
plane through the line means that contains the line directions.

These moments serve the plane *fits* of the refinement (the merge keeps the raw ones for
its sigma test; reassignment, core fits and point trimming use these) and the reported
normals of the segmented planes (:func:`region_normals`, given to
:func:`perception.planes.scanline_planes.build_planes`); every distance test of a line
still uses its raw moments.
"""

from __future__ import annotations

import math

import numpy as np

from perception.planes.scanline_fit import (
    covariance,
    eigenvector,
    largest_eigenvalue,
    njit,
    plane_of,
)
from perception.planes.scanline_refine import region_moments


@njit(cache=True, error_model="numpy")
def line_moments(m):
    """Moment vectors (S, 10) of the lines' points projected onto their fitted lines.

    Args:
        m: Raw moment vectors (S, 10) of the line segments (coordinates [m]).

    Returns:
        Per line: the same count and sums, second moments ``n (mu mu^T + lam d d^T)`` with
        ``mu`` the mean, ``d`` the direction and ``lam`` the variance along it [m^2].
    """
    out = np.empty_like(m)
    for i in range(m.shape[0]):
        a, b, c, d, e, f, mx, my, mz = covariance(m[i])
        lam = largest_eigenvalue(a, b, c, d, e, f)
        dx, dy, dz = eigenvector(a, b, c, d, e, f, lam)
        n = m[i, 0]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = n, m[i, 1], m[i, 2], m[i, 3]
        out[i, 4] = n * (mx * mx + lam * dx * dx)
        out[i, 5] = n * (mx * my + lam * dx * dy)
        out[i, 6] = n * (mx * mz + lam * dx * dz)
        out[i, 7] = n * (my * my + lam * dy * dy)
        out[i, 8] = n * (my * mz + lam * dy * dz)
        out[i, 9] = n * (mz * mz + lam * dz * dz)
    return out


@njit(cache=True, error_model="numpy")
def region_normals(md, label, num):
    """Unit normals (num, 3) of the regions' line-mean planes (sign arbitrary), and whether
    each is determined (a region of one line direction has no unique plane: False)."""
    R = region_moments(md, label, num)
    normals = np.zeros((num, 3))
    ok = np.zeros(num, np.bool_)
    for k in range(num):
        if R[k, 0] < 3:
            continue
        a, b, c, d, e, f, _, _, _ = covariance(R[k])
        lam = largest_eigenvalue(a, b, c, d, e, f)
        nx, ny, nz, _, sig = plane_of(R[k])
        # Determined when the smallest spread is clearly below the middle one (not a line).
        mid = (a + d + f) - lam - sig * sig
        if mid > 4.0 * sig * sig and mid > 0.0 and math.isfinite(nx):
            normals[k, 0], normals[k, 1], normals[k, 2] = nx, ny, nz
            ok[k] = True
    return normals, ok


__all__ = ["line_moments", "region_normals"]
