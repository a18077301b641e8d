"""Scan-line grouping's reused arrays: results never alias them, kernels into them match."""

import numpy as np

from perception.planes.scanline import ScanlineConfig, segment
from perception.synthetic import nodding_lidar_scan, straight_stairs


def _snapshot(seg):
    return seg.labels.copy(), [
        (p.normal.copy(), p.offset, p.inliers.copy(), np.asarray(p.polygon).copy())
        for p in seg.planes
    ]


def test_segment_results_survive_the_next_call():
    """A second segment() call (other cloud, other size) reuses the valid-point arrays;
    the first call's labels, normals, inliers and outlines stay as they were, bit for bit."""
    rng = np.random.default_rng(0)
    a = nodding_lidar_scan(straight_stairs(), noise_sigma=0.01, rng=rng)
    b = nodding_lidar_scan(straight_stairs(num_steps=3), noise_sigma=0.01, rng=rng)
    cfg = ScanlineConfig()
    first = segment(a, cfg)
    before = _snapshot(first)
    assert len(first.planes) > 0
    segment(b, cfg)
    segment(a, cfg)
    labels, planes = _snapshot(first)
    np.testing.assert_array_equal(labels, before[0])
    assert len(planes) == len(before[1])
    for (n, o, i, poly), (n0, o0, i0, poly0) in zip(planes, before[1], strict=True):
        np.testing.assert_array_equal(n, n0)
        assert o == o0
        np.testing.assert_array_equal(i, i0)
        np.testing.assert_array_equal(poly, poly0)


def test_valid_centred_into_equals_valid_centred():
    """valid_centred_into on larger, dirty arrays gives valid_centred's outputs bitwise."""
    from perception.planes.scanline_valid import valid_centred, valid_centred_into

    rng = np.random.default_rng(3)
    cols = 37
    pts = rng.normal(size=(cols * 11 + 5, 3))
    pts[rng.random(len(pts)) < 0.4] = np.nan
    n = len(pts)
    want = valid_centred(pts, cols)
    big = n + 100
    bufs = [np.full(big, 7, np.int64), np.full(big, 7, np.int32), np.full(big, 7, np.int32)]
    bufs += [np.full(big, 7.0), np.full(big, 7.0), np.full(big, 7.0)]
    where = np.full(n, 7, np.int32)
    k = valid_centred_into(pts, cols, *bufs, where)
    got = [b[:k] for b in bufs] + [where]
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)
