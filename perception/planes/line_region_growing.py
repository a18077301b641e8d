"""Plane segmentation of organized depth/range images by line-segment region growing.

Follows the stereo stair-detection method of Zhang & Xiao (2011), whose plane extraction is
the scan-line grouping of Jiang & Bunke ("Fast segmentation of range images into planar
regions by scan line grouping", 1994) applied to a stereo depth image. We could not
retrieve the papers' full text (only abstracts), so the steps below are our reading and
every numeric threshold is ours; each is tied to the estimated noise as the papers do.

1. *Pre-filtering* - the depth image is median filtered (``median_size`` x ``median_size``,
   NaN-aware, default 3 x 3). Each filtered depth is put back on the pixel's own viewing
   ray, so the filter works for pinhole depth images (depth = camera z) and lidar range
   images (depth = range from the per-point origin).
2. *Noise estimate* - a plane is fitted to every complete 3 x 3 neighbourhood of the raw
   image; ``sigma_raw`` is the median rms residual measured *along the viewing rays*
   (range noise acts along the ray, so a grazing tread and a frontal riser give the same
   value; perpendicular residuals would not), corrected for the 3 fitted degrees of
   freedom and floored at ``sigma_min`` (2 mm). The filtered image's noise is
   ``sigma = sigma_raw * sqrt(pi / (2 n))`` (efficiency of the median of n pixels). All
   residuals below are along-ray residuals.
3. *Line segments* - each image row is cut at invalid pixels and depth jumps
   (``jump_rel`` = 5 % of the depth) and split recursively at the point farthest from the
   chord while that distance exceeds ``split_k`` (4) * sigma; segments shorter than
   ``min_segment_points`` (3) are dropped.
4. *Links* - each segment knows its left/right neighbours in its row and its upper/lower
   neighbours: segments of the adjacent rows overlapping it in columns.
5. *Seeds* - triples of mutually overlapping segments in three adjacent rows, each with at
   least ``seed_min_points`` (8) points, that are coplanar: the plane through them has
   rms <= ``seed_k`` (2) * sigma and max residual <= ``max_k`` (6) * sigma (three lines of
   one plane have equal slopes and equally spaced intercepts, which is what this tests).
   Seeds sit in a priority queue ordered by rms (best fit first).
6. *Region growing* - from the best unused seed, neighbouring unassigned segments join the
   region if their residuals to its current least-squares plane have rms <= ``grow_k``
   (2.5) * sigma, max <= ``max_k`` * sigma and mean <= (``bias_k`` (4) / sqrt(n) +
   ``bias_floor_k`` (0.5)) * sigma for the segment's n points (our addition: under 1-3 cm
   lidar noise a riser row next to a tread passes the rms test but is offset as a whole),
   and the refitted region keeps rms <= ``region_k`` (2) * sigma (our addition: stops a
   small region creeping over a crease row by row).
7. *Edge trimming* - pixels with residual > ``trim_k`` (3) * sigma are removed, first on
   the filtered then on the raw points (the filter can move a pixel behind an occlusion
   edge onto the front surface), refitting each time (``trim_iterations``). Pixels on a
   region border then move to a neighbouring region's plane if it fits them better
   (:func:`compete_boundaries`, our addition for pixels at creases), and regions with at
   least ``min_region_points`` (50) points become planes, fitted to the raw points by
   least squares along the rays (:func:`fit_plane_along_rays`: total least squares tilts
   a grazing tread under range noise).

Module layout: the thresholds are :class:`LineRegionConfig`
(:mod:`perception.planes.line_region_config`), the along-ray geometry (depth, median
filter, plane fit, residuals, noise estimate, boundary competition) is in
:mod:`perception.planes.line_region_geometry`; this module holds the segmenter (row
splitting, seeds, growth, trimming) and re-exports both.
"""

from __future__ import annotations

import heapq
import time

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud
from perception.planes.base import Segmentation
from perception.planes.line_region_config import LineRegionConfig
from perception.planes.line_region_geometry import (
    _MIN_COS,
    compete_boundaries,
    estimate_noise,
    fit_plane_along_rays,
    nan_median_filter,
    ray_plane,
    ray_residuals,
    ray_residuals_many,
    sensor_depth,
)


