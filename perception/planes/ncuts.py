"""Plane segmentation of organized range images by normalized cuts on a normal-enhanced image.

Follows Hegde & Ye (2009, IROS; journal version: Ye & Hegde, "Plane Segmentation of 3D
Time-of-Flight Camera's Range Data by Normalized Cuts for Navigating a Tracked Robot",
IJICS 20(1), 2015), used there for stair detection with a SwissRanger SR-3000. We could
read only the abstract; the steps follow it, and apart from the paper's N = 100 segments
(see ``max_segments``) the numeric values are ours.

1. *Normal-enhanced range image (NERI)* - a surface normal per pixel (local PCA over a
   ``normal_window`` (5) x 5 patch, leaving out pixels across a depth jump of more than
   ``jump_rel`` (5 %) of the depth) is combined with the range: the feature per pixel is
   ``F = (n_x, n_y, n_z, depth / depth_scale)`` (``depth_scale`` 0.5 m), the normal in the
   world frame and oriented to the sensor. The paper pairs the normal's image-plane
   components with the range; with sensor-oriented unit normals the three world
   components carry the same information and need no camera frame (lidar clouds have
   none).
2. *Normalized cuts* (Shi & Malik 2000) - pixels within ``radius`` (2 px) are linked by
   ``w = exp(-|F_i - F_j|^2 / sigma_F^2) * exp(-|X_i - X_j|^2 / sigma_X^2)`` (``X`` image
   coordinates, ``sigma_F`` = ``feature_sigma`` 0.3, ``sigma_X`` = ``spatial_sigma`` 2 px;
   no link across a depth jump) and partitioned via ``(D - W) y = lambda D y``.
3. *Planes* - a least-squares plane per segment; its fit error is the rms residual
   measured along the viewing rays (range noise acts along them), and a segment is a
   plane when that error is <= ``fit_k`` (3) * sigma, with sigma the range noise from
   3 x 3 local plane fits floored at ``sigma_min`` (2 mm). Non-planar segments are
   discarded. Each plane is labelled horizontal / vertical / other by its normal (world z
   up, ``hv_angle_deg`` 10 deg), and neighbouring segments with the same label merge when
   their normals differ by < ``merge_angle_deg`` (5 deg) and the merged fit still passes
   and its rms is at most ``merge_rms_growth`` (1.5) times the larger of the two (our
   addition: keeps parallel treads apart when noise makes the fit bound loose).

Fast formulation (our choice). The paper cuts the full image into N = 100 segments at once,
which needs 100 eigenvectors of a graph with one node per pixel (77 000 nodes for
320 x 240): tens of seconds. Instead:

* the pixel graph is contracted onto SLIC-style superpixels (grid step
  ``superpixel_size`` 8 px, coarser above ``max_superpixels`` 2000; k-means in NERI
  feature + image space, each pixel choosing
  among the centres of the 3 x 3 surrounding grid cells - a few vectorized array
  operations per iteration). The superpixel graph's weights are the *sums* of the pixel
  affinities between (and, on the diagonal, within) superpixels, so its Ncut equals the
  pixel graph's Ncut for every partition that respects superpixels - ~1000 nodes;
* cuts are recursive and two-way (Shi & Malik: second generalized eigenvector, split at
  the threshold of least Ncut value among 31 quantiles), and a branch stops as soon as it
  is planar - the *adaptive* number of segments, capped at ``max_segments`` (300; the
  paper's fixed N = 100 was for 176 x 144 images). The planarity test is robust:
  superpixels off the plane - rms above the bound, or mean residual above ``bias_k`` (4)
  * sigma / sqrt(pixels) + sigma / 2 (under 1-3 cm lidar noise a whole staircase passes
  the rms bound as one slanted "plane"; its superpixels sit above or below it) - may hold
  up to ``outlier_frac`` (10 %) of the pixels; they are split off and segmented on their
  own (a narrow riser next to the floor);
* the result is finished at pixel level: each plane keeps its pixels within ``trim_k``
  (3) * sigma, unlabelled neighbours join when within that bound and their own normal is
  within ``normal_agree_deg`` (60 deg), and border pixels move to the neighbouring plane
  that fits them best (superpixels straddling a crease). Final planes are fitted along the
  rays (:func:`perception.planes.line_region_geometry.fit_plane_along_rays`).

Eigenvectors come from ``scipy.sparse.linalg.eigsh`` (shift-invert) with a starting vector
drawn from a ``numpy.random.Generator`` seeded by ``NCutsConfig.seed`` (dense ``eigh`` for
graphs up to 200 nodes or if ARPACK does not converge), so results are deterministic.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_erosion

from models.errors import ConfigError, PointCloudError
from models.validate import check_integer, check_range
from perception.cloud import PointCloud
from perception.planes.base import Segmentation, make_plane
from perception.planes.line_region_geometry import (
    estimate_noise,
    ray_plane,
    ray_residuals,
    sensor_depth,
)
from perception.planes.ncuts_graph import (
    Moments,
    components,
    merge_groups,
    ncut_bipartition,
    plane_class,
    robust_fit,
)
from perception.planes.ncuts_neri import affinity_graph, pixel_normals, superpixels
from perception.planes.ncuts_pixels import grow_pixels, normal_agrees


@dataclass(frozen=True, kw_only=True)
class NCutsConfig:
    """Parameters of NERI + normalized cuts plane segmentation."""

    normal_window: int = 5
    """Local-PCA window for normals [px], odd >= 3."""
    jump_rel: float = 0.05
    """Depth jump (fraction of depth) that separates pixels (no normal support, no link)."""
    depth_scale: float = 0.5
    """Range divisor in the NERI feature [m]: this range difference weighs like |dn| = 1."""
    feature_sigma: float = 0.3
    """sigma_F of the feature affinity (unitless, on the NERI features)."""
    spatial_sigma: float = 2.0
    """sigma_X of the spatial affinity [px]."""
    radius: int = 2
    """Pixels within this image distance are linked [px]."""
    superpixel_size: int = 8
    """Smallest grid step of the superpixels [px]."""
    max_superpixels: int = 2000
    """The grid step grows beyond ``superpixel_size`` so that at most about this many
    superpixels are made (640 x 480 -> 13 px; bounds the eigensolver cost)."""
    superpixel_iterations: int = 5
    """k-means iterations of the superpixel clustering."""
    max_segments: int = 300
    """Upper bound on Ncut segments. The paper uses N = 100 on 176 x 144 SR-3000 images; the
    recursion also spends segments on non-planar slivers at creases, and on ppe/test_500
    (500 x 500) a cap of 100 was reached with 16 of 38 planes found versus 31 with 300."""
    min_segment_pixels: int = 30
    """Segments smaller than this are not cut further [px]."""
    sigma_min: float = 0.002
    """Floor of the range-noise estimate [m]."""
    noise_per_depth2: float = 0.0
    """Depth-dependent noise (ours, for stereo): each pixel's noise is
    ``max(sigma, noise_per_depth2 * depth^2)`` [1/m], the stereo model
    ``sigma_z = z^2 sigma_d / (f B)`` (:mod:`perception.depth_filter`); every bound below
    then uses the rms noise of the pixels it tests. 0: one sigma for the whole image."""
    fit_k: float = 3.0
    """A segment is planar when its along-ray fit rms <= fit_k * sigma."""
    bias_k: float = 4.0
    """A superpixel whose mean along-ray residual exceeds bias_k * sigma / sqrt(pixels)
    + sigma / 2 counts as off its segment's plane."""
    outlier_frac: float = 0.1
    """A planar segment may hold this fraction of pixels in superpixels off its plane
    (superpixels straddling a crease; their pixels are re-assigned at pixel level)."""
    hv_angle_deg: float = 10.0
    """Normal within this angle of vertical -> horizontal plane; of horizontal -> vertical."""
    merge_angle_deg: float = 5.0
    """Neighbouring segments merge only if their normals differ by less than this [deg]."""
    merge_rms_growth: float = 1.5
    """Merging may raise the larger of the two fit rms by at most this factor."""
    trim_k: float = 3.0
    """Pixel-level trimming and growth bound: along-ray residual <= trim_k * sigma."""
    normal_agree_deg: float = 60.0
    """Pixel level: a pixel joins a plane only if its own normal is within this angle of the
    plane's (keeps riser pixels next to a concave crease off the tread) [deg]."""
    grow_iterations: int = 8
    """Pixel-level growth rounds (one pixel ring each)."""
    min_plane_points: int = 50
    """Final planes with fewer points are dropped."""
    fit_erosion: int = 0
    """Final fit on the plane's pixels eroded by this many pixels (4-neighbourhood), if
    at least ``min_plane_points / 2`` remain (ours, for stereo: SGBM rounds creases and
    nosings, which tilts a narrow riser fitted with its border rows; 0: all pixels)."""
    seed: int = 0
    """Seed of the eigensolver's starting vectors."""

    def __post_init__(self):
        check_integer("ncuts.normal_window", self.normal_window, 3)
        if self.normal_window % 2 == 0:
            raise ConfigError(
                "ncuts.normal_window", self.normal_window, "must be an odd integer >= 3"
            )
        for name in (
            "jump_rel",
            "depth_scale",
            "feature_sigma",
            "spatial_sigma",
            "sigma_min",
            "fit_k",
            "trim_k",
            "bias_k",
        ):
            check_range(f"ncuts.{name}", getattr(self, name), 0.0, math.inf, lo_open=True)
        for name, low in (
            ("radius", 1),
            ("superpixel_size", 2),
            ("max_superpixels", 16),
            ("superpixel_iterations", 1),
            ("max_segments", 1),
            ("min_segment_pixels", 1),
            ("grow_iterations", 0),
            ("min_plane_points", 3),
            ("fit_erosion", 0),
        ):
            check_integer(f"ncuts.{name}", getattr(self, name), low)
        check_range("ncuts.noise_per_depth2", self.noise_per_depth2, 0.0, math.inf, unit="1/m")
        check_range("ncuts.outlier_frac", self.outlier_frac, 0.0, 0.5, hi_open=True)
        check_range(
            "ncuts.hv_angle_deg",
            self.hv_angle_deg,
            0.0,
            45.0,
            lo_open=True,
            hi_open=True,
            unit="deg",
        )
        check_range("ncuts.merge_rms_growth", self.merge_rms_growth, 1.0, math.inf)
        check_range(
            "ncuts.normal_agree_deg", self.normal_agree_deg, 0.0, 90.0, lo_open=True, unit="deg"
        )
        check_range(
            "ncuts.merge_angle_deg",
            self.merge_angle_deg,
            0.0,
            90.0,
            lo_open=True,
            hi_open=True,
            unit="deg",
        )


