"""use_fitted: the compiled line-mean normal substitution gives the numpy expressions' bits."""

import numpy as np

from perception.planes.scanline_planes import plane_arrays, use_fitted


def _numpy_reference(
    lab, min_points, fitted_normals, use_label, centroids, covs, normals, offsets, rms
):
    num = len(use_label)
    counts = np.bincount(lab[lab >= 0], minlength=num)
    kept = np.flatnonzero(counts >= min_points)
    use = use_label[kept]
    n = fitted_normals[kept][use]
    n = n * np.where(np.einsum("ij,ij->i", n, normals[use]) < 0, -1.0, 1.0)[:, None]
    normals[use] = n
    offsets[use] = np.einsum("ij,ij->i", n, centroids[use])
    rms[use] = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", n, covs[use], n), 0.0))


def test_use_fitted_matches_numpy_bits():
    rng = np.random.default_rng(0)
    for trial in range(20):
        num = int(rng.integers(1, 40))
        npts = 2000
        idx = np.sort(rng.choice(3 * npts, npts, replace=False))  # valid points' cloud index
        points = rng.normal(size=(3 * npts, 3)) * 3.0
        lab = rng.integers(-1, num, size=npts)
        min_points = 40
        members, bounds, centroids, covs, *_ = plane_arrays(
            points, np.zeros((0, 3)), idx, lab, num, min_points
        )
        K = len(centroids)
        fitted_normals = rng.normal(size=(num, 3))
        fitted_normals /= np.linalg.norm(fitted_normals, axis=1)[:, None]
        use_label = rng.random(num) < 0.7
        normals = rng.normal(size=(K, 3))
        offsets = rng.normal(size=K)
        rms = rng.random(K)
        want = [normals.copy(), offsets.copy(), rms.copy()]
        _numpy_reference(lab, min_points, fitted_normals, use_label, centroids, covs, *want)
        use_fitted(
            lab,
            idx,
            members,
            bounds,
            fitted_normals,
            use_label,
            centroids,
            covs,
            normals,
            offsets,
            rms,
        )
        # Bit-identical (tolerance 0): the kernel mirrors numpy's summation order.
        np.testing.assert_array_equal(normals, want[0], err_msg=f"trial {trial}")
        np.testing.assert_array_equal(offsets, want[1], err_msg=f"trial {trial}")
        np.testing.assert_array_equal(rms, want[2], err_msg=f"trial {trial}")


def test_extract_lines_and_means_gives_line_moments_bits():
    from perception.planes.scanline_denoise import line_moments
    from perception.planes.scanline_lines import (
        extract_lines,
        extract_lines_and_means,
        valid_centred,
    )
    from perception.synthetic import nodding_lidar_scan, straight_stairs

    cloud = nodding_lidar_scan(straight_stairs(), noise_sigma=0.01, rng=np.random.default_rng(0))
    _, row, _, x, y, z, _ = valid_centred(np.ascontiguousarray(cloud.points), cloud.shape[1])
    args = (x, y, z, row, 0.05, 15, 5.0, 5, 0.05, 1e-4, 64)
    st, en, m, sigma, mf = extract_lines_and_means(*args, True)
    assert len(st) > 100
    # Bit-identical (tolerance 0): the same eigen-decomposition as line_moments makes.
    np.testing.assert_array_equal(mf, line_moments(m))
    st2, en2, m2, sigma2 = extract_lines(*args)
    for a, b in ((st, st2), (en, en2), (m, m2), (sigma, sigma2)):
        np.testing.assert_array_equal(a, b)
    assert extract_lines_and_means(*args, False)[4].shape == (0, 10)
