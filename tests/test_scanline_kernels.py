"""Scan-line kernels rewritten for speed give what the plain versions give (exact)."""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_regions import _first_at_or_after


def test_first_at_or_after_is_searchsorted_left():
    """Strictly ascending columns with gaps: the walk down from ``lo + (c - col[lo])`` finds
    numpy's left insertion index, clipped to the range (exact integers, no tolerance)."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(1, 60))
        col = np.cumsum(rng.integers(1, 4, n)).astype(np.int32)  # steps of 1..3 px
        lo = int(rng.integers(0, n))
        hi = int(rng.integers(lo + 1, n + 1))
        for c in range(int(col[lo]) - 2, int(col[hi - 1]) + 3):
            expected = lo + int(np.searchsorted(col[lo:hi], c, side="left"))
            assert _first_at_or_after(col, lo, hi, c) == expected, (lo, hi, c)


def test_hulls_share_scratch_and_match_single_hulls():
    """hulls_xyz (one scratch for all planes, written in place) gives bit for bit the
    polygons of hull_xyz called per plane with its own scratch (exact: no tolerance)."""
    from perception.planes.scanline_hull import hull_xyz, hulls_xyz

    rng = np.random.default_rng(1)
    sizes = [3, 40, 7, 900, 1, 2, 250]
    normals = rng.standard_normal((len(sizes), 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = rng.uniform(-1.0, 1.0, len(sizes))
    pts = [rng.uniform(-2.0, 2.0, (n, 3)) for n in sizes]
    X, Y, Z = (np.ascontiguousarray(np.concatenate([p[:, a] for p in pts])) for a in range(3))
    bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    polygons, vb = hulls_xyz(X, Y, Z, bounds, normals, offsets)
    for k, n in enumerate(sizes):
        b0, b1 = bounds[k], bounds[k + 1]
        single = hull_xyz(
            X[b0:b1], Y[b0:b1], Z[b0:b1], normals[k], offsets[k],
            np.empty(n, np.bool_), np.empty(n), np.empty(n),
        )  # fmt: skip
        np.testing.assert_array_equal(polygons[vb[k] : vb[k + 1]], single, err_msg=f"plane {k}")


def test_seed_and_grow_is_grow_of_seeds():
    """The fused seeding and growing (only still-untried unfloored seeds ordered) labels
    the line segments exactly as grow(seeds(...)), on noisy and noise-free synthetic
    sweeps and a low sigma floor (many unfloored seeds)."""
    from perception.planes.scanline import ScanlineConfig
    from perception.planes.scanline_lines import extract_lines, valid_centred
    from perception.planes.scanline_regions import grow, neighbours, seed_and_grow, seeds
    from perception.synthetic import nodding_lidar_scan, straight_stairs

    for noise, floor in ((0.01, 1e-4), (0.0, 1e-4), (0.005, 1e-6)):
        cloud = nodding_lidar_scan(
            straight_stairs(), noise_sigma=noise, rng=np.random.default_rng(3)
        )
        cfg = ScanlineConfig(sigma_floor=floor)
        idx, row, col, x, y, z, _ = valid_centred(
            np.ascontiguousarray(cloud.points), cloud.shape[1]
        )
        st, en, m, sigma = extract_lines(
            x, y, z, row, cfg.gap_distance, cfg.run_length, cfg.split_factor,
            cfg.min_line_points, cfg.min_line_length, cfg.sigma_floor, cfg.max_split_rounds,
        )  # fmt: skip
        src, dst, down_ptr, nbr, ptr = neighbours(st, en, row, col, x, y, z, cfg.row_gap_distance)
        grow_args = (cfg.grow_factor, cfg.offset_factor, cfg.min_plane_points)
        grow_args += (cfg.min_plane_lines, cfg.max_grow_iterations)
        tri = seeds(m, sigma, src, dst, down_ptr, cfg.seed_factor, cfg.sigma_floor)
        label, num = grow(m, sigma, nbr, ptr, tri, *grow_args)
        fused, num_fused = seed_and_grow(
            m, sigma, src, dst, down_ptr, nbr, ptr, cfg.seed_factor, cfg.sigma_floor, *grow_args
        )
        assert num >= 3
        assert num_fused == num
        np.testing.assert_array_equal(fused, label, err_msg=f"noise {noise}, floor {floor}")