def segment(cloud: PointCloud, config: NCutsConfig | None = None) -> Segmentation:
    """Segment an organized range or depth image into planes by NERI + normalized cuts.

    Args:
        cloud: Organized cloud (``shape`` set), points in the world frame [m].
        config: Parameters; defaults to :class:`NCutsConfig`.

    Returns:
        Segmentation with method ``"ncuts"``; ``extra`` holds the noise estimate ``sigma``
        [m], the numbers of superpixels and Ncut segments, and each plane's class
        (``"horizontal"``, ``"vertical"``, ``"other"``).

    Raises:
        PointCloudError: If the cloud is not organized.
    """
    cfg = config or NCutsConfig()
    if not cloud.organized:
        raise PointCloudError("ncuts needs an organized cloud (shape=(rows, cols))")
    t0 = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    rows, cols = cloud.shape
    depth, origins = sensor_depth(cloud)
    valid = cloud.valid & np.isfinite(depth) & (depth > 0)
    depth = np.where(valid, depth, np.nan)
    ref = cloud.points[valid].mean(axis=0) if valid.any() else np.zeros(3)
    local = np.where(valid[:, None], cloud.points - ref, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        rays = (cloud.points - origins) / np.linalg.norm(cloud.points - origins, axis=1)[:, None]
    grid, dimg = local.reshape(rows, cols, 3), depth.reshape(rows, cols)
    sigma = estimate_noise(grid, rays.reshape(rows, cols, 3), cfg.sigma_min)
    tol = cfg.fit_k * sigma

    # NERI features and superpixels.
    normals = pixel_normals(
        grid, dimg, (origins - ref).reshape(rows, cols, 3), cfg.normal_window, cfg.jump_rel
    )
    feat = np.concatenate([normals, dimg[..., None] / cfg.depth_scale], axis=2)
    usable = valid.reshape(rows, cols) & np.all(np.isfinite(feat), axis=2)
    step = max(cfg.superpixel_size, int(np.ceil(np.sqrt(rows * cols / cfg.max_superpixels))))
    spl = superpixels(feat, usable, step, cfg.superpixel_iterations, cfg.feature_sigma)
    flat_sp = spl.reshape(-1)
    k = int(flat_sp.max()) + 1
    empty = Segmentation(
        [],
        np.full(len(cloud), -1, np.int32),
        "ncuts",
        time.perf_counter() - t0,
        {"sigma": sigma, "classes": []},
    )
    if k == 0:
        return empty
    W = affinity_graph(feat, dimg, spl, cfg)
    on = flat_sp >= 0
    pix_sigma = None
    if cfg.noise_per_depth2 > 0:
        pix_sigma = np.maximum(sigma, cfg.noise_per_depth2 * np.nan_to_num(depth) ** 2)
    mom = Moments(flat_sp[on], local[on], rays[on], k, None if pix_sigma is None else pix_sigma[on])

    # Recursive two-way Ncut until every segment is planar (adaptive N <= max_segments).
    heap = [(-mom.n[c].sum(), i, c) for i, c in enumerate(components(W, np.arange(k)))]
    heapq.heapify(heap)
    counter, leaves = len(heap), []
    while heap:
        _, _, ids = heapq.heappop(heap)
        s = mom.noise(ids, sigma)
        planar, inl, *_ = robust_fit(mom, ids, cfg.fit_k * s, cfg.outlier_frac, s, cfg.bias_k)
        full = len(leaves) + len(heap) + 2 > cfg.max_segments
        if planar or full or len(ids) < 2 or mom.n[ids].sum() < cfg.min_segment_pixels:
            leaves.append((planar, inl))
            rest = np.setdiff1d(ids, inl)
            if planar and len(rest) and not full:
                # Superpixels off the plane (e.g. a narrow riser next to the floor) get
                # their own chance.
                for c in components(W, rest):
                    heapq.heappush(heap, (-mom.n[c].sum(), counter, c))
                    counter += 1
            continue
        side = ncut_bipartition(W[ids][:, ids], rng)
        for part in (ids[side], ids[~side]):
            for c in components(W, part):
                heapq.heappush(heap, (-mom.n[c].sum(), counter, c))
                counter += 1
    groups = [inl for planar, inl in leaves if planar]
    groups = merge_groups(groups, mom, W, tol, sigma, cfg)

    # Pixel level: trim to the plane, grow into unlabelled neighbours, refit.
    bound = cfg.trim_k * (sigma if pix_sigma is None else pix_sigma)
    bound_at = (lambda idx: bound) if pix_sigma is None else (lambda idx: bound[idx])
    cos_min = np.cos(np.deg2rad(cfg.normal_agree_deg))
    pix_n = normals.reshape(-1, 3)
    labels = np.full(len(cloud), -1, dtype=np.int64)
    normals_g, offsets_g = [], []
    for ids in groups:
        normal, offset, _ = mom.fit(ids)
        pix = np.flatnonzero(np.isin(flat_sp, ids))
        res = ray_residuals(local[pix], rays[pix], normal, offset)
        ok = (np.abs(res) <= bound_at(pix)) & normal_agrees(pix_n[pix], normal, cos_min)
        labels[pix[ok]] = len(normals_g)
        normals_g.append(normal)
        offsets_g.append(offset)
    if normals_g:
        labels = grow_pixels(
            labels, np.array(normals_g), np.array(offsets_g), local, rays, pix_n, dimg, bound, cfg
        )
    planes, classes = [], []
    out = np.full(len(cloud), -1, dtype=np.int32)
    for g in range(len(normals_g)):
        idx = np.flatnonzero(labels == g)
        if len(idx) < cfg.min_plane_points:
            continue
        plane = make_plane(cloud.points, idx)
        res = ray_residuals(cloud.points[idx], rays[idx], plane.normal, plane.offset)
        idx = idx[(np.abs(res) <= bound_at(idx)) & normal_agrees(pix_n[idx], plane.normal, cos_min)]
        if len(idx) < cfg.min_plane_points:
            continue
        core = None
        if cfg.fit_erosion > 0:
            mask = np.zeros(rows * cols, dtype=bool)
            mask[idx] = True
            inner = binary_erosion(mask.reshape(rows, cols), iterations=cfg.fit_erosion)
            core = np.flatnonzero(inner.reshape(-1))
            if len(core) < max(3, cfg.min_plane_points // 2):
                core = None
        plane = ray_plane(cloud.points, idx, origins[idx].mean(axis=0), fit=core)
        out[idx] = len(planes)
        planes.append(plane)
        classes.append(
            ("horizontal", "vertical", "other")[plane_class(plane.normal, cfg.hv_angle_deg)]
        )
    return Segmentation(
        planes=planes,
        labels=out,
        method="ncuts",
        runtime_s=time.perf_counter() - t0,
        extra={
            "sigma": sigma,
            "superpixel_step": step,
            "num_superpixels": k,
            "num_segments": len(leaves),
            "classes": classes,
        },
    )


__all__ = [
    "NCutsConfig",
    "affinity_graph",
    "ncut_bipartition",
    "pixel_normals",
    "segment",
    "superpixels",
]
