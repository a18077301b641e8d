"""Organized clouds (range images) from lidar sweeps, depth images and unorganized points.

The organized segmenters (scan-line grouping, line-based region growing, normalized
cuts) need image neighbourhoods. This module builds them three ways:

- :func:`sweep_to_range_image` — a nodding 2D lidar: per-line ranges and sensor poses
  become a world-frame cloud with one row per scan line (sorted by pitch) and one column
  per beam (ascending beam angle); :func:`range_image_ranges` is its inverse.
- :func:`depth_to_cloud` — a planar-z depth image from a pinhole camera.
- :func:`spherical_projection` / :func:`spherical_range_image` — any unorganized cloud,
  binned by elevation (rows) and azimuth (columns) around a sensor origin, keeping the
  nearest point per cell and the index maps back to the input points, so labels
  computed on the image can be returned in the file's point order.
  These live in :mod:`perception.spherical_projection` and are re-exported here.

Frames: lidar frame — beams lie in its x-y plane, beam angle ``a`` [rad] points along
``(cos a, sin a, 0)``; camera frame — z forward, x right, y down (OpenCV; MuJoCo
cameras look along -z with y up, so a MuJoCo pose needs ``diag(1, -1, -1)`` applied to
its rotation first).
"""

from __future__ import annotations

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud
from perception.spherical_projection import (
    SphericalProjection,
    guess_origin,
    spherical_projection,
    spherical_range_image,
)

_ORTHONORMAL_TOL = 1e-6  # max |R^T R - I| entry accepted for a pose rotation


# ------------------------------------------------------------------------ lidar sweeps


