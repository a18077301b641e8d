"""Range images from unorganized clouds: spherical projection around a sensor origin.

Any unorganized cloud (a recorded PCD, a gridded elevation map) is binned by elevation
(rows) and azimuth (columns) around a projection centre (given, or chosen by
:func:`guess_origin`), keeping the nearest point per cell, optionally moving points that
lost their cell into an empty neighbour, and keeping the index maps both ways
(:class:`SphericalProjection`) so labels computed on the image can be returned in the
file's point order. The organized clouds of lidar sweeps and depth images are built in
:mod:`perception.range_image`, which re-exports the names here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud


@dataclass(frozen=True, eq=False)
class SphericalProjection:
    """An unorganized cloud binned into a range image, with the maps between the two."""

    cloud: PointCloud
    """Organized cloud, shape (rows, cols): row 0 is the highest elevation, column 0 the
    highest azimuth (left, as seen from the origin); empty cells are NaN."""
    source_index: np.ndarray
    """For each cell (row-major), index of the input point kept there, -1 if empty; int64."""
    cell_index: np.ndarray
    """For each input point, the cell it falls in (or was moved to, to fill a hole), -1 for
    non-finite points; int64."""
    origin: np.ndarray
    """Projection centre [m], shape (3,)."""

    def labels_to_source(self, image_labels: np.ndarray) -> np.ndarray:
        """Per-input-point labels from per-cell labels (int32, -1 = none).

        Every valid input point takes its cell's label, including points that lost the
        cell to a nearer point (callers that care can re-check those against the plane,
        see ``scripts/segment.py``).
        """
        lab = np.asarray(image_labels).reshape(-1)
        if len(lab) != len(self.source_index):
            raise PointCloudError(f"{len(lab)} labels for {len(self.source_index)} cells")
        out = np.full(len(self.cell_index), -1, dtype=np.int32)
        ok = self.cell_index >= 0
        out[ok] = lab[self.cell_index[ok]]
        return out


class _Angles:
    """Elevation / seam-free azimuth of points around an origin (helper)."""

    def __init__(self, d: np.ndarray):
        self.el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        az = np.arctan2(d[:, 1], d[:, 0])
        # Seam in the widest azimuth gap: azimuth measured from the gap's far edge.
        a_sorted = np.sort(az)
        gaps = np.diff(np.append(a_sorted, a_sorted[0] + 2 * np.pi))
        k = int(np.argmax(gaps))
        self.az = np.mod(az - a_sorted[(k + 1) % len(a_sorted)], 2 * np.pi)
        self.az_span = max(2 * np.pi - float(gaps[k]), 1e-12)
        self.el_hi = float(self.el.max())
        self.el_span = max(self.el_hi - float(self.el.min()), 1e-12)

    def size_for(self, cell: float, max_size: int) -> tuple[int, int]:
        rows = int(np.clip(np.ceil(self.el_span / cell), 1, max_size))
        cols = int(np.clip(np.ceil(self.az_span / cell), 1, max_size))
        return rows, cols

    def coords(self, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (row, column) image coordinates of the points."""
        fr = np.clip((self.el_hi - self.el) / self.el_span * rows, 0.0, rows - 1e-9)
        fc = np.clip((self.az_span - self.az) / self.az_span * cols, 0.0, cols - 1e-9)
        return fr, fc


