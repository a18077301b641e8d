"""Isolated-return removal for lidar clouds: spurious returns and mixed pixels (ours).

A real Hokuyo URG-04LX reports mixed pixels (a beam straddling a depth edge returns a range
between foreground and background) and, rarely, spurious returns (dust, reflections, a
failing sensor); the simulated lidar models both (``sim.lidar``: ``mixed_pixel_prob``,
``outlier_prob``). Either kind is a point with no surface around it: its neighbours in
the scan see a surface at a different range. The papers this project follows (Oßwald et
al. 2011, Zhang & Xiao 2011, Hegde & Ye 2009) do not filter them; the scan-line grouping
and region growing then take them into lines and planes, and a few stray points widen a
convex outline by several centimetres. This module removes them before segmentation.

Organized clouds (rows = scan lines, columns = beams): a point is kept when at least
``min_neighbours`` of the valid points in a ``(2 * half_rows + 1) x (2 * half_cols + 1)``
window around it lie within ``tau(r) = distance_floor + distance_per_metre * r`` [m] of it
(3D), ``r`` being its range from the sensor origin (the cloud's ``origins``; without them
the distance from the world origin is used, which only loosens the test). The window is 3
lines by 5 beams by default: with the URG-04LX's 0.33 deg beam and our ~0.46 deg line
spacing, neighbours on a surface seen at 3 m and 60 deg incidence are 2-6 cm apart, well
inside ``tau(3 m) = 12 cm``, while a spurious return uniform in the sensor's 0.02-5.6 m
range lands within ``tau`` of its neighbours' surface with probability ~``2 tau / 5.6``
(~4 %), and then it is close to the surface anyway. This is PCL's radius outlier removal
(``pcl::RadiusOutlierRemoval``) restricted to image neighbours, with a range-proportional
radius. Unorganized clouds use the same count within ``distance_floor`` +
``distance_per_metre`` times the range among all points (a k-d tree).

Thresholds (ours, none from the papers): ``half_rows`` 1, ``half_cols`` 2,
``min_neighbours`` 2, ``distance_floor`` 0.03 m, ``distance_per_metre`` 0.03 m/m.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from models.errors import ConfigError
from models.validate import check_integer, check_range
from perception.cloud import PointCloud


@dataclass(frozen=True, kw_only=True)
class OutlierConfig:
    """Thresholds of :func:`remove_outliers` (ours; see the module docstring)."""

    half_rows: int = 1
    """Window half-height in scan lines (rows) [-]."""
    half_cols: int = 2
    """Window half-width in beams (columns) [-]."""
    min_neighbours: int = 2
    """Least number of close neighbours a kept point has [-]."""
    distance_floor: float = 0.03
    """Neighbour distance at zero range [m]."""
    distance_per_metre: float = 0.03
    """Neighbour distance growth with the point's range [m/m]."""

    def __post_init__(self):
        for name, lo, hi in (
            ("half_rows", 0, 10),
            ("half_cols", 0, 10),
            ("min_neighbours", 1, 100),
        ):
            check_integer(f"outliers.{name}", getattr(self, name), lo, hi)
        if self.half_rows == 0 and self.half_cols == 0:
            raise ConfigError("outliers.half_cols", 0, "> 0 when half_rows is 0 (empty window)")
        for name in ("distance_floor", "distance_per_metre"):
            check_range(f"outliers.{name}", getattr(self, name), 0, 1)
        if self.distance_floor == 0 and self.distance_per_metre == 0:
            raise ConfigError("outliers.distance_floor", 0.0, "> 0 when distance_per_metre is 0")


def _ranges(cloud: PointCloud) -> np.ndarray:
    """Range of each point from its sensor origin (world origin when unknown), (N,) [m]."""
    ref = cloud.origins if cloud.origins is not None else np.zeros_like(cloud.points)
    return np.linalg.norm(cloud.points - ref, axis=1)


def close_neighbours(cloud: PointCloud, config: OutlierConfig | None = None) -> np.ndarray:
    """Number of close neighbours of every point, (N,) int (0 for invalid points)."""
    cfg = config if config is not None else OutlierConfig()
    valid = cloud.valid
    tau = cfg.distance_floor + cfg.distance_per_metre * _ranges(cloud)
    count = np.zeros(len(cloud), int)
    if cloud.shape is None:
        from scipy.spatial import cKDTree

        idx = np.flatnonzero(valid)
        if len(idx) == 0:
            return count
        pts = cloud.points[idx]
        tree = cKDTree(pts)
        hits = tree.query_ball_point(pts, r=tau[idx], return_length=True)
        count[idx] = np.asarray(hits, int) - 1  # the point itself
        return count
    rows, cols = cloud.shape
    grid = cloud.points.reshape(rows, cols, 3)
    hr, hc = cfg.half_rows, cfg.half_cols
    padded = np.full((rows + 2 * hr, cols + 2 * hc, 3), np.nan)
    padded[hr : hr + rows, hc : hc + cols] = grid
    tau_grid = tau.reshape(rows, cols)
    out = np.zeros((rows, cols), int)
    for dr in range(-hr, hr + 1):
        for dc in range(-hc, hc + 1):
            if dr == 0 and dc == 0:
                continue
            other = padded[hr + dr : hr + dr + rows, hc + dc : hc + dc + cols]
            d = np.linalg.norm(other - grid, axis=2)  # NaN where either is missing
            out += d <= tau_grid  # NaN compares False
    count[:] = out.reshape(-1)
    count[~valid] = 0
    return count


def remove_outliers(
    cloud: PointCloud, config: OutlierConfig | None = None
) -> tuple[PointCloud, np.ndarray]:
    """``cloud`` with isolated points set to NaN (no return), organization kept.

    Args:
        cloud: A world-frame cloud, organized (lidar range image) or not.
        config: Thresholds; defaults to :class:`OutlierConfig()`.

    Returns:
        ``(filtered, removed)``: the cloud with the removed rows NaN (same shape, origins and
        camera fields), and the (N,) boolean mask of the removed points.
    """
    cfg = config if config is not None else OutlierConfig()
    removed = cloud.valid & (close_neighbours(cloud, cfg) < cfg.min_neighbours)
    if not removed.any():
        return cloud, removed
    points = cloud.points.copy()
    points[removed] = np.nan
    return dataclasses.replace(cloud, points=points), removed


__all__ = ["OutlierConfig", "close_neighbours", "remove_outliers"]
