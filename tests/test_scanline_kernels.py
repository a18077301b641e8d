"""Scan-line kernels rewritten for speed give what the plain versions give (exact)."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_covariance_eigen_is_eigh_to_rounding():
    """The Jacobi eigen-decomposition of build_planes(eigen="jacobi") equals numpy's eigh
    to rounding on covariances of metre-sized point sets, plane-like, line-like, disc-like
    and isotropic (close eigenvalues included): eigenvalues within 1e-14 of the trace
    [m^2]; normals within 1e-9 rad (|sin| of the angle, sign free) where the smallest
    eigenvalue is separated from the next by more than 1e-3 of the trace."""
    from perception.planes.scanline_fit import covariance_eigen

    rng = np.random.default_rng(5)
    covs = []
    spreads = ((1.0, 0.5, 0.01), (1.0, 0.3, 1e-4), (0.3, 0.1, 0.005), (1.0, 0.7, 0.4))
    for spread in spreads + ((2.0, 0.01, 0.01), (0.5, 0.5, 0.01), (0.5, 0.5, 0.5)):
        for _ in range(40):
            Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            p = rng.normal(size=(200, 3)) * spread @ Q.T
            covs.append(np.cov(p.T, bias=True))
    for lam in ((1e-4, 1e-4, 2.0), (1e-4, 0.25, 0.25), (0.25, 0.25, 0.25)):  # exact [m^2]
        for _ in range(20):
            Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
            covs.append(Q @ np.diag(lam) @ Q.T)
    covs.append(np.zeros((3, 3)))
    covs = np.array(covs)
    vals, vecs, root = covariance_eigen(covs)
    w, v = np.linalg.eigh(covs)
    scale = np.trace(covs, axis1=1, axis2=2)[:, None] + 1e-300
    np.testing.assert_allclose(vals / scale, np.clip(w, 0.0, None) / scale, atol=1e-14, rtol=0)
    np.testing.assert_array_equal(root, np.sqrt(vals[:, 0]))
    np.testing.assert_allclose(np.linalg.norm(vecs[:, :, 0], axis=1), 1.0, atol=1e-15)
    apart = (w[:, 1] - w[:, 0]) > 1e-3 * scale[:, 0]
    assert apart.sum() > 200
    sin = np.linalg.norm(np.cross(vecs[apart, :, 0], v[apart, :, 0]), axis=1)
    np.testing.assert_allclose(sin, 0.0, atol=1e-9)


def test_covariance_eigen_non_finite_is_nan_as_eigh():
    """A NaN or inf entry gives NaN eigenvalues, eigenvector and rms (numpy's eigh gives
    NaN too), not the diagonal of a matrix the sweeps never touched; finite rows as before."""
    from perception.planes.scanline_fit import covariance_eigen

    good = np.diag([1e-4, 0.25, 1.0])
    covs = np.array([good, good.copy(), good.copy()])
    covs[1, 0, 1] = covs[1, 1, 0] = np.nan
    covs[2, 2, 2] = np.inf
    vals, vecs, root = covariance_eigen(covs)
    assert np.isnan(vals[1:]).all() and np.isnan(vecs[1:]).all() and np.isnan(root[1:]).all()
    np.testing.assert_allclose(vals[0], [1e-4, 0.25, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(root[0], 0.01, rtol=1e-15)


def test_build_planes_rejects_unknown_eigen():
    from models.errors import ConfigError
    from perception.planes.scanline_planes import build_planes

    with pytest.raises(ConfigError, match="eigen"):
        build_planes(np.zeros((3, 3)), np.arange(3), np.zeros(3, np.int64), 1, None, 3, eigen="x")


def test_distinct_is_numpy_unique():
    """_distinct (marks in a table of flags or a sort, by the bound) gives np.unique of the
    codes (exact integers)."""
    from perception.planes.scanline_refine import _distinct

    rng = np.random.default_rng(9)
    for num, n in ((5, 3), (90, 600), (130, 1100), (400, 50), (1, 0)):
        codes = rng.integers(0, num * num, n).astype(np.int64)
        for bound in (0, num * num):
            np.testing.assert_array_equal(_distinct(codes, bound), np.unique(codes))