def _nearest_per_cell(cell: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Positions (into ``cell``) of the nearest entry of each distinct cell."""
    order = np.lexsort((dist, cell))
    first = np.ones(len(order), dtype=bool)
    first[1:] = cell[order[1:]] != cell[order[:-1]]
    return order[first]


def _distinct(points: np.ndarray) -> np.ndarray:
    """Rows of ``points`` without exact repeats (gridded maps repeat points), sorted."""
    if len(points) == 0:
        return points
    p = points[np.lexsort(points.T[::-1])]
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = np.any(p[1:] != p[:-1], axis=1)
    return p[keep]


def _angular_spacing(points: np.ndarray, o: np.ndarray) -> float:
    """Typical angle between neighbouring points seen from ``o`` [rad]."""
    from scipy.spatial import cKDTree

    pts = _distinct(points)
    if len(pts) < 2:
        return 1e-3
    queries = pts[:: max(1, len(pts) // 20000)]  # a deterministic sample suffices for a median
    nn, _ = cKDTree(pts).query(queries, k=2)
    spacing = float(np.median(nn[:, 1]))
    return spacing / max(float(np.median(np.linalg.norm(pts - o, axis=1))), 1e-9)


def _separation(distinct_points: np.ndarray, o: np.ndarray) -> float:
    """Share of distinct points alone in their cell on an equal-area (sin elevation,
    azimuth) grid with as many cells as points: high when few points hide others."""
    d = distinct_points - o
    d = d[np.linalg.norm(d, axis=1) > 0]
    if len(d) == 0:
        return 0.0
    ang = _Angles(d)
    s = np.sin(ang.el)
    cell = np.sqrt(max(float(s.max() - s.min()), 1e-12) * ang.az_span / len(d))
    r = ((s.max() - s) / cell).astype(np.int64)
    c = (ang.az / cell).astype(np.int64)
    return len(np.unique(r * (int(c.max()) + 1) + c)) / len(d)


def guess_origin(cloud: PointCloud) -> np.ndarray:
    """Projection centre for :func:`spherical_projection` when none is given [m].

    The mean of the cloud's ``origins`` when they are known (exact for a single
    viewpoint). Otherwise, of two candidates, the one that separates the points better
    in angle (:func:`_separation`: the share of distinct points alone in their cell on
    an equal-area grid of as many cells as points, i.e. fewest points hidden behind
    others):

    - the frame origin ``(0, 0, 0)``, only if it lies inside the cloud's bounding box
      grown by the box's size on every side (recorded scans are usually stored in the
      sensor's or the robot's frame);
    - the centroid raised by a quarter of the bounding-box diagonal (looking down on
      the scene, which suits 2.5D elevation maps such as ANYmal's).
    """
    valid = cloud.valid
    if not valid.any():
        raise PointCloudError("cloud has no finite points")
    if cloud.origins is not None:
        o = cloud.origins[valid]
        o = o[np.all(np.isfinite(o), axis=1)]
        if len(o):
            return o.mean(axis=0)
    pts = _distinct(cloud.points[valid])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = hi - lo
    above = pts.mean(axis=0) + np.array([0.0, 0.0, 0.25 * float(np.linalg.norm(size))])
    if not (np.all(lo - size <= 0.0) and np.all(0.0 <= hi + size)):
        return above
    zero = np.zeros(3)
    return zero if _separation(pts, zero) >= _separation(pts, above) else above


def spherical_projection(
    cloud: PointCloud,
    origin: np.ndarray | None = None,
    *,
    rows: int | None = None,
    cols: int | None = None,
    cell_scale: float = 1.5,
    max_size: int = 2048,
    fill_holes: bool = True,
) -> SphericalProjection:
    """Bin an unorganized cloud into a range image around ``origin``.

    Each valid point gets elevation ``atan2(dz, hypot(dx, dy))`` and azimuth
    ``atan2(dy, dx)`` relative to the origin; the azimuth seam is put in the widest
    empty azimuth gap, so a forward-looking scan stays in one piece. Rows are equal
    elevation bins (row 0 highest, like an image and like the nodding lidar's ascending
    pitch), columns equal azimuth bins (descending azimuth). When several points fall in
    a cell the nearest one is kept (what a lidar at the origin would have seen), then
    (``fill_holes``) points that lost out may fill an empty neighbouring cell.

    Args:
        cloud: Input points (organized or not; NaN rows are skipped).
        origin: Projection centre [m]; None: :func:`guess_origin`.
        rows: Image rows; None: from the angular cell size.
        cols: Image columns; None: from the angular cell size.
        cell_scale: When ``rows``/``cols`` are not both given, the square angular cell
            is ``cell_scale`` times the points' typical angular spacing (median
            nearest-neighbour distance of the distinct points over their median range):
            1.5 keeps about two points per cell at the median range, so nearer
            surfaces share cells and farther ones get some holes.
        max_size: Upper bound on automatically chosen rows and columns.
        fill_holes: Move points that lost their cell to a nearer point into an empty
            adjacent cell (the side, top/bottom or corner neighbour on the side of the
            cell they lie in, so at most one cell from their true direction). Holes in
            a gridded map seen at equal angles are mostly such aliasing, and the
            neighbourhood-based segmenters suffer from holes.

    Returns:
        The projection (organized cloud + index maps).

    Raises:
        PointCloudError: No valid points, or bad sizes.
    """
    for name, value in (("rows", rows), ("cols", cols)):
        if value is not None and (int(value) != value or value < 1):
            raise PointCloudError(f"{name} must be a positive integer, got {value!r}")
    if not cell_scale > 0:
        raise PointCloudError(f"cell_scale must be > 0, got {cell_scale!r}")
    o = guess_origin(cloud) if origin is None else np.asarray(origin, dtype=np.float64)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise PointCloudError(f"origin must be 3 finite numbers, got {origin!r}")
    d = cloud.points - o
    dist = np.linalg.norm(d, axis=1)
    idx = np.flatnonzero(np.all(np.isfinite(d), axis=1) & (dist > 0))
    if len(idx) == 0:
        raise PointCloudError("cloud has no finite points away from the origin")
    ang = _Angles(d[idx])
    if rows is None or cols is None:
        if rows is not None:
            cell = ang.el_span / rows
        elif cols is not None:
            cell = ang.az_span / cols
        else:
            cell = cell_scale * _angular_spacing(cloud.points[idx], o)
        auto_rows, auto_cols = ang.size_for(max(cell, 1e-9), max_size)
        rows, cols = rows or auto_rows, cols or auto_cols
    rows, cols = int(rows), int(cols)
    fr, fc = ang.coords(rows, cols)
    r_i, c_i = fr.astype(np.int64), fc.astype(np.int64)
    cell = r_i * cols + c_i
    source_index = np.full(rows * cols, -1, dtype=np.int64)
    win = _nearest_per_cell(cell, dist[idx])  # positions into idx
    source_index[cell[win]] = win
    if fill_holes:
        # A point that lost its cell moves to the adjacent cell it is closest to (the
        # side, top/bottom, then corner neighbour towards its position) if that is empty.
        dr = np.where(fr - r_i >= 0.5, 1, -1)
        dc = np.where(fc - c_i >= 0.5, 1, -1)
        for step_r, step_c in ((0, 1), (1, 0), (1, 1)):
            lost = np.ones(len(idx), dtype=bool)
            lost[source_index[source_index >= 0]] = False
            lost = np.flatnonzero(lost)
            r2, c2 = r_i[lost] + step_r * dr[lost], c_i[lost] + step_c * dc[lost]
            ok = (r2 >= 0) & (r2 < rows) & (c2 >= 0) & (c2 < cols)
            lost, target = lost[ok], (r2 * cols + c2)[ok]
            empty = source_index[target] < 0
            lost, target = lost[empty], target[empty]
            win = _nearest_per_cell(target, dist[idx][lost])
            source_index[target[win]] = lost[win]
            cell[lost[win]] = target[win]
    filled = source_index >= 0
    source_index[filled] = idx[source_index[filled]]
    kept = source_index[filled]
    cell_index = np.full(len(cloud), -1, dtype=np.int64)
    cell_index[idx] = cell
    points = np.full((rows * cols, 3), np.nan)
    points[filled] = cloud.points[kept]
    origins = np.broadcast_to(o, points.shape).copy()
    if cloud.origins is not None:
        origins[filled] = cloud.origins[kept]
    image = PointCloud(points=points, shape=(rows, cols), origins=origins)
    return SphericalProjection(
        cloud=image, source_index=source_index, cell_index=cell_index, origin=o
    )


def spherical_range_image(
    cloud: PointCloud,
    origin: np.ndarray | None = None,
    *,
    rows: int | None = None,
    cols: int | None = None,
    cell_scale: float = 1.5,
    max_size: int = 2048,
    fill_holes: bool = True,
) -> PointCloud:
    """Organized cloud of :func:`spherical_projection` (use that for the index maps)."""
    return spherical_projection(
        cloud,
        origin,
        rows=rows,
        cols=cols,
        cell_scale=cell_scale,
        max_size=max_size,
        fill_holes=fill_holes,
    ).cloud


__all__ = ["SphericalProjection", "guess_origin", "spherical_projection", "spherical_range_image"]
