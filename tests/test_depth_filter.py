"""Tests of the stereo depth-image preprocessing (perception.depth_filter)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from models.errors import ConfigError, PointCloudError
from perception.cloud import PointCloud
from perception.depth_filter import (
    RIG_FOCAL_PX,
    DepthFilterConfig,
    block_median,
    camera_depth,
    depth_sigma,
    downsampled_intrinsics,
    filtered_segmenter,
    lift_labels,
    merge_views,
    preprocess_depth,
    stereo_segmenter_config,
)
from perception.pipeline import perceive
from perception.planes import get_segmenter
from perception.range_image import depth_to_cloud

W, H = 240, 180
F = 0.5 * H / np.tan(np.radians(30.0))
INTRINSICS = (F, F, (W - 1) / 2, (H - 1) / 2)


def _camera(height: float = 1.2, pitch_deg: float = 40.0) -> np.ndarray:
    """T_world_camera looking along +x, pitched down (OpenCV axes: z forward, y down)."""
    p = np.radians(pitch_deg)
    forward = np.array([np.cos(p), 0.0, -np.sin(p)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, down, forward], axis=1)
    T[:3, 3] = [0.0, 0.0, height]
    return T


def _floor_and_wall_depth(T: np.ndarray, wall_x: float = 2.0) -> np.ndarray:
    """Planar depth of the floor z = 0 and a wall x = wall_x seen from camera T [m]."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    fx, fy, cx, cy = INTRINSICS
    rays_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    rays = rays_cam @ T[:3, :3].T  # world direction per unit camera depth
    o = T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(rays[..., 2] < 0, -o[2] / rays[..., 2], np.inf)
        t_wall = np.where(rays[..., 0] > 0, (wall_x - o[0]) / rays[..., 0], np.inf)
    t = np.minimum(t_floor, t_wall)  # camera depth of the first hit
    return np.where(np.isfinite(t), t, np.nan)


def test_block_median_matches_nanpercentile():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, (48, 64))
    depth[rng.random(depth.shape) < 0.3] = np.nan
    med, iqr, frac = block_median(depth, 4, 0.5)
    tiles = depth.reshape(12, 4, 16, 4).transpose(0, 2, 1, 3).reshape(12, 16, 16)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        q25, q50, q75 = np.nanpercentile(tiles, [25, 50, 75], axis=2)
    q50[np.isfinite(tiles).mean(axis=2) < 0.5] = np.nan
    # Exact order statistics: equal to numpy's linear interpolation to 1e-12 m.
    np.testing.assert_allclose(med, q50, atol=1e-12, equal_nan=True)
    ok = np.isfinite(q50)
    np.testing.assert_allclose(iqr[ok], (q75 - q25)[ok], atol=1e-12)
    np.testing.assert_allclose(frac, np.isfinite(tiles).mean(axis=2), atol=0)


def test_downsampled_intrinsics_keep_block_centres_on_their_rays():
    """A fronto-parallel plane: each block's point is the mean of its pixels' points."""
    T = np.eye(4)
    depth = np.full((H, W), 2.0)
    cloud = depth_to_cloud(depth, INTRINSICS, T)
    for block in (2, 3, 4, 6):
        small = preprocess_depth(cloud, DepthFilterConfig(block=block, max_depth=3.0))
        h, w = H // block, W // block
        assert small.shape == (h, w)
        assert small.intrinsics == pytest.approx(downsampled_intrinsics(INTRINSICS, block))
        grid = cloud.grid()[: h * block, : w * block]
        means = grid.reshape(h, block, w, block, 3).mean(axis=(1, 3)).reshape(-1, 3)
        # Points on a plane: linear in the pixel, so block centre == block mean (1e-9 m).
        np.testing.assert_allclose(small.points, means, atol=1e-9, err_msg=f"{block=}")
        np.testing.assert_allclose(small.T_world_camera, T, atol=0)


