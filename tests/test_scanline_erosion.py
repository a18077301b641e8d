"""Scan-line grouping's fits on eroded regions (stereo): erosion, fallback, wiring."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

from models.errors import ConfigError
from perception.depth_filter import stereo_segmenter_config
from perception.planes.scanline import ScanlineConfig, segment
from perception.planes.scanline_erosion import eroded_labels, eroded_normals
from perception.synthetic import nodding_lidar_scan, straight_stairs


def test_eroded_labels_match_scipy_binary_erosion_per_label():
    rng = np.random.default_rng(3)
    # Blocky labels (4 x 4 tiles of 5 labels and -1) so that interiors exist.
    labels = np.kron(rng.integers(-1, 5, size=(6, 9)), np.ones((4, 4), np.int64))
    for erosion in (1, 2):
        out = eroded_labels(labels, erosion)
        for k in range(5):
            want = binary_erosion(labels == k, iterations=erosion, border_value=0)
            np.testing.assert_array_equal(out == k, want, err_msg=f"label {k}, {erosion=}")
        assert np.all((out == -1) | (out == labels))


def _numpy_eroded_fits(points, idx, lab, num, shape, erosion):
    """Reference: erosion by eroded_labels, moments by numpy (count, covariance)."""
    rows, cols = shape
    image = np.full(rows * cols, -1, np.int64)
    image[idx] = lab
    core = eroded_labels(image.reshape(rows, cols), erosion).reshape(-1)
    count, cov = np.zeros(num), np.zeros((num, 3, 3))
    for k in range(num):
        p = points[core == k]
        count[k] = len(p)
        if len(p):
            d = p - p.mean(axis=0)
            cov[k] = d.T @ d / len(p)
    return count, cov


def test_eroded_normals_match_numpy_reference_on_a_noisy_scan():
    rng = np.random.default_rng(5)
    cloud = nodding_lidar_scan(straight_stairs(5, 0.15, 0.3, 1.0), noise_sigma=0.005, rng=rng)
    seg = segment(cloud, ScanlineConfig(line_mean_fits=False))
    valid = np.flatnonzero(cloud.valid)
    lab = seg.labels[valid].astype(np.int64)
    num = len(seg.planes)
    for erosion in (1, 2):
        count, cov = _numpy_eroded_fits(cloud.points, valid, lab, num, cloud.shape, erosion)
        assert (count > 50).sum() >= 5
        for min_extent in (0.0, 0.02):
            normals, use = eroded_normals(
                cloud.points,
                valid,
                lab,
                num,
                cloud.shape,
                erosion=erosion,
                min_points=15,
                min_extent=min_extent,
            )
            w, v = np.linalg.eigh(cov)
            want = (count >= 15) & (np.sqrt(np.clip(w[:, 1], 0, None)) >= min_extent)
            np.testing.assert_array_equal(use, want)
            for k in np.flatnonzero(use):
                # Same normal to 1e-9 (sign-free), from sums about a point of the label.
                np.testing.assert_allclose(
                    np.abs(normals[k] @ v[k, :, 0]), 1.0, atol=1e-9, err_msg=f"label {k}"
                )


def _riser_grid(rows: int, cols: int, rounding: float):
    """A vertical riser x = 1 m as an organized (rows, cols) grid, z from 0 to 0.12 m, its
    top row bent back and its bottom row forward by ``rounding`` [m] (SGBM's rounding)."""
    z = np.linspace(0.0, 0.12, rows)
    y = np.linspace(-0.4, 0.4, cols)
    zz, yy = np.meshgrid(z, y, indexing="ij")
    xx = np.ones_like(zz)
    xx[-1] += rounding  # top row behind the riser
    xx[0] -= rounding  # bottom row in front of it
    return np.stack([xx, yy, zz], -1).reshape(-1, 3)


def test_eroded_fit_removes_the_rounded_rows_tilt():
    rows, cols = 8, 40
    points = _riser_grid(rows, cols, rounding=0.01)
    idx = np.arange(rows * cols)
    lab = np.zeros(rows * cols, np.int64)
    c = points - points.mean(axis=0)
    full = np.linalg.eigh(c.T @ c)[1][:, 0]
    assert np.degrees(np.arcsin(abs(full[2]))) > 3.0, "the rounded rows tilt the full fit"
    normals, use = eroded_normals(
        points, idx, lab, 1, (rows, cols), erosion=1, min_points=15, min_extent=0.02
    )
    assert use[0]
    # The core (rows 1-6) is exactly planar: normal = +-x to 1e-9.
    np.testing.assert_allclose(np.abs(normals[0]), [1.0, 0.0, 0.0], atol=1e-9)


def test_thin_or_small_cores_fall_back_to_all_points():
    rows, cols = 4, 40  # the core keeps 2 rows, 0.04 m apart: 2 cm std, 1.99 cm < 2 cm
    points = _riser_grid(rows, cols, rounding=0.0)
    points[:, 2] *= 0.99
    idx = np.arange(rows * cols)
    lab = np.zeros(rows * cols, np.int64)
    shape = (rows, cols)
    _, use = eroded_normals(points, idx, lab, 1, shape, erosion=1, min_points=15, min_extent=0.02)
    assert not use[0], "a 2-row core spreads less than min_extent"
    _, use = eroded_normals(points, idx, lab, 1, shape, erosion=1, min_points=15, min_extent=0.01)
    assert use[0]
    _, use = eroded_normals(points, idx, lab, 1, shape, erosion=1, min_points=77, min_extent=0.0)
    assert not use[0], "76 core pixels < min_points"
    # A label without pixels and unlabelled points: no fit.
    lab[:] = -1
    _, use = eroded_normals(points, idx, lab, 2, shape, erosion=1, min_points=3, min_extent=0.0)
    assert not use.any()


def test_segment_with_fit_erosion_keeps_labels_and_uses_the_eroded_normals():
    rng = np.random.default_rng(11)
    cloud = nodding_lidar_scan(straight_stairs(5, 0.15, 0.3, 1.0), noise_sigma=0.005, rng=rng)
    plain = segment(cloud, ScanlineConfig(line_mean_fits=False))
    cfg = ScanlineConfig(line_mean_fits=False, fit_erosion=1, fit_erosion_min_extent=0.0)
    eroded = segment(cloud, cfg)
    np.testing.assert_array_equal(eroded.labels, plain.labels)
    assert len(eroded.planes) == len(plain.planes) > 5
    valid = np.flatnonzero(cloud.valid)
    normals, use = eroded_normals(
        cloud.points,
        valid,
        plain.labels[valid].astype(np.int64),
        len(plain.planes),
        cloud.shape,
        erosion=1,
        min_points=cfg.min_plane_points // 2,
        min_extent=0.0,
    )
    assert use.sum() >= 5
    for k, (a, b) in enumerate(zip(plain.planes, eroded.planes, strict=True)):
        np.testing.assert_array_equal(a.inliers, b.inliers)
        np.testing.assert_allclose(b.centroid, a.centroid, atol=1e-12)
        want = normals[k] * np.sign(normals[k] @ a.normal) if use[k] else a.normal
        # Same normal up to the fit's rounding (1e-9), turned like the inliers' fit.
        np.testing.assert_allclose(b.normal, want, atol=1e-9, err_msg=f"plane {k}")
        np.testing.assert_allclose(b.offset, b.normal @ a.centroid, atol=1e-9)


def test_config_and_stereo_defaults():
    assert ScanlineConfig().fit_erosion == 0, "off by default: the lidar output is unchanged"
    stereo = stereo_segmenter_config("scanline")
    assert stereo.fit_erosion == 1 and stereo.line_mean_fits is False
    assert stereo.fit_erosion_min_extent == 0.02
    with pytest.raises(ConfigError, match="scanline.fit_erosion"):
        ScanlineConfig(fit_erosion=1)  # line_mean_fits is on by default
    with pytest.raises(ConfigError, match="scanline.fit_erosion"):
        ScanlineConfig(line_mean_fits=False, fit_erosion=-1)
    with pytest.raises(ConfigError, match="scanline.fit_erosion_min_extent"):
        ScanlineConfig(line_mean_fits=False, fit_erosion=1, fit_erosion_min_extent=-0.01)
