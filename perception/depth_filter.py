"""Stereo depth-image preprocessing: view merging, block-median downsampling, range cut,
noise model.

SGBM depth (Hirschmüller 2008, see :mod:`sim.stereo`) has errors that are spatially
correlated over the matching block and grow with the square of the depth: a disparity
error ``sigma_d`` [px] maps to a depth error

    sigma_z(z) = z^2 sigma_d / (f B)   [m]

for focal length ``f`` [px] and baseline ``B`` [m] (first-order error propagation of
``Z = f B / d``). On our simulated rig (f = 416 px, B = 0.10 m) the disparity error
measured against the rendered ground truth is ``sigma_d`` ~ 0.25 px (1.4826 MAD, 1-3.5 m,
five stances of the climb, measured with OpenCV's 3-way mode), i.e. 0.6 cm at 1 m, 2.4 cm
at 2 m, 5.4 cm at 3 m; beyond ~3.5 m SGBM also produces gross mismatches (metres off on
the far staircase). The 8-path matcher :mod:`sim.stereo` uses since issue #6 measures
0.17 px at the start pose (0.5-3.5 m; 0.26 px there with the 3-way mode); the noise
model keeps 0.25 px, the value the stereo thresholds below were tuned with.

The plane segmenters were written for lidar range images with independent per-pixel
noise, and a full 640 x 480 frame (~280 k points) costs them 5-35 s. This module,
our addition (Zhang & Xiao 2011 only state that the stereo depth image is median
filtered), therefore turns a stereo cloud into a smaller organized depth image:

1. the camera-frame depth of every pixel is recovered from the world-frame points and the
   cloud's ``T_world_camera``;
2. depths beyond ``max_depth`` (3.5 m) are dropped;
3. the image is cut into ``block`` x ``block`` (6 x 6: 640 x 480 -> 106 x 80) blocks and each
   block keeps the median of its valid depths, if at least ``min_valid_fraction`` (50 %)
   of its pixels have one and their interquartile range is at most ``spread_k`` (4)
   times ``sigma_z`` of the median (a block straddling a depth edge is dropped, not
   averaged into a phantom surface);
4. the block medians are back-projected through the block centres with the intrinsics of
   the downsampled image, ``fx' = fx / b``, ``cx' = (cx - (b - 1) / 2) / b`` (pixel centres
   at integer coordinates), so the result is again an organized depth-image cloud with
   consistent ``intrinsics`` and ``T_world_camera``.

Before that, the frames of one look-around scan (:mod:`sim.scanning`: the trunk turned
to a few yaws and pitches) are merged into one wider depth image of the reference view
(:func:`merge_views`, also ours).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from models.errors import ConfigError, PointCloudError
from models.validate import check_integer, check_range
from perception.cloud import PointCloud
from perception.planes.base import Segmentation
from perception.range_image import depth_to_cloud

STEREO_METHOD = "ncuts"
"""The segmenter for stereo depth images (measured on five SGBM frames of the climb,
106 x 80 after filtering: ncuts finds 5-6 treads with risers from the foot of the stairs,
1-2 cm centre error, 0.3-0.9 s; scanline with the lidar tuning 3-5 treads, line_region
and two_point fewer and with false landings). ``perception.method`` still chooses."""

_SPLAT_DIST_WEIGHT = 0.01  # merge_views: rank per px of splat distance (vs view score) [1/px]

RIG_FOCAL_PX = 0.5 * 480 / math.tan(math.radians(30.0))
"""Focal length of our stereo rig at 640 x 480, fovy 60 deg (``sim.stereo``) [px]."""


@dataclass(frozen=True, kw_only=True)
class DepthFilterConfig:
    """Parameters of :func:`preprocess_depth` (all ours, see the module docstring)."""

    block: int = 6
    """Block size of the median downsampling [px] (1: no downsampling; 6: 640 x 480 ->
    106 x 80)."""
    max_depth: float = 3.5
    """Depths beyond this are dropped: SGBM error grows with z^2 and gross mismatches
    appear on the far staircase [m]."""
    min_depth: float = 0.3
    """Depths below this are dropped (the robot's own hands sit at ~0.42 m) [m]."""
    min_valid_fraction: float = 0.5
    """A block needs at least this fraction of its pixels with a valid depth [-]."""
    spread_k: float = 4.0
    """A block is dropped when the interquartile range of its depths exceeds spread_k *
    sigma_z(median) (it straddles a depth edge) [-]."""
    disparity_sigma: float = 0.25
    """Disparity error std of the matcher [px] (measured on our SGBM rig: ~0.25 px)."""
    baseline: float = 0.10
    """Stereo baseline for the noise model [m] (the rig of ``models.robot``)."""

    def __post_init__(self):
        check_integer("depth_filter.block", self.block, 1, 16)
        for name in ("max_depth", "disparity_sigma", "baseline", "spread_k"):
            check_range(f"depth_filter.{name}", getattr(self, name), 0, math.inf, lo_open=True)
        if not (0 <= self.min_depth < self.max_depth):
            raise ConfigError("depth_filter.min_depth", self.min_depth, "in [0, max_depth)")
        if not 0 < self.min_valid_fraction <= 1:
            raise ConfigError(
                "depth_filter.min_valid_fraction", self.min_valid_fraction, "in (0, 1]"
            )


def depth_sigma(
    depth: np.ndarray, focal_px: float, baseline: float, disparity_sigma: float
) -> np.ndarray:
    """Stereo depth noise ``sigma_z = z^2 sigma_d / (f B)`` [m] for depths ``z`` [m]."""
    z = np.asarray(depth, dtype=np.float64)
    return z * z * (disparity_sigma / (focal_px * baseline))


def camera_depth(cloud: PointCloud) -> np.ndarray:
    """Camera-frame depth (z along the optical axis) of each point, (rows, cols) [m].

    Raises:
        PointCloudError: The cloud is not an organized depth image with a camera pose.
    """
    if cloud.shape is None or cloud.T_world_camera is None or cloud.intrinsics is None:
        raise PointCloudError("depth filtering needs an organized cloud with camera pose")
    T = np.asarray(cloud.T_world_camera, dtype=np.float64)
    z = (cloud.points - T[:3, 3]) @ T[:3, 2]
    return z.reshape(cloud.shape)


def block_median(depth: np.ndarray, block: int, min_valid_fraction: float):
    """Median of the finite depths in each ``block`` x ``block`` block.

    The image is cropped to a multiple of ``block`` (the right / bottom remainder is
    dropped, the pixel grid keeps its origin).

    Returns:
        (median (H // b, W // b), interquartile range (same), valid fraction (same));
        NaN where a block has fewer than ``min_valid_fraction`` valid pixels.
    """
    b = block
    h, w = depth.shape[0] // b, depth.shape[1] // b
    tiles = depth[: h * b, : w * b].reshape(h, b, w, b).transpose(0, 2, 1, 3).reshape(h, w, -1)
    finite = np.isfinite(tiles)
    count = finite.sum(axis=2)
    frac = count / tiles.shape[2]
    # Sorted with NaN last; order statistics by index (np.nanpercentile is ~100x slower).
    ordered = np.sort(np.where(finite, tiles, np.inf), axis=2)

    def quantile(q: float) -> np.ndarray:
        pos = np.clip(q * (count - 1), 0, None)
        lo = np.floor(pos).astype(np.intp)
        hi = np.minimum(lo + 1, np.maximum(count - 1, 0))
        a = np.take_along_axis(ordered, lo[..., None], axis=2)[..., 0]
        c = np.take_along_axis(ordered, hi[..., None], axis=2)[..., 0]
        with np.errstate(invalid="ignore"):
            return a + (pos - lo) * np.where(hi > lo, c - a, 0.0)

    q25, med, q75 = quantile(0.25), quantile(0.5), quantile(0.75)
    med[count == 0] = np.nan
    low = frac < min_valid_fraction
    med[low] = np.nan
    with np.errstate(invalid="ignore"):
        iqr = q75 - q25
    return med, iqr, frac


def downsampled_intrinsics(intrinsics, block: int) -> tuple[float, float, float, float]:
    """Intrinsics of the image whose pixel (v', u') is the block with centre
    ``(b v' + (b - 1) / 2, b u' + (b - 1) / 2)`` of the original image."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    half = (block - 1) / 2.0
    return (fx / block, fy / block, (cx - half) / block, (cy - half) / block)


def preprocess_depth(cloud: PointCloud, config: DepthFilterConfig | None = None) -> PointCloud:
    """Downsample a stereo depth-image cloud by block median (see the module docstring).

    Args:
        cloud: Organized world-frame cloud of a depth image (``T_world_camera`` and
            ``intrinsics`` set), NaN rows where the matcher found no depth.
        config: Filter parameters (defaults when None).

    Returns:
        Organized cloud of shape ``(rows // block, cols // block)`` with the downsampled
        intrinsics, the same ``T_world_camera``, origins at the camera centre and NaN rows
        for dropped blocks.

    Raises:
        PointCloudError: The cloud is not an organized depth image with a camera pose.
    """
    cfg = config or DepthFilterConfig()
    depth = camera_depth(cloud)
    with np.errstate(invalid="ignore"):
        depth = np.where((depth >= cfg.min_depth) & (depth <= cfg.max_depth), depth, np.nan)
    med, iqr, _ = block_median(depth, cfg.block, cfg.min_valid_fraction)
    fx = float(cloud.intrinsics[0])
    sigma = depth_sigma(med, fx, cfg.baseline, cfg.disparity_sigma)
    with np.errstate(invalid="ignore"):
        med[iqr > cfg.spread_k * sigma] = np.nan
    return depth_to_cloud(
        med, downsampled_intrinsics(cloud.intrinsics, cfg.block), cloud.T_world_camera
    )


def merge_views(
    clouds: list[PointCloud], *, reference: int = -1, max_half_angle_deg: float = 65.0
) -> PointCloud:
    """Several depth-image clouds of one scene as one wider depth image of a reference view.

    Our addition (none of the three papers merges views): a fixed stereo pair sees only its
    own field of view, so the mission turns the trunk and captures a few frames
    (:mod:`sim.scanning`). Every valid point of every frame is projected into a virtual
    pinhole camera with the reference frame's pose and intrinsics but a larger image: the
    union of the frames' fields of view, at most ``max_half_angle_deg`` off its optical
    axis. The reference frame's pixels land exactly on virtual pixels (integer margins).
    Where several points fall into one virtual pixel, the one seen closest to the centre
    of its own image wins (``max(|u - cx| / cx, |v - cy| / cy)``: matches near a frame's
    border are the least reliable, and SGBM cannot match the left border strip at all),
    so overlapping views are not averaged. Each point is splatted onto the 2 x 2 virtual
    pixels around its projection (a nearest-pixel projection leaves gaps where the warp
    magnifies, towards the virtual image's border); within one view the nearest point
    to a pixel's centre wins.

    Args:
        clouds: Organized world-frame clouds of depth images with ``T_world_camera`` and
            ``intrinsics`` (the same intrinsics and shape for all).
        reference: Index of the frame whose camera is the virtual one.
        max_half_angle_deg: Largest angle of the virtual image's border from its optical
            axis, horizontally and vertically [deg] (a pinhole image stretches as
            ``1 / cos^2`` towards its border).

    Returns:
        An organized depth-image cloud (``T_world_camera`` of the reference frame,
        intrinsics with a shifted principal point), origins at the reference camera.

    Raises:
        PointCloudError: No clouds, or one is not an organized depth image, or their
            intrinsics or shapes differ.
    """
    if not clouds:
        raise PointCloudError("merge_views needs at least one depth-image cloud")
    for c in clouds:
        if c.shape is None or c.T_world_camera is None or c.intrinsics is None:
            raise PointCloudError("merge_views needs organized clouds with camera poses")
        if c.shape != clouds[0].shape or not np.allclose(c.intrinsics, clouds[0].intrinsics):
            raise PointCloudError("merge_views needs one camera model (shape, intrinsics)")
    if not 0.0 < max_half_angle_deg < 85.0:
        raise PointCloudError(f"max_half_angle_deg must be in (0, 85), got {max_half_angle_deg}")
    ref = clouds[reference]
    if len(clouds) == 1:
        return ref
    fx, fy, cx, cy = (float(v) for v in ref.intrinsics)
    rows, cols = ref.shape
    T_ref = np.asarray(ref.T_world_camera, dtype=np.float64)
    R_ref, t_ref = T_ref[:3, :3], T_ref[:3, 3]
    lim = math.tan(math.radians(max_half_angle_deg))
    # Virtual image extent: the frames' image borders seen from the reference camera.
    u_lo, u_hi, v_lo, v_hi = -cx, cols - 1 - cx, -cy, rows - 1 - cy
    edge = np.concatenate(
        [np.stack([np.linspace(0, cols - 1, 33), np.full(33, e)], 1) for e in (0.0, rows - 1.0)]
        + [np.stack([np.full(25, e), np.linspace(0, rows - 1, 25)], 1) for e in (0.0, cols - 1.0)]
    )
    rays = np.stack([(edge[:, 0] - cx) / fx, (edge[:, 1] - cy) / fy, np.ones(len(edge))], 1)
    for c in clouds:
        d = rays @ (R_ref.T @ np.asarray(c.T_world_camera)[:3, :3]).T
        ahead = d[:, 2] > 1e-6
        x = np.clip(d[ahead, 0] / d[ahead, 2], -lim, lim)
        y = np.clip(d[ahead, 1] / d[ahead, 2], -lim, lim)
        u_lo, u_hi = min(u_lo, fx * x.min()), max(u_hi, fx * x.max())
        v_lo, v_hi = min(v_lo, fy * y.min()), max(v_hi, fy * y.max())
    left, top = int(math.ceil(-cx - u_lo)), int(math.ceil(-cy - v_lo))
    width = left + int(math.floor(cx + u_hi)) + 1
    height = top + int(math.floor(cy + v_hi)) + 1
    vcx, vcy = cx + left, cy + top
    keys, zs = [], []
    v_img, u_img = np.mgrid[0:rows, 0:cols]
    own = np.maximum(np.abs(u_img - cx) / cx, np.abs(v_img - cy) / cy).reshape(-1)
    for c in clouds:
        ok = c.valid
        p = (c.points[ok] - t_ref) @ R_ref
        z = p[:, 2]
        ahead = z > 1e-3
        p, z, score = p[ahead], z[ahead], own[ok][ahead]
        u, v = fx * p[:, 0] / z + vcx, fy * p[:, 1] / z + vcy
        u0, v0 = np.floor(u), np.floor(v)
        for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):
            uu, vv = u0 + du, v0 + dv
            inside = (uu >= 0) & (uu < width) & (vv >= 0) & (vv < height)
            dist = np.hypot(uu - u, vv - v)[inside]
            # Per virtual pixel: the most central view first, then the nearest point.
            rank = np.minimum(score[inside] + _SPLAT_DIST_WEIGHT * dist, 0.999)
            keys.append((vv[inside] * width + uu[inside]) + rank)
            zs.append(z[inside])
    keys, zs = np.concatenate(keys), np.concatenate(zs)
    order = np.argsort(keys, kind="stable")
    pix = np.floor(keys[order]).astype(np.int64)
    first = np.ones(len(pix), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    depth = np.full(height * width, np.nan)
    depth[pix[first]] = zs[order][first]
    filled = depth.reshape(height, width)
    return depth_to_cloud(filled, (fx, fy, vcx, vcy), T_ref)


def stereo_segmenter_config(method: str, *, focal_px: float = RIG_FOCAL_PX):
    """Segmenter thresholds for block-median filtered SGBM depth (None: the defaults).

    ``ncuts`` gets the depth-dependent noise model ``sigma_z = z^2 sigma_d / (f B)``
    (``noise_per_depth2`` = 0.25 px / (416 px * 0.10 m) = 0.006 / m for our rig), area
    thresholds scaled to 6 x 6 blocks, and plane fits on the regions eroded by one pixel
    (SGBM rounds creases and nosings: fitted with their border rows, risers tilted by 5-13
    deg on our frames, 3-7 deg without, and the treads' back edges came 2-3 cm short).

    ``scanline`` fits its planes by total least squares over all points
    (``line_mean_fits`` off): the line-mean fits model the lidar's range noise, which lies
    along the beam; on the filtered SGBM depth they tilted the risers (bench seed 0,
    `stereo/scanline`: perpendicular 5.08 deg with them, 4.22 without; depth 1.53 vs
    1.37 cm; `stairclimb bench perception --methods scanline --sensors stereo`). Its
    reported planes take the normals of their regions eroded by one pixel
    (``fit_erosion=1``, :mod:`perception.planes.scanline_erosion`), where the core keeps
    2 cm of spread across the plane (``fit_erosion_min_extent``): SGBM's rounded creases
    and nosings leaned the risers back by 2-7 deg (14 deg far away), which cut both
    neighbouring treads short (same bench, 4 frames: depth 1.37 -> 1.02 cm,
    perpendicular 4.22 -> 2.00 deg, parallel 0.42 -> 0.29 deg; 1.0-2.5 cm of
    ``fit_erosion_min_extent`` gave 1.02-1.13 cm; without the spread test 1.40 cm, a
    far riser's two-row core and tread strips seen at a grazing angle tilted).

    Args:
        method: Segmenter name (:data:`perception.planes.METHODS`).
        focal_px: Focal length of the full-resolution images [px].
    """
    filt = DepthFilterConfig()
    per_depth2 = filt.disparity_sigma / (focal_px * filt.baseline)
    if method == "ncuts":
        from perception.planes.ncuts import NCutsConfig

        # Area thresholds scaled from 4 x 4 blocks: 50 -> 25 and 30 -> 15 pixels.
        return NCutsConfig(
            noise_per_depth2=per_depth2, min_plane_points=25, min_segment_pixels=15, fit_erosion=1
        )
    if method == "scanline":
        from perception.planes.scanline import ScanlineConfig

        return ScanlineConfig(line_mean_fits=False, fit_erosion=1)
    return None


def lift_labels(labels_small: np.ndarray, cloud: PointCloud, block: int) -> np.ndarray:
    """Labels of the downsampled image spread back over the full-resolution pixels.

    Each valid pixel of ``cloud`` inside a labelled block gets the block's label; pixels
    of the cropped border strip and invalid pixels get -1.

    Args:
        labels_small: Labels (h * w,) of the ``block``-downsampled image.
        cloud: The full-resolution organized cloud.
        block: The block size used [px].

    Returns:
        Labels (rows * cols,) of ``cloud``.
    """
    rows, cols = cloud.shape
    h, w = rows // block, cols // block
    lab = np.full((rows, cols), -1, dtype=np.asarray(labels_small).dtype)
    big = np.repeat(np.repeat(np.asarray(labels_small).reshape(h, w), block, 0), block, 1)
    lab[: h * block, : w * block] = big
    lab = lab.reshape(-1)
    lab[~cloud.valid] = -1
    return lab


def filtered_segmenter(segment, config: DepthFilterConfig | None = None):
    """Wrap a segmenter so it runs on the :func:`preprocess_depth` image.

    The returned ``segment(cloud, segmenter_config) -> Segmentation`` keeps the interface
    of the wrapped one: ``labels`` and every plane's ``inliers`` index the full-resolution
    input cloud (each downsampled pixel's label spreads to the valid pixels of its block),
    while normals, offsets and polygons are the fits on the filtered points. ``extra``
    gains ``filter_ms``, the preprocessing time [ms], and ``filtered_points``.
    """
    cfg = config or DepthFilterConfig()

    def run(cloud: PointCloud, segmenter_config=None) -> Segmentation:
        t0 = time.perf_counter()
        small = preprocess_depth(cloud, cfg)
        t1 = time.perf_counter()
        seg = segment(small, segmenter_config)
        labels = lift_labels(seg.labels, cloud, cfg.block)
        planes = [
            dataclasses.replace(p, inliers=np.flatnonzero(labels == k).astype(np.int64))
            for k, p in enumerate(seg.planes)
        ]
        extra = {
            **seg.extra,
            "filter_ms": (t1 - t0) * 1e3,
            "filtered_points": int(small.valid.sum()),
        }
        return dataclasses.replace(
            seg,
            planes=planes,
            labels=labels,
            runtime_s=time.perf_counter() - t0,
            extra=extra,
        )

    return run


__all__ = [
    "STEREO_METHOD",
    "RIG_FOCAL_PX",
    "DepthFilterConfig",
    "block_median",
    "camera_depth",
    "depth_sigma",
    "downsampled_intrinsics",
    "filtered_segmenter",
    "lift_labels",
    "merge_views",
    "preprocess_depth",
    "stereo_segmenter_config",
]