def _check_poses(T: np.ndarray, name: str, n: int | None = None) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or (n is not None and len(T) != n):
        want = f"({n}, 4, 4)" if n is not None else "(L, 4, 4)"
        raise PointCloudError(f"{name} must have shape {want}, got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise PointCloudError(f"{name} has non-finite entries")
    R = T[:, :3, :3]
    err = np.abs(np.einsum("lji,ljk->lik", R, R) - np.eye(3)).max(initial=0.0)
    if err > _ORTHONORMAL_TOL:
        raise PointCloudError(f"{name} rotations are not orthonormal (max error {err:.2e})")
    return T


def line_pitch(T_world_sensor_per_line: np.ndarray) -> np.ndarray:
    """Pitch of each scan line [rad]: how far the lidar's x axis points below horizontal.

    ``pitch = -asin(R_world_sensor[2, 0])``, i.e. the rotation about the sensor's y axis
    in a Z-Y-X (yaw-pitch-roll) decomposition; positive looks down, as in
    :func:`perception.synthetic.nodding_lidar_scan`.
    """
    T = _check_poses(T_world_sensor_per_line, "T_world_sensor_per_line")
    return -np.arcsin(np.clip(T[:, 2, 0], -1.0, 1.0))


def sweep_line_order(T_world_sensor_per_line: np.ndarray) -> np.ndarray:
    """Row order of a sweep: stable argsort of the lines by ascending :func:`line_pitch`."""
    return np.argsort(line_pitch(T_world_sensor_per_line), kind="stable")


def sweep_to_range_image(
    ranges: np.ndarray,
    T_world_sensor_per_line: np.ndarray,
    beam_angles: np.ndarray,
    *,
    min_range: float = 0.0,
    max_range: float = np.inf,
) -> PointCloud:
    """Organized world-frame cloud from a nodding 2D lidar sweep.

    Point ``(l, b)`` is ``T_world_sensor[l] @ (r cos a_b, r sin a_b, 0, 1)`` with
    ``r = ranges[l, b]``. Rows are the scan lines sorted by ascending pitch
    (:func:`sweep_line_order`), columns the beams sorted by ascending beam angle, so the
    image does not depend on the order the lines were recorded in.

    Args:
        ranges: Measured ranges, shape (L, B) [m]. NaN, inf, ``<= min_range`` or
            ``> max_range`` mean no return and give NaN points.
        T_world_sensor_per_line: Lidar pose for each line, shape (L, 4, 4).
        beam_angles: Beam angle in the lidar's x-y plane, shape (B,) [rad].
        min_range: Returns at or below this are invalid [m].
        max_range: Returns beyond this are invalid [m].

    Returns:
        Organized cloud, ``shape=(L, B)``, with ``origins`` = each line's sensor
        position (also for pixels without a return).

    Raises:
        PointCloudError: Inconsistent shapes or non-rigid poses.
    """
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(beam_angles, dtype=np.float64)
    if r.ndim != 2:
        raise PointCloudError(f"ranges must have shape (L, B), got {r.shape}")
    if a.shape != (r.shape[1],) or not np.all(np.isfinite(a)):
        raise PointCloudError(f"beam_angles must be {r.shape[1]} finite angles, got {a.shape}")
    T = _check_poses(T_world_sensor_per_line, "T_world_sensor_per_line", len(r))
    rows = sweep_line_order(T)
    cols = np.argsort(a, kind="stable")
    r, T, a = r[rows][:, cols], T[rows], a[cols]
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(r) | (r <= min_range) | (r > max_range)
    r = np.where(bad, np.nan, r)
    dirs_in_sensor = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (B, 3)
    dirs_in_world = np.einsum("lij,bj->lbi", T[:, :3, :3], dirs_in_sensor)  # (L, B, 3)
    origins = np.broadcast_to(T[:, None, :3, 3], dirs_in_world.shape)
    points = origins + dirs_in_world * r[..., None]
    return PointCloud(
        points=points.reshape(-1, 3), shape=r.shape, origins=origins.reshape(-1, 3).copy()
    )


def range_image_ranges(cloud: PointCloud) -> np.ndarray:
    """Ranges of an organized cloud with origins: ``|p - origin|``, shape (rows, cols) [m].

    The inverse of :func:`sweep_to_range_image` (NaN where there is no return).

    Raises:
        PointCloudError: The cloud is not organized or has no origins.
    """
    if cloud.shape is None or cloud.origins is None:
        raise PointCloudError("range_image_ranges needs an organized cloud with origins")
    return np.linalg.norm(cloud.points - cloud.origins, axis=1).reshape(cloud.shape)


# ------------------------------------------------------------------------ depth images


def depth_to_cloud(
    depth: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    T_world_camera: np.ndarray,
    max_depth: float | None = None,
) -> PointCloud:
    """Organized world-frame cloud from a planar-z depth image (pinhole model).

    Pixel ``(v, u)`` (row, column; pixel centres at integer coordinates, OpenCV) with depth
    ``z`` is ``((u - cx) z / fx, (v - cy) z / fy, z)`` in the camera frame (z forward,
    x right, y down), then mapped by ``T_world_camera``.

    Args:
        depth: Depth along the optical axis, shape (H, W) [m]; non-finite or ``<= 0``
            means no measurement.
        intrinsics: ``(fx, fy, cx, cy)`` [px].
        T_world_camera: Camera pose, 4x4.
        max_depth: Depths beyond this are treated as no measurement [m] (None: keep all).

    Returns:
        Cloud with ``shape=(H, W)``, ``origins`` = the camera position, and
        ``T_world_camera`` / ``intrinsics`` set; invalid pixels are NaN rows.

    Raises:
        PointCloudError: Bad image shape, intrinsics or pose.
    """
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise PointCloudError(f"depth must be an (H, W) image, got shape {z.shape}")
    try:
        fx, fy, cx, cy = (float(v) for v in intrinsics)
    except (TypeError, ValueError):
        raise PointCloudError(f"intrinsics must be (fx, fy, cx, cy), got {intrinsics!r}") from None
    if not (fx > 0 and fy > 0 and np.isfinite([fx, fy, cx, cy]).all()):
        raise PointCloudError(f"intrinsics need fx, fy > 0 and finite values, got {intrinsics}")
    T = _check_poses(np.asarray(T_world_camera, dtype=np.float64)[None], "T_world_camera")[0]
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(z) | (z <= 0)
        if max_depth is not None:
            bad |= z > max_depth
    z = np.where(bad, np.nan, z)
    v, u = np.mgrid[0 : z.shape[0], 0 : z.shape[1]].astype(np.float64)
    points_in_camera = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=-1).reshape(-1, 3)
    points_in_world = points_in_camera @ T[:3, :3].T + T[:3, 3]
    return PointCloud(
        points=points_in_world,
        shape=z.shape,
        origins=np.broadcast_to(T[:3, 3], points_in_world.shape).copy(),
        T_world_camera=T,
        intrinsics=(fx, fy, cx, cy),
    )


__all__ = [
    "SphericalProjection",
    "depth_to_cloud",
    "guess_origin",
    "line_pitch",
    "range_image_ranges",
    "spherical_projection",
    "spherical_range_image",
    "sweep_line_order",
    "sweep_to_range_image",
]