def split_row(points, rays, valid, depth, cfg, sigma):
    """Cut one image row into straight 3-D line segments.

    The distance from the chord is measured along each point's ray (perpendicular distance
    over the sine of the ray-chord angle), i.e. in range units like ``sigma``.

    Returns:
        List of (start, stop) column ranges (stop exclusive).
    """
    cols = len(points)
    breaks = np.flatnonzero(~valid)
    runs, start = [], 0
    for b in [*breaks.tolist(), cols]:
        if b > start:
            runs.append((start, b))
        start = b + 1
    pieces = []
    for a, b in runs:
        d = depth[a:b]
        jumps = np.flatnonzero(np.abs(np.diff(d)) > cfg.jump_rel * np.minimum(d[:-1], d[1:]))
        edges = [a, *(a + jumps + 1).tolist(), b]
        pieces.extend(zip(edges[:-1], edges[1:], strict=True))
    threshold = cfg.split_k * sigma
    out = []
    stack = pieces[::-1]
    while stack:
        a, b = stack.pop()
        if b - a < cfg.min_segment_points:
            continue
        p = points[a:b]
        chord = p[-1] - p[0]
        length = np.linalg.norm(chord)
        rel = p - p[0]
        if length > 0:
            w = chord / length
            sin = np.maximum(np.linalg.norm(np.cross(rays[a:b], w), axis=1), _MIN_COS)
            dist = np.linalg.norm(np.cross(rel, w), axis=1) / sin
        else:
            dist = np.linalg.norm(rel, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > threshold and 0 < k < b - a - 1:
            stack.append((a + k + 1, b))
            stack.append((a, a + k + 1))
        else:
            out.append((a, b))
    return out


class _Moments:
    """Running sums of points for incremental least-squares plane fits."""

    def __init__(self):
        self.n, self.s, self.ss, self.uu = 0, np.zeros(3), np.zeros((3, 3)), np.zeros((3, 3))

    def copy(self) -> _Moments:
        out = _Moments()
        out.n, out.s, out.ss, out.uu = self.n, self.s.copy(), self.ss.copy(), self.uu.copy()
        return out

    def add(self, p: np.ndarray, u: np.ndarray):
        self.n += len(p)
        self.s += p.sum(axis=0)
        self.ss += p.T @ p
        self.uu += u.T @ u

    def plane(self) -> tuple[np.ndarray, float, float]:
        """(normal, offset, approximate rms along the rays [m]) of the TLS plane.

        The ray rms is the perpendicular rms over the rms cosine between rays and normal.
        """
        mean = self.s / self.n
        cov = self.ss / self.n - np.outer(mean, mean)
        lam, vec = np.linalg.eigh(cov)
        normal = vec[:, 0]
        cos = max(float(np.sqrt(max(normal @ self.uu @ normal / self.n, 0.0))), _MIN_COS)
        return normal, float(normal @ mean), float(np.sqrt(max(lam[0], 0.0))) / cos


def _residual_test(p, u, normal, offset, rms_max, abs_max, sigma, bias_k, bias_floor) -> bool:
    """Growth error test of a segment against a region plane (see the module docstring)."""
    d = ray_residuals(p, u, normal, offset)
    bias_max = (bias_k / np.sqrt(len(d)) + bias_floor) * sigma
    return bool(
        np.sqrt(np.mean(d * d)) <= rms_max
        and np.max(np.abs(d)) <= abs_max
        and abs(np.mean(d)) <= bias_max
    )


def segment(cloud: PointCloud, config: LineRegionConfig | None = None) -> Segmentation:
    """Segment an organized depth or range image into planes by line-segment region growing.

    Args:
        cloud: Organized cloud (``shape`` set), points in the world frame [m].
        config: Thresholds; defaults to :class:`LineRegionConfig`.

    Returns:
        Segmentation with method ``"line_region"``; ``extra`` holds the noise estimate
        ``sigma`` [m] and the numbers of segments and seeds.

    Raises:
        PointCloudError: If the cloud is not organized.
    """
    cfg = config or LineRegionConfig()
    if not cloud.organized:
        raise PointCloudError("line_region needs an organized cloud (shape=(rows, cols))")
    t0 = time.perf_counter()
    rows, cols = cloud.shape
    depth, origins = sensor_depth(cloud)
    valid = cloud.valid & np.isfinite(depth) & (depth > 0)
    depth = np.where(valid, depth, np.nan)
    filt = nan_median_filter(depth.reshape(rows, cols), cfg.median_size).reshape(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        pts = origins + (cloud.points - origins) * (filt / depth)[:, None]
    pts[~valid] = np.nan
    ref = np.nanmean(pts, axis=0) if valid.any() else np.zeros(3)
    local = pts - ref  # centred coordinates keep the moment sums well conditioned
    grid = local.reshape(rows, cols, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        rays = (cloud.points - origins) / np.linalg.norm(cloud.points - origins, axis=1)[:, None]
    rays[~valid] = np.nan
    ray_grid = rays.reshape(rows, cols, 3)
    raw = np.where(valid[:, None], cloud.points - ref, np.nan).reshape(rows, cols, 3)
    # Noise of the filtered points: raw noise times the median's efficiency sqrt(pi / 2n).
    shrink = np.sqrt(np.pi / (2.0 * cfg.median_size**2)) if cfg.median_size > 1 else 1.0
    sigma_raw = estimate_noise(raw, ray_grid, cfg.sigma_min)
    sigma = float(max(sigma_raw * shrink, cfg.sigma_min))
    raw = raw.reshape(-1, 3)

    # Line segments per row, as flat index ranges.
    seg_row, seg_a, seg_b = [], [], []
    vgrid, dgrid = valid.reshape(rows, cols), filt.reshape(rows, cols)
    for r in range(rows):
        for a, b in split_row(grid[r], ray_grid[r], vgrid[r], dgrid[r], cfg, sigma):
            seg_row.append(r)
            seg_a.append(a)
            seg_b.append(b)
    seg_row, seg_a, seg_b = np.array(seg_row), np.array(seg_a), np.array(seg_b)
    n_seg = len(seg_row)
    seg_pts = [grid[r, a:b] for r, a, b in zip(seg_row, seg_a, seg_b, strict=True)]
    seg_ray = [ray_grid[r, a:b] for r, a, b in zip(seg_row, seg_a, seg_b, strict=True)]
    seg_len = seg_b - seg_a

    # Link structure: left/right in the row, upper/lower by column overlap.
    neighbours: list[list[int]] = [[] for _ in range(n_seg)]
    lower: list[list[int]] = [[] for _ in range(n_seg)]
    row_ids = [np.flatnonzero(seg_row == r) for r in range(rows)]
    for r in range(rows):
        ids = row_ids[r]
        for i, j in zip(ids[:-1], ids[1:], strict=True):
            neighbours[i].append(j)
            neighbours[j].append(i)
        if r + 1 < rows and len(ids) and len(row_ids[r + 1]):
            nxt = row_ids[r + 1]
            overlap = (seg_a[ids][:, None] < seg_b[nxt][None, :]) & (
                seg_a[nxt][None, :] < seg_b[ids][:, None]
            )
            for i, j in zip(*np.nonzero(overlap), strict=True):
                u, v = int(ids[i]), int(nxt[j])
                neighbours[u].append(v)
                neighbours[v].append(u)
                lower[u].append(v)

    # Seeds: coplanar triples in three adjacent rows, best fit first.
    seeds = []
    tol_seed, tol_max, tol_grow = cfg.seed_k * sigma, cfg.max_k * sigma, cfg.grow_k * sigma
    tol_region = cfg.region_k * sigma
    for s in range(n_seg):
        if seg_len[s] < cfg.seed_min_points:
            continue
        for t in lower[s]:
            if seg_len[t] < cfg.seed_min_points:
                continue
            for u in lower[t]:
                if seg_len[u] < cfg.seed_min_points:
                    continue
                if not (seg_a[s] < seg_b[u] and seg_a[u] < seg_b[s]):
                    continue
                m = _Moments()
                for k in (s, t, u):
                    m.add(seg_pts[k], seg_ray[k])
                normal, offset, rms = m.plane()
                if rms > tol_seed:
                    continue
                p = np.concatenate([seg_pts[s], seg_pts[t], seg_pts[u]])
                ray = np.concatenate([seg_ray[s], seg_ray[t], seg_ray[u]])
                if np.max(np.abs(ray_residuals(p, ray, normal, offset))) <= tol_max:
                    seeds.append((rms, -m.n, s, t, u))
    heapq.heapify(seeds)
    n_seeds = len(seeds)

    # Region growing from the best unused seed.
    owner = np.full(n_seg, -1, dtype=np.int64)
    regions: list[list[int]] = []
    while seeds:
        _, _, s, t, u = heapq.heappop(seeds)
        if owner[s] >= 0 or owner[t] >= 0 or owner[u] >= 0:
            continue
        rid = len(regions)
        members = [s, t, u]
        owner[members] = rid
        m = _Moments()
        for k in members:
            m.add(seg_pts[k], seg_ray[k])
        changed = True
        while changed:
            changed = False
            normal, offset, _ = m.plane()
            frontier = sorted({v for k in members for v in neighbours[k] if owner[v] < 0})
            queue = list(frontier)
            seen = set(queue)
            while queue:
                v = queue.pop(0)
                if owner[v] >= 0:
                    continue
                if not _residual_test(
                    seg_pts[v],
                    seg_ray[v],
                    normal,
                    offset,
                    tol_grow,
                    tol_max,
                    sigma,
                    cfg.bias_k,
                    cfg.bias_floor_k,
                ):
                    continue
                trial = m.copy()
                trial.add(seg_pts[v], seg_ray[v])
                t_normal, t_offset, t_rms = trial.plane()
                if t_rms <= tol_region:
                    owner[v] = rid
                    members.append(v)
                    m, normal, offset = trial, t_normal, t_offset
                    changed = True
                    for w in neighbours[v]:
                        if owner[w] < 0 and w not in seen:
                            seen.add(w)
                            queue.append(w)
        regions.append(members)

    # Edge trimming, then boundary pixels move to the neighbouring plane they fit best.
    fits = []
    for members in regions:
        idx = np.concatenate([seg_row[k] * cols + np.arange(seg_a[k], seg_b[k]) for k in members])
        keep = idx
        for it in range(cfg.trim_iterations + 1):
            # First on the filtered points, then on the raw ones (the filter can pull a
            # pixel behind an occlusion edge onto the front surface).
            p, tol = (local, sigma) if it == 0 else (raw, sigma_raw)
            m = _Moments()
            m.add(p[keep], rays[keep])
            normal, offset, _ = m.plane()
            inside = np.abs(ray_residuals(p[idx], rays[idx], normal, offset))
            inside = inside <= cfg.trim_k * tol
            done = it > 0 and inside.sum() == len(keep)
            if inside.sum() < 3:
                break
            keep = idx[inside]
            if done:
                break
        if len(keep) >= cfg.min_region_points:
            fits.append((keep, normal, offset))
    region_of = np.full(len(cloud), -1, dtype=np.int64)
    for r, (keep, _, _) in enumerate(fits):
        region_of[keep] = r
    if fits:
        normals = np.array([f[1] for f in fits])
        offsets = np.array([f[2] for f in fits])
        region_of = compete_boundaries(region_of, normals, offsets, raw, rays, (rows, cols))
    planes = []
    labels = np.full(len(cloud), -1, dtype=np.int32)
    for r in range(len(fits)):
        keep = np.flatnonzero(region_of == r)
        if len(keep) < cfg.min_region_points:
            continue
        plane = ray_plane(cloud.points, keep, origins[keep].mean(axis=0))
        labels[keep] = len(planes)
        planes.append(plane)
    return Segmentation(
        planes=planes,
        labels=labels,
        method="line_region",
        runtime_s=time.perf_counter() - t0,
        extra={"sigma": sigma, "sigma_raw": sigma_raw, "num_segments": n_seg, "num_seeds": n_seeds},
    )


__all__ = [
    "LineRegionConfig",
    "compete_boundaries",
    "estimate_noise",
    "fit_plane_along_rays",
    "nan_median_filter",
    "ray_plane",
    "ray_residuals",
    "ray_residuals_many",
    "segment",
    "sensor_depth",
    "split_row",
]