def test_range_cut_edges_and_sparse_blocks_are_dropped():
    T = np.eye(4)
    depth = np.full((8, 16), 1.0)
    depth[:, 4:8] = 5.0  # beyond max_depth
    depth[:2, 8:12] = np.nan  # upper block: 7 of 16 pixels valid
    depth[2, 8] = np.nan
    depth[4, 8] = np.nan  # lower block: 15 of 16 valid
    depth[:, 14:16] = 1.5  # a depth edge through the last block
    cloud = depth_to_cloud(depth, (400.0, 400.0, 7.5, 3.5), T)
    small = preprocess_depth(cloud, DepthFilterConfig(block=4, max_depth=3.5))
    z = camera_depth(small)
    assert np.isfinite(z[:, 0]).all()
    np.testing.assert_allclose(z[:, 0], 1.0, atol=1e-12)
    assert np.isnan(z[:, 1]).all(), "beyond max_depth"
    assert np.isnan(z[0, 2]) and np.isfinite(z[1, 2]), "7 of 16 pixels valid < 50 %"
    assert np.isnan(z[:, 3]).all(), "block straddling a 0.5 m depth edge"


def test_depth_sigma_is_the_stereo_z2_model():
    # 2 m, f = 416 px, B = 0.1 m, 0.25 px: 4 * 0.25 / 41.6 = 2.4 cm (to 1e-12 m).
    np.testing.assert_allclose(depth_sigma(2.0, 416.0, 0.1, 0.25), 4 * 0.25 / 41.6, atol=1e-12)
    cfg = stereo_segmenter_config("ncuts")
    np.testing.assert_allclose(cfg.noise_per_depth2, 0.25 / (RIG_FOCAL_PX * 0.1), rtol=1e-12)
    assert stereo_segmenter_config("two_point") is None
    # Scan-line grouping keeps total least squares on SGBM depth (no lidar line-mean fits).
    assert stereo_segmenter_config("scanline").line_mean_fits is False


def test_lift_labels_spreads_block_labels_to_valid_pixels():
    depth = np.ones((6, 9))
    depth[0, 0] = np.nan
    cloud = depth_to_cloud(depth, (5.0, 5.0, 4.0, 2.5), np.eye(4))
    small = np.array([0, 1, 2, -1, 3, 4])  # 2 x 3 blocks of 3 x 3
    lab = lift_labels(small, cloud, 3).reshape(6, 9)
    assert lab[0, 0] == -1  # invalid pixel
    assert lab[1, 1] == 0 and lab[2, 8] == 2 and lab[3, 0] == -1 and lab[5, 8] == 4


def test_config_validation():
    with pytest.raises(ConfigError, match="depth_filter.block"):
        DepthFilterConfig(block=0)
    with pytest.raises(ConfigError, match="depth_filter.max_depth"):
        DepthFilterConfig(max_depth=-1.0)
    with pytest.raises(ConfigError, match="depth_filter.min_depth"):
        DepthFilterConfig(min_depth=4.0)
    with pytest.raises(ConfigError, match="depth_filter.min_valid_fraction"):
        DepthFilterConfig(min_valid_fraction=0.0)
    with pytest.raises(PointCloudError, match="organized"):
        preprocess_depth(PointCloud(np.zeros((4, 3))))


def test_filtered_ncuts_finds_floor_and_wall_under_stereo_noise():
    """Floor and wall with z^2 stereo noise: both planes, labels on the full image."""
    T = _camera()
    depth = _floor_and_wall_depth(T)
    rng = np.random.default_rng(3)
    k = 0.25 / (F * 0.1)  # sigma_z = z^2 * 0.25 px / (f B)
    noisy = depth + rng.standard_normal(depth.shape) * k * depth**2
    cloud = depth_to_cloud(noisy, INTRINSICS, T)
    segment = filtered_segmenter(get_segmenter("ncuts"), DepthFilterConfig(block=3))
    seg = segment(cloud, stereo_segmenter_config("ncuts", focal_px=F))
    assert seg.labels.shape == (H * W,)
    assert seg.extra["filter_ms"] >= 0 and seg.extra["filtered_points"] > 1000
    normals = np.array([p.normal for p in seg.planes])
    big = [p for p in seg.planes if len(p.inliers) > 2000]
    assert len(big) >= 2, [len(p.inliers) for p in seg.planes]
    # Floor normal +z and wall normal -x within 2 deg (cos 0.9994).
    assert np.max(normals @ [0, 0, 1]) > 0.9994
    assert np.max(normals @ [-1, 0, 0]) > 0.9994
    for p in seg.planes:
        assert np.all(np.isfinite(cloud.points[p.inliers]))
        assert np.all(seg.labels[p.inliers] == seg.planes.index(p))


