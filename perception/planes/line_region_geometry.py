"""Along-ray plane geometry for organized depth and range images.

Range noise displaces a point along its viewing ray, so the organized segmenters measure
residuals along the rays and fit planes by least squares along them: the sensor depth of
each point and its origin (:func:`sensor_depth`), a NaN-aware median filter
(:func:`nan_median_filter`), the along-ray plane fit (:func:`fit_plane_along_rays`,
:func:`ray_plane`), along-ray residuals to one plane or one plane per point
(:func:`ray_residuals`, :func:`ray_residuals_many`), the range-noise estimate from
3 x 3 neighbourhoods (:func:`estimate_noise`; step 2 of the method in
:mod:`perception.planes.line_region_growing`, which names the papers and thresholds) and
the move of border pixels to the neighbouring plane with the smaller along-ray residual
(:func:`compete_boundaries`, step 7).

Used by line-segment region growing (:mod:`perception.planes.line_region_growing`, config
in :mod:`perception.planes.line_region_config`) and normalized cuts
(:mod:`perception.planes.ncuts`).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from perception.cloud import PointCloud
from perception.planes.base import Plane, hull_polygon, make_plane

_MIN_COS = 0.05
"""Smallest |cos| between a ray and a plane normal used in along-ray residuals."""


def sensor_depth(cloud: PointCloud) -> tuple[np.ndarray, np.ndarray]:
    """Depth per point and the sensor position each point was seen from.

    Depth images (``T_world_camera`` set) give the camera-frame z; lidar clouds give the
    range from the per-point origin; clouds with neither are assumed seen from (0, 0, 0)
    (the PCD default viewpoint).

    Returns:
        (depth (N,) [m], NaN where invalid; origins_in_world (N, 3) [m]).
    """
    pts = cloud.points
    if cloud.T_world_camera is not None:
        T = np.asarray(cloud.T_world_camera, dtype=np.float64)
        origins = np.broadcast_to(T[:3, 3], pts.shape)
        depth = (pts - T[:3, 3]) @ T[:3, 2]
    else:
        origins = cloud.origins if cloud.origins is not None else np.zeros_like(pts)
        depth = np.linalg.norm(pts - origins, axis=1)
    return depth, origins


def nan_median_filter(image: np.ndarray, size: int) -> np.ndarray:
    """Median of the finite values in each size x size window; NaN pixels stay NaN."""
    if size == 1:
        return image.copy()
    h = size // 2
    padded = np.pad(image, h, constant_values=np.nan)
    windows = sliding_window_view(padded, (size, size))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = np.nanmedian(windows.reshape(*image.shape, -1), axis=-1)
    out[~np.isfinite(image)] = np.nan
    return out


def fit_plane_along_rays(points: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, float]:
    """Plane minimizing range (along-ray) residuals of points seen from ``origin``.

    Range noise displaces points along their rays, which biases a total-least-squares fit
    towards the ray direction (a tread seen at a grazing angle tilts). Writing the plane as
    ``a . q = 1`` for ``q = p - origin`` (``a = n / (d - n . origin)``), the range of a
    point on ray ``u`` is ``1 / (a . u)``; to first order the range residual is
    ``t (a . q - 1)`` for range ``t``, so the fit is the weighted linear least squares
    ``min_a sum t^2 (a . q - 1)^2``.

    Args:
        points: (N, 3) points [m], N >= 3.
        origin: (3,) sensor position [m] (the mean origin for a moving lidar).

    Returns:
        (unit normal pointing towards the origin, offset [m]) with ``normal @ p == offset``.
    """
    q = np.asarray(points, dtype=np.float64) - origin
    t2 = np.sum(q * q, axis=1)
    A = (q * t2[:, None]).T @ q
    a = np.linalg.lstsq(A, q.T @ t2, rcond=None)[0]
    scale = float(np.linalg.norm(a))
    normal = -a / scale  # a points away from the origin (a . q = 1 > 0 on the plane)
    return normal, float(normal @ origin - 1.0 / scale)


def ray_plane(
    points: np.ndarray, inliers: np.ndarray, origin: np.ndarray, fit: np.ndarray | None = None
) -> Plane:
    """:func:`make_plane` with normal and offset from :func:`fit_plane_along_rays`.

    Args:
        points: (N, 3) points [m]; inliers: indices of the plane's points.
        origin: (3,) sensor position [m].
        fit: Indices the normal and offset are fitted to (default: ``inliers``); the
            outline and rms still cover all inliers.
    """
    plane = make_plane(points, inliers, viewpoint=origin)
    pts = points[plane.inliers]
    normal, offset = fit_plane_along_rays(pts if fit is None else points[fit], origin)
    d = pts @ normal - offset
    return dataclasses.replace(
        plane,
        normal=normal,
        offset=offset,
        rms=float(np.sqrt(np.mean(d * d))),
        polygon=hull_polygon(pts, normal, offset),
    )


def ray_residuals(points, rays, normal, offset) -> np.ndarray:
    """Distances [m] from points to a plane measured along their viewing rays.

    Range noise acts along the ray, so this residual has the same spread on a frontal riser
    and on a tread seen at a grazing angle (a perpendicular distance would not).
    """
    cos = np.maximum(np.abs(rays @ normal), _MIN_COS)
    return (points @ normal - offset) / cos


def estimate_noise(grid: np.ndarray, rays: np.ndarray, sigma_min: float) -> float:
    """Range-noise std [m] from plane fits to every complete 3 x 3 neighbourhood.

    Args:
        grid: Points as a (rows, cols, 3) image, NaN where invalid [m].
        rays: Unit viewing rays, same shape.
        sigma_min: Floor of the estimate [m].
    """
    rows, cols = grid.shape[:2]
    if rows < 3 or cols < 3:
        return sigma_min
    win = sliding_window_view(grid, (3, 3), axis=(0, 1)).reshape(-1, 3, 9)
    wray = sliding_window_view(rays, (3, 3), axis=(0, 1)).reshape(-1, 3, 9)
    ok = np.all(np.isfinite(win), axis=(1, 2))
    win, wray = win[ok], wray[ok]
    if len(win) == 0:
        return sigma_min
    centered = win - win.mean(axis=2, keepdims=True)
    _, vec = np.linalg.eigh(centered @ centered.transpose(0, 2, 1) / 9.0)
    normal = vec[:, :, 0]
    perp = np.einsum("kij,ki->kj", centered, normal)
    cos = np.maximum(np.abs(np.einsum("kij,ki->kj", wray, normal)), _MIN_COS)
    rms = np.sqrt(np.mean((perp / cos) ** 2, axis=1))
    sigma = float(np.median(rms) * np.sqrt(9.0 / 6.0))
    return max(sigma, sigma_min)


def compete_boundaries(labels, normals, offsets, points, rays, shape, iterations=3):
    """Move labelled pixels to a 4-neighbour's plane when that plane fits them better.

    Pixels next to a crease lie within the noise bound of both planes; the one with the
    smaller along-ray residual wins.

    Args:
        labels: Plane index per pixel (N,), -1 for none.
        normals: (K, 3) plane normals; offsets: (K,) offsets [m] (same frame as points).
        points: (N, 3) points [m]; rays: (N, 3) unit viewing rays.
        shape: (rows, cols) of the image.
        iterations: Rounds of one-pixel moves.

    Returns:
        New labels (N,).
    """
    rows, cols = shape
    lab = labels.copy()

    def residual(flat, g):
        return np.abs(ray_residuals_many(points[flat], rays[flat], normals[g], offsets[g]))

    for _ in range(iterations):
        own = np.flatnonzero(lab >= 0)
        best_res = np.full(len(lab), np.inf)
        best_res[own] = residual(own, lab[own])
        best_lab = lab.copy()
        grid = lab.reshape(rows, cols)
        for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            nb = np.full((rows, cols), -1)
            nb[max(-dr, 0) : rows + min(-dr, 0), max(-dc, 0) : cols + min(-dc, 0)] = grid[
                max(dr, 0) : rows + min(dr, 0), max(dc, 0) : cols + min(dc, 0)
            ]
            flat = np.flatnonzero(((grid >= 0) & (nb >= 0) & (nb != grid)).reshape(-1))
            if len(flat) == 0:
                continue
            g = nb.reshape(-1)[flat]
            res = residual(flat, g)
            better = res < best_res[flat]
            best_res[flat[better]] = res[better]
            best_lab[flat[better]] = g[better]
        if np.array_equal(best_lab, lab):
            break
        lab = best_lab
    return lab


def ray_residuals_many(points, rays, normals, offsets) -> np.ndarray:
    """Along-ray residuals [m] of points (N, 3) to one plane each (normals (N, 3))."""
    cos = np.maximum(np.abs(np.sum(rays * normals, axis=1)), _MIN_COS)
    return (np.sum(points * normals, axis=1) - offsets) / cos


__all__ = [
    "compete_boundaries",
    "estimate_noise",
    "fit_plane_along_rays",
    "nan_median_filter",
    "ray_plane",
    "ray_residuals",
    "ray_residuals_many",
    "sensor_depth",
]
