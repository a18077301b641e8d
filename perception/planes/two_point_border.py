"""Plane fits of ``two_point`` without the border strips next to neighbouring planes.

Post-processing of ours after improved two-point random sampling (Kida et al.; Oßwald,
Gutmann, Hornung and Bennewitz, Humanoids 2011, Sec. V-B, whose thresholds all stay as
they are): the segments' inliers are kept, only the plane each reports (normal, offset)
is refit to its core. Why: along a crease the sensor sees neither plane cleanly.
Block-median SGBM depth rounds the step's convex nosing and fills its concave foot: on the
bench frames (``stairclimb bench perception --frames 4 --seed 0``) the bottom 2 cm of a
12 cm stereo riser lie 2-4 mm in front of the true face and the top 2 cm 1-3 mm behind
it, so the total-least-squares fit over all of a riser's inliers tilts (risers 1.0-1.5 m
from the camera: 1.8-4.7 deg off their true face), and Table I's tread-to-riser row takes
the tilt whole; fitted without those strips the same risers are 0.0-1.7 deg off. The
lidar's mixed pixels at the step edges do the same on a smaller scale.

The border of a plane: its inliers within ``border_band`` of another plane that has points
in the same block of voxels (the voxel and its 26 neighbours, ``reassign_cell``) and whose
normal is more than ``merge_angle_deg`` (the paper's 11 deg) from its own, i.e. a plane
the merge would keep apart. ``border_band`` defaults to half a slice, the strip of the
neighbouring plane that a slice centred on a plane takes in (the riser strips the tread
slices take: :mod:`~perception.planes.two_point_refine`); the other plane is the
total-least-squares fit over all its inliers. The core (the inliers off the border) is
fitted by total least squares and refit twice to the core points within ``trim_sigmas``
robust sigmas (1.4826 x median absolute distance, at least ``trim_floor``), i.e. within
the plane's own noise band. Planes whose core keeps fewer than ``min_cluster_size``
points, or less than ``border_min_core`` of their inliers, keep the fit over all inliers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from perception.planes.base import Plane
from perception.planes.scanline_planes import (
    build_planes,
    hulls_xyz,
    orient,
    plane_arrays,
    planes_from_arrays,
)
from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_fit_kernels import trimmed_planes
from perception.planes.two_point_refine import point_voxels
from perception.planes.two_point_slicing import _MAD_TO_SIGMA, _MEDIAN_BINS
from perception.planes.two_point_voxel_kernels import planes_around, voxel_planes


@njit(cache=True)
def border_points(points, order, starts, around, label, num, normals, offsets, cos_apart, band):
    """Mask of the labelled points within ``band`` of another nearby plane at an angle.

    Args:
        points: (N, 3) points [m]; order, starts, around: :func:`voxel_neighbours`.
        label: (N,) plane per point, -1 for none; num: number of planes.
        normals: (P, 3) unit normals; offsets: (P,) [m] (``n . p = offset``).
        cos_apart: A plane counts when ``|n_p . n_q| < cos_apart`` (at an angle).
        band: (P,) distance from each plane [m] below which a point of another is border.

    Returns:
        (N,) bool, True for border points (never for unlabelled ones).
    """
    m = len(starts) - 1
    start, plane, _ = voxel_planes(order, starts, label, num)
    stamp = np.full(num, -1, np.int64)
    cand = np.empty(num, np.int64)
    out = np.zeros(len(points), np.bool_)
    for v in range(m):
        nc = planes_around(v, around, start, plane, stamp, cand)
        if nc < 2:
            continue
        for t in range(starts[v], starts[v + 1]):
            i = order[t]
            p = label[i]
            if p < 0:
                continue
            for c in range(nc):
                q = cand[c]
                if q == p:
                    continue
                dot = (
                    normals[p, 0] * normals[q, 0]
                    + normals[p, 1] * normals[q, 1]
                    + normals[p, 2] * normals[q, 2]
                )
                if abs(dot) >= cos_apart:
                    continue
                d = (
                    points[i, 0] * normals[q, 0]
                    + points[i, 1] * normals[q, 1]
                    + points[i, 2] * normals[q, 2]
                    - offsets[q]
                )
                if abs(d) < band[q]:
                    out[i] = True
                    break
    return out


def core_planes(
    points: np.ndarray,
    groups: list,
    normals: np.ndarray,
    offsets: np.ndarray,
    config: TwoPointConfig,
    voxels: tuple | None = None,
):
    """Planes refit to their cores: (normals (P, 3), offsets (P,) [m], refit (P,) bool).

    Args:
        points: (N, 3) points [m], best centred near the origin.
        groups: Index arrays (into ``points``), one per plane, disjoint, non-empty.
        normals: (P, 3) unit normals of the fits over all of each group's points.
        offsets: (P,) their offsets [m] in the frame of ``points``.
        config: ``border_band`` (0: no refit), ``border_min_core``, ``reassign_cell``,
            ``merge_angle_deg``, ``trim_sigmas``, ``trim_floor``, ``slice_thickness``,
            ``min_cluster_size``.
        voxels: :func:`~perception.planes.two_point_refine.point_voxels` of ``points``,
            computed when None.

    Returns:
        Per plane with ``refit`` the robust fit of its core (sign arbitrary), else the
        given normal and offset.
    """
    num = len(groups)
    normals, offsets = normals.copy(), offsets.copy()
    refit = np.zeros(num, dtype=bool)
    if config.border_band == 0 or num < 2:
        return normals, offsets, refit
    label_all = np.full(len(points), -1, dtype=np.int64)
    for k, members in enumerate(groups):
        label_all[members] = k
    _, order, starts, around = voxels if voxels is not None else point_voxels(points, config)
    cos_apart = math.cos(math.radians(config.merge_angle_deg))
    band = np.full(num, config.border_band)
    border = border_points(
        points, order, starts, around, label_all, num, normals, offsets, cos_apart, band
    )
    idx = np.flatnonzero(label_all >= 0)
    pts, label, core = np.ascontiguousarray(points[idx]), label_all[idx], ~border[idx]
    sizes = np.array([len(g) for g in groups])
    core_count = np.bincount(label[core], minlength=num)
    refit = (core_count < sizes) & (core_count >= config.min_cluster_size)
    refit &= core_count >= config.border_min_core * sizes
    if not refit.any():
        return normals, offsets, refit
    # Only the cores of the planes refit take part (the others are fitted to nothing).
    core &= refit[label]
    _, means, core_normals, _, _ = trimmed_planes(
        pts, label, core, core.copy(), num, 2, config.trim_sigmas, config.trim_floor,
        _MAD_TO_SIGMA, config.slice_thickness, _MEDIAN_BINS,
    )  # fmt: skip
    normals[refit] = core_normals[refit]
    offsets[refit] = np.einsum("ij,ij->i", core_normals[refit], means[refit])
    return normals, offsets, refit


def border_fitted_planes(
    cloud_points: np.ndarray,
    valid: np.ndarray,
    points: np.ndarray,
    groups: list,
    origins: np.ndarray | None,
    config: TwoPointConfig,
    voxels: tuple | None = None,
) -> tuple[list[Plane], np.ndarray]:
    """:class:`Plane` objects of the groups, each reporting the fit of its core.

    As :func:`~perception.planes.scanline_planes.build_planes` (inliers, centroid,
    eigenvalues, orientation towards the sensor or up), except that the normal and offset
    of each plane with a border are those of :func:`core_planes` (turned like the fit
    over all inliers), its polygon is the hull of all its inliers projected on that
    plane and its rms their distance from it. ``border_band = 0`` gives
    :func:`~perception.planes.scanline_planes.build_planes` itself.

    Args:
        cloud_points: (N, 3) points of the cloud [m], NaN rows allowed.
        valid: (M,) cloud index of each finite point, ascending.
        points: (M, 3) the finite points, centred (``cloud_points[valid]`` minus their mean).
        groups: Index arrays into ``points``, one per plane, each of at least
            ``min_cluster_size`` points, disjoint.
        origins: Per-point sensor origins (N, 3) [m] or None.
        config: Parameters (:func:`core_planes`).
        voxels: :func:`~perception.planes.two_point_refine.point_voxels` of ``points``,
            computed when None.

    Returns:
        (planes in group order, labels (N,) int32 indexing them, -1 for none).
    """
    lab = np.full(len(valid), -1, dtype=np.int64)
    for k, members in enumerate(groups):
        lab[members] = k
    num = len(groups)
    if config.border_band == 0 or num < 2:
        return build_planes(cloud_points, valid, lab, num, origins, config.min_cluster_size)
    orig = np.zeros((0, 3)) if origins is None else np.ascontiguousarray(origins, np.float64)
    members, bounds, centroids, covs, views, labels, X, Y, Z = plane_arrays(
        cloud_points, orig, valid, lab, num, config.min_cluster_size
    )
    eigvals, eigvecs = np.linalg.eigh(covs)
    normals, offsets = orient(centroids, eigvecs, views, origins is not None)
    # The centring shift (points = cloud_points[valid] - shift) in and out of the offsets.
    shift = cloud_points[valid[0]] - points[0]
    core_normals, core_offsets, refit = core_planes(
        points, groups, normals, offsets - normals @ shift, config, voxels
    )
    for k in np.flatnonzero(refit):
        n, d = core_normals[k], core_offsets[k] + float(core_normals[k] @ shift)
        if n @ normals[k] < 0:
            n, d = -n, -d
        normals[k], offsets[k] = n, d
    polygons, vb = hulls_xyz(X, Y, Z, bounds, normals, offsets)
    eigvals = np.clip(eigvals, 0.0, None)
    # Mean squared distance of the inliers from n . p = d: n^T C n + (n . centroid - d)^2.
    gap = np.einsum("ij,ij->i", normals, centroids) - offsets
    spread = np.einsum("ki,kij,kj->k", normals, covs, normals)
    rms = np.where(refit, np.sqrt(np.maximum(spread + gap**2, 0.0)), np.sqrt(eigvals[:, 0]))
    planes = planes_from_arrays(
        members, bounds, normals, offsets, centroids, eigvals, rms, polygons, vb
    )
    return planes, labels