def test_pipeline_routes_stereo_depth_images_through_the_filter():
    T = _camera()
    cloud = depth_to_cloud(_floor_and_wall_depth(T), INTRINSICS, T)
    res = perceive(cloud, sensor="stereo", method="ncuts")
    assert res.segmentation is not None
    assert res.segmentation.labels.shape == (len(cloud),)
    assert "filter_ms" in res.segmentation.extra
    lidar = perceive(cloud, sensor="lidar", method="ncuts")
    assert "filter_ms" not in lidar.segmentation.extra


def _yawed(T: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Camera pose T turned by yaw_deg about world z through its centre."""
    a = np.radians(yaw_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    out = T.copy()
    out[:3, :3] = Rz @ T[:3, :3]
    return out


def _floor_depth(T: np.ndarray, intrinsics, shape) -> np.ndarray:
    """Planar depth of the floor z = 0 seen from camera T through a pinhole image [m]."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    fx, fy, cx, cy = intrinsics
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1) @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(rays[..., 2] < 0, -T[2, 3] / rays[..., 2], np.nan)
    return np.where(t < 6.0, t, np.nan)


def test_merge_views_widens_the_reference_image_and_keeps_surfaces():
    """Three views of the floor (yaw -25, +25, 0 deg) merge into one wider image of the
    reference (last) view whose depths are the floor's along the virtual pixels' rays."""
    T_ref = _camera()
    poses = [_yawed(T_ref, -25.0), _yawed(T_ref, 25.0), T_ref]
    clouds = [depth_to_cloud(_floor_depth(T, INTRINSICS, (H, W)), INTRINSICS, T) for T in poses]
    merged = merge_views(clouds)
    np.testing.assert_allclose(merged.T_world_camera, T_ref)
    rows, cols = merged.shape
    assert cols > 1.8 * W, merged.shape  # +-25 deg on a 75 deg wide view: ~2.2x as wide
    assert rows >= H, merged.shape
    fx, fy, cx, cy = merged.intrinsics
    assert (fx, fy) == (INTRINSICS[0], INTRINSICS[1])
    # The reference image sits on integer virtual pixels.
    assert float(cx - INTRINSICS[2]).is_integer() and float(cy - INTRINSICS[3]).is_integer()
    truth = _floor_depth(T_ref, merged.intrinsics, merged.shape).reshape(-1)
    got = camera_depth(merged).reshape(-1)
    both = np.isfinite(truth) & np.isfinite(got)
    assert both.sum() > 2.0 * np.isfinite(clouds[-1].points[:, 0]).sum()
    rel = np.abs(got[both] - truth[both]) / truth[both]
    # A point keeps its own camera depth but moves to a pixel centre at most sqrt(2) px
    # away (2 x 2 splat): relative error ~ depth gradient x 1.4 px; median well below.
    assert np.median(rel) < 0.01, np.median(rel)
    assert np.quantile(rel, 0.99) < 0.05, np.quantile(rel, 0.99)
    # Where the reference view itself sees the floor, nearly every virtual pixel has depth.
    ref_mask = np.zeros(merged.shape, dtype=bool)
    top, left = int(cy - INTRINSICS[3]), int(cx - INTRINSICS[2])
    ref_valid = np.isfinite(_floor_depth(T_ref, INTRINSICS, (H, W)))
    ref_mask[top : top + H, left : left + W] = ref_valid
    assert np.isfinite(got.reshape(merged.shape)[ref_mask]).mean() > 0.99


def test_merge_views_of_one_frame_is_the_frame_and_checks_inputs():
    T = _camera()
    cloud = depth_to_cloud(_floor_depth(T, INTRINSICS, (H, W)), INTRINSICS, T)
    assert merge_views([cloud]) is cloud
    with pytest.raises(PointCloudError, match="at least one"):
        merge_views([])
    other = depth_to_cloud(
        _floor_depth(T, INTRINSICS, (H, W)), (F * 1.1, F * 1.1, INTRINSICS[2], INTRINSICS[3]), T
    )
    with pytest.raises(PointCloudError, match="one camera model"):
        merge_views([cloud, other])
    with pytest.raises(PointCloudError, match="organized"):
        merge_views([cloud, PointCloud(points=cloud.points)])
