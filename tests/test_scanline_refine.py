"""Scan-line refinement: line-mean plane fits, the merge angle, core fits, offset reassignment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from models.errors import ConfigError
from perception.planes.scanline import ScanlineConfig, segment
from perception.synthetic import nodding_lidar_scan, straight_stairs


def _moments(points: np.ndarray) -> np.ndarray:
    """Moment vector [n, sums, second-moment sums] of the points (n, 3) [m]."""
    S = points.T @ points
    return np.array([len(points), *points.sum(axis=0), *S[np.triu_indices(3)]])


def test_line_moments_keep_count_and_sums_and_only_the_spread_along_the_line():
    from perception.planes.scanline_denoise import line_moments
    from perception.planes.scanline_fit import covariance

    rng = np.random.default_rng(0)
    t = np.linspace(-0.5, 0.5, 101)
    direction = np.array([0.6, 0.8, 0.0])
    pts = t[:, None] * direction + rng.normal(0.0, 0.01, size=(101, 3))  # 1 cm scatter
    m = _moments(pts)[None, :]
    md = line_moments(m)
    np.testing.assert_allclose(md[0, :4], m[0, :4], rtol=0, atol=1e-12)
    a, b, c, d, e, f, *_ = covariance(md[0])
    C = np.array([[a, b, c], [b, d, e], [c, e, f]])
    w, v = np.linalg.eigh(C)
    # Rank one: the two small eigenvalues vanish up to rounding (1e-12 m^2) ...
    np.testing.assert_allclose(w[:2], 0.0, atol=1e-12)
    # ... and the kept spread is the points' largest one (rounding, 1e-12 m^2).
    np.testing.assert_allclose(w[2], np.linalg.eigvalsh(np.cov(pts.T, bias=True))[2], atol=1e-12)
    np.testing.assert_allclose(abs(v[:, 2] @ direction), 1.0, atol=1e-3)  # within ~2.5 deg


def _riser_tilts_deg(seg) -> list[float]:
    return [
        float(np.degrees(np.arcsin(abs(p.normal[2])))) for p in seg.planes if abs(p.normal[2]) < 0.7
    ]


@pytest.mark.parametrize("seed", [0, 2])
def test_line_mean_fits_keep_noisy_risers_vertical(seed):
    """1.5 cm range noise along the beams, risers 15 cm: total least squares over all points
    tilts the risers 2-5 deg (median; up to 38 deg), the line-mean fits 0.1-1.1 deg.
    Measured on seeds 0, 1, 2: medians 3.4 / 3.4 / 5.0 deg (all points) against
    0.6 / 0.3 / 0.6 deg (line means)."""
    from perception.pipeline import LIDAR_SCANLINE

    cloud = nodding_lidar_scan(
        straight_stairs(6, 0.15, 0.30, 1.0), noise_sigma=0.015, rng=np.random.default_rng(seed)
    )
    tls = _riser_tilts_deg(
        segment(cloud, dataclasses.replace(LIDAR_SCANLINE, line_mean_fits=False))
    )
    lm = _riser_tilts_deg(segment(cloud, LIDAR_SCANLINE))
    assert len(lm) >= 5 and len(tls) >= 5
    assert np.median(lm) < 1.2, f"line-mean riser tilts {np.round(lm, 2)} deg"
    assert np.median(lm) < 0.5 * np.median(tls), (np.median(lm), np.median(tls))


def test_merge_keeps_planes_at_an_angle_apart():
    """Two small regions meeting at 50 deg: their joint sigma passes the ratio test with a
    large sigma floor (1 cm), so without the angle test they merge; with 11 deg they don't."""
    from perception.planes import scanline_refine

    x = np.linspace(0.0, 0.04, 10)
    rows = []
    for r in range(3):  # region 0: plane z = 0, rows along x
        rows.append(_moments(np.c_[x, np.full(10, 0.01 * r), np.zeros(10)]))
    normal = np.array([np.sin(np.radians(50)), 0.0, np.cos(np.radians(50))])
    u = np.cross(normal, [0.0, 1.0, 0.0])
    for r in range(3):  # region 1: rows on a plane 50 deg from it
        p = np.c_[x, np.full(10, 0.03 + 0.01 * r), np.zeros(10)]
        p = p[:, 0:1] * u + np.c_[np.zeros(10), p[:, 1], np.zeros(10)]
        rows.append(_moments(p))
    m = np.array(rows)
    label = np.array([0, 0, 0, 1, 1, 1])
    src, dst = np.arange(5), np.arange(1, 6)
    st = np.arange(6) * 12
    merged, num = scanline_refine.merge(m, label, 2, src, dst, st, st + 10, 1.5, 0.01, -2.0)
    assert num == 1, "without the angle test the pair should merge (the test checks nothing)"
    kept, num = scanline_refine.merge(
        m, label, 2, src, dst, st, st + 10, 1.5, 0.01, np.cos(np.radians(11.0))
    )
    assert num == 2
    np.testing.assert_array_equal(kept, label)


def test_reassign_by_offset_gives_a_crease_line_to_the_plane_its_mean_lies_on():
    """A noisy riser line 1 cm below a tread, its scatter along the (horizontal) beam: by
    RMS it fits the tread better (the scatter is across the riser), by its mean the riser."""
    from perception.planes import scanline_refine

    rng = np.random.default_rng(3)
    y = np.linspace(-0.5, 0.5, 80)

    def line(x0, z0, sx, sz):
        return np.c_[x0 + rng.normal(0, sx, 80), y, z0 + rng.normal(0, sz, 80)]  # scan line along y

    tread = [line(0.05 + 0.05 * r, 0.0, 0.01, 0.001) for r in range(4)]  # z = 0, x in front
    riser = [line(0.0, -0.03 - 0.02 * r, 0.015, 0.0) for r in range(4)]  # x = 0, below
    probe = line(0.0, -0.01, 0.015, 0.0)  # on the riser, 1 cm below the crease
    pts = [*tread, *riser, probe]
    m = np.array([_moments(p) for p in pts])
    sigma = np.full(len(pts), 0.016)  # line sigmas about their lines [m]
    label = np.array([0] * 4 + [1] * 4 + [0])  # the probe starts in the tread region
    src, dst = np.array([0, 8]), np.array([8, 4])  # probe between a tread and a riser line
    R = scanline_refine.region_moments(m, np.array([0] * 4 + [1] * 4 + [-1]), 2)
    by_rms, _ = scanline_refine.reassign(m, sigma, label, 2, src, dst, 2.5, 1.0, R, False)
    by_mean, _ = scanline_refine.reassign(m, sigma, label, 2, src, dst, 2.5, 1.0, R, True)
    assert by_rms[8] == 0 and by_mean[8] == 1, (by_rms, by_mean)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("reassign_by", "median"),
        ("core_angle_deg", 0.0),
        ("core_angle_deg", 90.0),
        ("merge_angle_deg", 0.0),
        ("merge_angle_deg", 181.0),
        ("core_band", -0.01),
        ("core_min_lines", 1),
        ("reassign_passes", 0),
        ("line_mean_fits", "no"),
    ],
)
def test_new_thresholds_are_validated(field, value):
    with pytest.raises(ConfigError, match=f"scanline.{field}"):
        ScanlineConfig(**{field: value})
