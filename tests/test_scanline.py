"""Tests of scan-line grouping plane segmentation (perception/planes/scanline.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models.errors import ConfigError, PointCloudError
from perception.cloud import PointCloud
from perception.planes import get_segmenter
from perception.planes.base import labels_from_planes
from perception.planes.scanline import ScanlineConfig, segment
from perception.synthetic import nodding_lidar_scan, straight_stairs

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
STEPS, RISE, GOING, WIDTH = 6, 0.15, 0.30, 1.0
MIN_SURFACE_POINTS = 100  # a tread or riser with fewer visible points is not required


def _surfaces(points: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """True treads and risers of ``straight_stairs()``: (name, point mask, normal, offset).

    Normals point towards the sensor (up for treads, -x for risers); ``normal @ p = offset``.
    """
    x, y, z = points.T
    on_stair = np.abs(y) <= WIDTH / 2 + 1e-9
    out = []
    for i in range(STEPS):
        x1 = (i + 1) * GOING + (1.0 if i == STEPS - 1 else 0.0)
        top = (i + 1) * RISE
        tread = on_stair & (np.abs(z - top) < 1e-9) & (x >= i * GOING - 1e-9) & (x <= x1 + 1e-9)
        out.append((f"tread{i}", tread, np.array([0.0, 0.0, 1.0]), top))
        riser = (
            on_stair & (np.abs(x - i * GOING) < 1e-9) & (z >= i * RISE - 1e-9) & (z <= top + 1e-9)
        )
        out.append((f"riser{i}", riser, np.array([-1.0, 0.0, 0.0]), -i * GOING))
    return out


def _best_match(seg, mask):
    """Plane index with the largest overlap with ``mask``, and the two overlap fractions."""
    counts = np.bincount(seg.labels[mask & (seg.labels >= 0)], minlength=len(seg.planes))
    k = int(np.argmax(counts)) if len(counts) else -1
    if k < 0 or counts[k] == 0:
        return -1, 0.0, 0.0
    return k, counts[k] / mask.sum(), counts[k] / len(seg.planes[k].inliers)


def _check_labels(seg, num_points):
    assert seg.method == "scanline"
    assert seg.labels.shape == (num_points,) and seg.labels.dtype == np.int32
    np.testing.assert_array_equal(seg.labels, labels_from_planes(seg.planes, num_points))
    all_inliers = np.concatenate([p.inliers for p in seg.planes] + [np.zeros(0, np.int64)])
    assert len(np.unique(all_inliers)) == len(all_inliers), "a point is in two planes"
    assert seg.runtime_s > 0


@pytest.fixture(scope="module")
def clean_scan():
    return nodding_lidar_scan(straight_stairs(STEPS, RISE, GOING, WIDTH))


def test_noise_free_stairs_exact(clean_scan):
    seg = segment(clean_scan)
    _check_labels(seg, len(clean_scan))
    checked = 0
    for name, mask, normal, offset in _surfaces(clean_scan.points):
        if mask.sum() < MIN_SURFACE_POINTS:
            continue
        checked += 1
        k, recall, precision = _best_match(seg, mask)
        assert recall >= 0.99 and precision >= 0.999, f"{name}: {recall=:.3f} {precision=:.4f}"
        plane = seg.planes[k]
        # Noise-free geometry: normal within 1e-6 rad, offset within 1e-6 m of the truth.
        angle = np.arccos(np.clip(plane.normal @ normal, -1.0, 1.0))
        assert angle < 1e-6, f"{name}: normal {plane.normal} is {angle} rad off"
        np.testing.assert_allclose(plane.offset, offset, atol=1e-6, err_msg=name)
        assert plane.rms < 1e-6, name
    assert checked >= 10, f"only {checked} surfaces visible"


def test_noise_free_floor_is_planar(clean_scan):
    seg = segment(clean_scan)
    floor = [p for p in seg.planes if abs(p.offset) < 1e-6 and p.normal[2] > 1 - 1e-12]
    assert floor, "floor not found"
    # Floor seen left and right of the flight: every inlier at z = 0 within 1e-9 m.
    for p in floor:
        np.testing.assert_allclose(clean_scan.points[p.inliers, 2], 0.0, atol=1e-9)


def test_noisy_stairs_recovered():
    rng = np.random.default_rng(7)
    stairs = straight_stairs(STEPS, RISE, GOING, WIDTH)
    cloud = nodding_lidar_scan(stairs, noise_sigma=0.01, rng=rng)
    clean = nodding_lidar_scan(stairs)
    seg = segment(cloud)
    _check_labels(seg, len(cloud))
    found = 0
    for name, mask, normal, _ in _surfaces(clean.points):  # truth from the clean rays
        if mask.sum() < 500:
            continue
        k, recall, precision = _best_match(seg, mask)
        # With 1 cm range noise and ~1.3 cm between scan lines the line next to an edge is
        # ambiguous and may join the neighbouring plane.
        assert recall >= 0.7 and precision >= 0.7, f"{name}: {recall=:.3f} {precision=:.3f}"
        plane = seg.planes[k]
        # Tread heights / riser positions at the surface centre within 5 mm.
        centre = clean.points[mask].mean(axis=0)
        np.testing.assert_allclose(plane.distance(centre), 0.0, atol=5e-3, err_msg=name)
        # Normals within 1 deg (treads) and 4 deg (risers: 15 cm tall, and range noise
        # along slanted rays tilts a least-squares fit by about 1-2 deg).
        angle = np.degrees(np.arccos(min(plane.normal @ normal, 1.0)))
        assert angle < (1.0 if name.startswith("tread") else 4.0), f"{name}: {angle:.2f} deg"
        found += 1
    assert found == 9


def test_random_noise_gives_no_large_planes():
    rng = np.random.default_rng(3)
    rows, cols = 100, 200
    # A range image of pure noise: every beam hits a random range in [2, 2.3] m.
    pitch, yaw = np.meshgrid(
        np.radians(np.linspace(10, 40, rows)), np.radians(np.linspace(-30, 30, cols)), indexing="ij"
    )
    dirs = np.stack([np.cos(yaw) * np.cos(pitch), np.sin(yaw), -np.cos(yaw) * np.sin(pitch)], -1)
    ranges = rng.uniform(2.0, 2.3, size=(rows, cols, 1))
    cloud = PointCloud(points=(dirs * ranges).reshape(-1, 3), shape=(rows, cols))
    seg = segment(cloud)
    _check_labels(seg, len(cloud))
    assert sum(len(p.inliers) for p in seg.planes) < 0.01 * len(cloud)
    cube = PointCloud(points=rng.uniform(-1, 1, size=(rows * cols, 3)), shape=(rows, cols))
    assert segment(cube).planes == []


def test_unorganized_cloud_raises(clean_scan):
    flat = PointCloud(points=clean_scan.points)
    with pytest.raises(PointCloudError, match="scanline needs an organized cloud"):
        segment(flat)


def test_registry_and_config_validation(clean_scan):
    assert get_segmenter("scanline") is segment
    with pytest.raises(ConfigError, match="gap_distance"):
        ScanlineConfig(gap_distance=0.0)
    with pytest.raises(ConfigError, match="run_length"):
        ScanlineConfig(run_length=0)
    empty = PointCloud(points=np.full((12, 3), np.nan), shape=(3, 4))
    seg = segment(empty)
    assert seg.planes == [] and np.all(seg.labels == -1)


def _ppe_matches(path: Path, min_overlap: float = 0.8) -> tuple[int, int]:
    """(correctly detected labelled planes, number of labelled planes), Hoover et al. 80 %."""
    from pypcd4 import PointCloud as PCD

    pc = PCD.from_path(path)
    arr = pc.numpy(("x", "y", "z", "intensity"))
    truth = arr[:, 3].astype(np.int64)
    cloud = PointCloud(
        points=arr[:, :3].astype(np.float64), shape=(pc.metadata.height, pc.metadata.width)
    )
    seg = segment(cloud)
    _check_labels(seg, len(cloud))
    good = 0
    names = np.unique(truth[truth >= 10])
    for name in names:
        k, recall, precision = _best_match(seg, truth == name)
        good += int(k >= 0 and recall >= min_overlap and precision >= min_overlap)
    return good, len(names)


def test_real_labelled_cloud_ppe_100():
    path = DATA / "ppe" / "test_100.pcd"
    if not path.exists():
        pytest.skip(f"{path} not present")
    good, total = _ppe_matches(path)
    print(f"scanline on ppe/test_100.pcd: {good} of {total} labelled planes with >= 80 % overlap")
    assert total == 12
    assert good >= 8  # measured 9; two of the 12 planes have only 9 and 16 points


def test_real_labelled_cloud_ppe_500():
    path = DATA / "ppe" / "test_500.pcd"
    if not path.exists():
        pytest.skip(f"{path} not present")
    good, total = _ppe_matches(path)
    print(f"scanline on ppe/test_500.pcd: {good} of {total} labelled planes with >= 80 % overlap")
    assert total == 38
    assert good >= 30  # measured 32


# ------------------------------------------------------------------ numba kernels
def _random_covariances(rng, count):
    """Covariances (count, 3, 3) [m^2] of plane-, line- and blob-like point sets."""
    out = []
    for k in range(count):
        spread = [(1.0, 0.5, 1e-4), (1.0, 1e-3, 1e-3), (1.0, 0.7, 0.3), (1.0, 1.0, 1e-6)][k % 4]
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        out.append(R @ np.diag(np.square(spread)) @ R.T)
    return np.array(out)


def _moments_of(cov, mean, n=100.0):
    """Moment vector [n, sums, second-moment sums] of a set with this covariance and mean."""
    S = n * (cov + np.outer(mean, mean))
    return np.array([n, *(n * mean), S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]])


def test_closed_form_fits_match_lapack():
    from perception.planes.scanline_fit import (
        largest_eigenvalue,
        line_of,
        plane_of,
        smallest_eigenvalue,
    )

    rng = np.random.default_rng(11)
    for cov in _random_covariances(rng, 40):
        w, V = np.linalg.eigh(cov)
        a, b, c, d, e, f = cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2]
        # Eigenvalues within 1e-14 m^2 absolute (covariances of order 1 m^2) when simple;
        # a double root (a line's two small eigenvalues) is ill-conditioned for any
        # polynomial solver (as for the trigonometric one): within sqrt(eps) ~ 1e-7 m^2.
        tol0 = 1e-14 if w[1] - w[0] > 1e-3 else 1e-7
        tol2 = 1e-14 if w[2] - w[1] > 1e-3 else 1e-7
        np.testing.assert_allclose(smallest_eigenvalue(a, b, c, d, e, f), w[0], atol=tol0)
        np.testing.assert_allclose(largest_eigenvalue(a, b, c, d, e, f), w[2], atol=tol2)
        mean = rng.normal(size=3)
        nx, ny, nz, offset, sigma = plane_of(_moments_of(cov, mean))
        normal = np.array([nx, ny, nz])
        # Plane normal within 1e-6 (unit vectors, sign free) where the plane is well posed.
        if w[1] > 100 * w[0]:
            np.testing.assert_allclose(abs(normal @ V[:, 0]), 1.0, atol=1e-6)
            np.testing.assert_allclose(offset, normal @ mean, atol=1e-9)
        # sigma [m] within 1e-7 when the plane is well posed (a simple smallest eigenvalue;
        # for a line the plane and its sigma are ill-conditioned, as with any solver).
        if tol0 < 1e-10:
            np.testing.assert_allclose(sigma, np.sqrt(max(w[0], 0.0)), atol=1e-7)
        r = line_of(_moments_of(cov, mean))
        direction, second = np.array(r[3:6]), np.array(r[6:9])
        np.testing.assert_allclose(r[:3], mean, atol=1e-9)
        # Line direction within 1e-6 while the largest eigenvalue is simple (not a disc).
        if w[2] > 1.01 * w[1]:
            np.testing.assert_allclose(abs(direction @ V[:, 2]), 1.0, atol=1e-6)
        np.testing.assert_allclose(abs(second @ direction), 0.0, atol=1e-9)
        if w[2] > 1.01 * w[1] > 1.01**2 * w[0]:
            np.testing.assert_allclose(abs(second @ V[:, 1]), 1.0, atol=1e-6)
        # sigma = sqrt(lam0 + lam1) within 1e-6 m.
        np.testing.assert_allclose(r[9], np.sqrt(w[0] + w[1]), atol=1e-6)


def test_hull_matches_qhull_on_noisy_edges_and_grids():
    """The octagon + quickhull-step prefilter keeps every hull vertex: rotated rectangles
    whose edges are noisy in the plane (most points near the hull, like tread edges) and
    an exact grid (collinear boundary points, ties in both in-plane axes) give Qhull's
    polygon (vertices to 1e-12 m, same cyclic counter-clockwise order)."""
    from perception.planes.base import hull_polygon
    from perception.planes.scanline_planes import hull

    rng = np.random.default_rng(12)
    normal = np.array([0.0, 0.0, 1.0])
    clouds = []
    for k in range(8):
        n = [300, 3000][k % 2]
        a = rng.uniform(0, np.pi)
        uv = rng.uniform(-1, 1, size=(n, 2)) * [1.0, 0.3]
        edge = rng.random(n) < 0.5  # half the points on the edges, 1 cm noise
        uv[edge, 1] = np.sign(uv[edge, 1]) * 0.3 + rng.normal(scale=0.01, size=edge.sum())
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        clouds.append(np.c_[uv @ rot.T + [3.0, -2.0], rng.normal(scale=0.003, size=n)])
    g = np.arange(12.0) * 0.05
    clouds.append(np.c_[np.repeat(g, 12), np.tile(g, 12), np.zeros(144)])
    for k, pts in enumerate(clouds):
        offset = float(normal @ pts.mean(axis=0))
        mine = hull(pts, np.arange(len(pts)), normal, offset)
        ref = hull_polygon(pts, normal, offset)
        assert len(mine) == len(ref), (k, len(mine), len(ref))
        start = int(np.argmin(np.linalg.norm(ref - mine[0], axis=1)))
        np.testing.assert_allclose(np.roll(ref, -start, axis=0), mine, atol=1e-12, err_msg=k)


def test_hull_matches_qhull():
    from scipy.spatial import ConvexHull

    from perception.planes.base import hull_polygon
    from perception.planes.scanline_planes import hull

    rng = np.random.default_rng(5)
    normal = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    for k in range(6):
        n = [30, 200, 2000][k % 3]
        if k < 3:  # a noisy disc
            pts = rng.normal(size=(n, 3)) * [1.0, 0.6, 0.002]
        else:  # a noisy rectangle (many points near straight edges, like a tread)
            pts = rng.uniform(-1, 1, size=(n, 3)) * [1.0, 0.3, 0.0]
            pts[:, 2] = rng.normal(scale=0.005, size=n)
        offset = float(normal @ pts.mean(axis=0))
        mine = hull(pts, np.arange(n), normal, offset)
        ref = hull_polygon(pts, normal, offset)
        # Same vertices (to 1e-12 m), same cyclic counter-clockwise order.
        assert len(mine) == len(ref), (k, len(mine), len(ref))
        start = int(np.argmin(np.linalg.norm(ref - mine[0], axis=1)))
        np.testing.assert_allclose(np.roll(ref, -start, axis=0), mine, atol=1e-12)
        assert ConvexHull(mine[:, :2]).volume > 0
    # Collinear points: the two extremes along the first in-plane axis, as hull_polygon.
    line = np.c_[np.linspace(0, 1, 10), np.zeros(10), np.zeros(10)]
    up = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(hull(line, np.arange(10), up, 0.0), hull_polygon(line, up, 0.0))


def test_line_split_at_a_crease():
    from perception.planes.scanline_lines import extract_lines

    # One scan line: 40 points along x, then 40 going up at 45 deg (a crease at x = 0.4 m).
    t = np.linspace(0.0, 0.39, 40)
    x = np.r_[t, 0.4 + t / np.sqrt(2)]
    z = np.r_[np.zeros(40), t / np.sqrt(2)]
    y, row = np.zeros(80), np.zeros(80, np.int32)
    cfg = ScanlineConfig()
    st, en, m, sigma = extract_lines(
        x, y, z, row, cfg.gap_distance, cfg.run_length, cfg.split_factor,
        cfg.min_line_points, cfg.min_line_length, cfg.sigma_floor, cfg.max_split_rounds,
    )  # fmt: skip
    # Two lines meeting at the crease (the split point goes to either side: +-1 point).
    assert len(st) == 2 and st[0] == 0 and en[1] == 80
    assert abs(en[0] - 40) <= 1 and st[1] == en[0]
    np.testing.assert_allclose(m[:, 0], en - st)
    np.testing.assert_allclose(sigma, cfg.sigma_floor)  # noise-free: floored


def test_planes_are_those_make_plane_builds(clean_scan):
    from perception.planes.base import make_plane

    rng = np.random.default_rng(2)
    cloud = nodding_lidar_scan(
        straight_stairs(STEPS, RISE, GOING, WIDTH), noise_sigma=0.01, rng=rng
    )
    # Total least squares over the inliers (line_mean_fits=False), as make_plane fits.
    seg = segment(cloud, ScanlineConfig(line_mean_fits=False))
    assert len(seg.planes) >= 9
    for p in seg.planes:
        q = make_plane(cloud.points, p.inliers)
        if cloud.origins is not None:
            view = cloud.origins[p.inliers[:: max(1, len(p.inliers) // 64)]].mean(axis=0)
            q = make_plane(cloud.points, p.inliers, viewpoint=view)
        # The same fit up to rounding: 1e-12 (unit normal), 1e-12 m, 1e-15 m^2.
        np.testing.assert_allclose(p.normal, q.normal, atol=1e-12)
        np.testing.assert_allclose(p.offset, q.offset, atol=1e-12)
        np.testing.assert_allclose(p.centroid, q.centroid, atol=1e-12)
        np.testing.assert_allclose(p.eigenvalues, q.eigenvalues, atol=1e-15)
        np.testing.assert_allclose(p.rms, q.rms, atol=1e-9)
        assert len(p.polygon) == len(q.polygon)
        start = int(np.argmin(np.linalg.norm(q.polygon - p.polygon[0], axis=1)))
        np.testing.assert_allclose(np.roll(q.polygon, -start, axis=0), p.polygon, atol=1e-9)


def test_bench_entry_point_runs(tmp_path, capsys):
    from perception.planes.scanline_bench import load_clouds, main, save_clouds

    cloud = nodding_lidar_scan(straight_stairs(STEPS, RISE, GOING, WIDTH))
    path = tmp_path / "clouds.npz"
    save_clouds(path, [cloud])
    (back,) = load_clouds(path)
    np.testing.assert_array_equal(back.points, cloud.points)
    assert back.shape == cloud.shape
    assert main(["--clouds", str(path), "--calls", "2"]) == 0
    out = capsys.readouterr().out
    assert "first call" in out and "clouds[0]" in out


def test_stable_argsort_matches_numpy_mergesort():
    """The shared sort kernel orders as ``np.argsort(kind="mergesort")`` (ties by index)."""
    from perception.planes.scanline_sort import argsort

    rng = np.random.default_rng(3)
    for n in (0, 1, 2, 15, 16, 17, 33, 1000):
        for keys in (
            rng.random(n),
            rng.integers(0, 4, n).astype(np.float64),  # many ties
            np.sort(rng.random(n))[::-1].copy(),  # descending
        ):
            np.testing.assert_array_equal(argsort(keys), np.argsort(keys, kind="mergesort"))


def test_radix_argsort_of_positive_keys_matches_numpy_mergesort():
    """argsort_positive (radix sort of the bit patterns) orders positive keys as
    ``np.argsort(kind="mergesort")``: distinct keys over 12 decades, ties, equal leading
    bytes (skipped passes), and the merge-sort fallback for zero, negative and inf keys."""
    from perception.planes.scanline_sort import argsort_positive

    rng = np.random.default_rng(14)
    for n in (0, 1, 2, 17, 1000, 5000):
        wide = 10.0 ** rng.uniform(-6, 6, n)
        for keys in (
            wide,
            np.round(rng.random(n), 2) + 1e-4,  # many ties
            1.0 + rng.random(n) * 1e-9,  # only the low bytes differ
            np.where(rng.random(n) < 0.1, 0.0, wide),  # zeros: fallback
            np.where(rng.random(n) < 0.1, -wide, wide),  # negatives: fallback
            np.where(rng.random(n) < 0.1, np.inf, wide),  # inf: fallback
        ):
            np.testing.assert_array_equal(
                argsort_positive(keys), np.argsort(keys, kind="mergesort"), err_msg=n
            )


def test_merge_with_many_labels():
    """Region merging with sparse labels up to 3000 (pair codes up to 9e6) merges co-planar
    neighbours: two identical regions joined by row edges become one."""
    from perception.planes import scanline_refine

    m = np.array([[5.0, 0, 0, 0, 1, 0, 0, 1, 0, 0]] * 4)
    label = np.array([0, 3000, 0, 3000])
    src, dst = np.array([0, 1]), np.array([1, 2])
    st, en = np.array([0, 5, 10, 15]), np.array([5, 10, 15, 20])
    big, num = scanline_refine.merge(m, label, 3001, src, dst, st, en, 1.5, 1e-4, -2.0)
    np.testing.assert_array_equal(big, [0, 0, 0, 0])
    assert num == 1


def test_positive_definite_test_matches_smallest_eigenvalue():
    """The seed shortcut's test (C - tau I positive definite) agrees with the eigenvalues."""
    from perception.planes.scanline_seeds import _positive_definite

    rng = np.random.default_rng(7)
    for cov in _random_covariances(rng, 60):
        lam0 = np.linalg.eigvalsh(cov)[0]
        a, b, c, d, e, f = cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2]
        for tau in (0.5 * lam0, 0.99 * lam0, 1.01 * lam0, 2.0 * lam0 + 1e-12):
            # Away from tau = lam0 (1 % margin, far above rounding) the answer is exact.
            assert _positive_definite(a, b, c, d, e, f, tau) == (lam0 > tau), (lam0, tau)


def test_seed_order_matches_lexsort():
    """Seeds ordered by the compiled kernel as the numpy formulation orders them: floored
    keys first by more points, then by key, more points, index (np.lexsort)."""
    from perception.planes.scanline_seeds import _order_floored, _ordered

    rng = np.random.default_rng(8)
    floor = 0.008
    for n in (0, 1, 7, 300):
        key = np.where(rng.random(n) < 0.5, floor, floor + rng.integers(0, 5, n) * 1e-3)
        minus_points = -rng.integers(10, 15, n).astype(np.float64)  # many ties
        tri = rng.integers(0, 1000, (n, 3))
        floored, rest = _order_floored(key, minus_points, floor)
        rest = rest[np.lexsort((minus_points[rest], key[rest]))]
        expected = tri[np.concatenate((floored, rest)).astype(np.int64)]
        np.testing.assert_array_equal(_ordered(tri, key, minus_points, floor), expected)


def test_line_moments_are_the_direct_sums():
    """Segment moments from the per-group prefix sums equal the sums over each segment's
    points (to 1e-9 relative: rounding of the prefix differences only)."""
    from perception.planes.scanline_lines import extract_lines, valid_points

    rng = np.random.default_rng(4)
    cloud = nodding_lidar_scan(
        straight_stairs(STEPS, RISE, GOING, WIDTH), noise_sigma=0.01, rng=rng
    )
    cfg = ScanlineConfig()
    _, row, _, x, y, z = valid_points(np.ascontiguousarray(cloud.points), cloud.shape[1])
    for v in (x, y, z):
        v -= v.mean()
    st, en, m, sigma = extract_lines(
        x, y, z, row, cfg.gap_distance, cfg.run_length, cfg.split_factor,
        cfg.min_line_points, cfg.min_line_length, cfg.sigma_floor, cfg.max_split_rounds,
    )  # fmt: skip
    assert len(st) > 100
    for i in range(len(st)):
        p = np.c_[x[st[i] : en[i]], y[st[i] : en[i]], z[st[i] : en[i]]]
        S = p.T @ p
        direct = [len(p), *p.sum(0), S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]]
        np.testing.assert_allclose(m[i], direct, rtol=1e-9, atol=1e-9, err_msg=f"segment {i}")
    assert np.all(sigma >= cfg.sigma_floor)


def _line_moments(points: np.ndarray) -> np.ndarray:
    """Moment vector [n, sums, second-moment sums] of the points (n, 3) [m]."""
    S = points.T @ points
    return np.array([len(points), *points.sum(axis=0), *S[np.triu_indices(3)]])


def test_merge_chains_over_rounds():
    """Four co-planar regions in a chain merge into one over several rounds (each region
    merges at most once per round; the pairs carry over with the merged labels)."""
    from perception.planes import scanline_refine

    x = np.linspace(0.0, 1.0, 20)
    m = np.array([_line_moments(np.c_[x, np.full(20, 0.05 * r), np.zeros(20)]) for r in range(8)])
    label = np.array([0, 0, 1, 1, 2, 2, 3, 3])
    src, dst = np.arange(7), np.arange(1, 8)  # rows 0 - 1 - ... - 7
    st = np.arange(8) * 25
    new, num = scanline_refine.merge(m, label, 4, src, dst, st, st + 20, 1.5, 1e-4, -2.0)
    np.testing.assert_array_equal(new, np.zeros(8, np.int64))
    assert num == 1


def test_valid_points_are_the_finite_ones_in_row_major_order():
    from perception.planes.scanline_lines import valid_points

    rng = np.random.default_rng(7)
    rows, cols = 9, 13
    pts = rng.normal(size=(rows * cols, 3))
    pts[rng.random(len(pts)) < 0.4] = np.nan
    pts[5, 1], pts[17, 2], pts[30, 0] = np.inf, -np.inf, np.nan  # one bad coordinate each
    idx, row, col, x, y, z = valid_points(pts, cols)
    expected = np.flatnonzero(np.isfinite(pts).all(axis=1))
    np.testing.assert_array_equal(idx, expected)
    np.testing.assert_array_equal(row, expected // cols)
    np.testing.assert_array_equal(col, expected % cols)
    # Copies of the coordinates: exact (atol 0).
    np.testing.assert_array_equal(np.c_[x, y, z], pts[expected])
    assert row.dtype == np.int32 and col.dtype == np.int32 and idx.dtype == np.int64
    empty = valid_points(np.full((2 * cols, 3), np.nan), cols)
    assert all(len(a) == 0 for a in empty)


def test_valid_centred_is_valid_points_then_numpy_centring_bitwise():
    """valid_centred = valid_points, then ``v -= v.mean()`` (numpy's pairwise mean), to the
    bit (atol 0), and the image-to-point map; on a cloud with 40 % holes and on numpy's
    pairwise block sizes (7, 8, 128, 129, 1000 and 100 003 valid points: deep recursion)."""
    from perception.planes.scanline_lines import valid_centred, valid_points

    rng = np.random.default_rng(11)
    cols = 13
    for n_valid in (7, 8, 128, 129, 1000, 100_003, None):
        pts = rng.normal(size=(cols * max(160, (n_valid or 0) // cols + 1), 3)) * 3.0 + 1.5
        if n_valid is None:
            pts[rng.random(len(pts)) < 0.4] = np.nan
        else:
            pts[rng.permutation(len(pts))[n_valid:]] = np.nan
        idx, row, col, x, y, z = valid_points(pts, cols)
        for v in (x, y, z):
            v -= v.mean()
        got = valid_centred(pts, cols)
        for a, b in zip(got[:6], (idx, row, col, x, y, z), strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"{n_valid} valid points")
            assert a.dtype == b.dtype
        expected_where = np.full(len(pts), -1)
        expected_where[idx] = np.arange(len(idx))
        np.testing.assert_array_equal(got[6], expected_where)
    empty = valid_centred(np.full((2 * cols, 3), np.nan), cols)
    assert all(len(a) == 0 for a in empty[:6]) and np.all(empty[6] == -1)


def test_plane_arrays_with_labels_in_any_order():
    from perception.planes.scanline_planes import plane_arrays

    rng = np.random.default_rng(8)
    n = 500
    pts = rng.normal(size=(n + 40, 3))
    idx = np.sort(rng.choice(n + 40, size=n, replace=False))
    # Runs of equal labels (as scan-line pieces give) followed by interleaved labels.
    lab = np.r_[np.repeat([2, 0, 2, -1, 1], 60), rng.integers(-1, 4, size=n - 300)]
    num, min_points = 4, 30
    members, bounds, centroids, covs, views, labels, X, Y, Z = plane_arrays(
        pts, np.zeros((0, 3)), idx, lab.astype(np.int64), num, min_points
    )
    kept = [k for k in range(num) if (lab == k).sum() >= min_points]
    assert len(bounds) == len(kept) + 1
    for j, k in enumerate(kept):
        inl = idx[lab == k]
        np.testing.assert_array_equal(members[bounds[j] : bounds[j + 1]], inl)
        np.testing.assert_array_equal(np.c_[X, Y, Z][bounds[j] : bounds[j + 1]], pts[inl])
        # Sums in another order than numpy's: equal to 1e-12 m, 1e-12 m^2.
        np.testing.assert_allclose(centroids[j], pts[inl].mean(axis=0), atol=1e-12)
        np.testing.assert_allclose(covs[j], np.cov(pts[inl].T, bias=True), atol=1e-12)
        np.testing.assert_array_equal(labels[inl], j)
    assert (labels >= 0).sum() == bounds[-1]


def _border_reference(
    x, y, z, idx, col, cols, lab, dist, is_end, normals, offsets, thr, gap, passes
):
    """The border growth of refine_points over all points, Jacobi style (plain Python)."""
    where = {int(i): p for p, i in enumerate(idx)}
    lab, dist = lab.copy(), dist.copy()
    for _ in range(passes):
        new_k, new_d = lab.copy(), dist.copy()
        for p in range(len(x)):
            if lab[p] >= 0 and not is_end[p]:
                continue
            bk, bd = lab[p], dist[p]
            for off in (1, -1, cols, -cols):
                if abs(off) == 1 and not 0 <= col[p] + off < cols:
                    continue
                nb = where.get(int(idx[p]) + off, -1)
                if nb < 0 or lab[nb] < 0 or lab[nb] == bk:
                    continue
                k = lab[nb]
                if (x[p] - x[nb]) ** 2 + (y[p] - y[nb]) ** 2 + (z[p] - z[nb]) ** 2 > gap * gap:
                    continue
                d = abs(
                    x[p] * normals[k, 0] + y[p] * normals[k, 1] + z[p] * normals[k, 2] - offsets[k]
                )
                if d <= thr[k] and d < bd:
                    bk, bd = k, d
            new_k[p], new_d[p] = bk, bd
        lab, dist = new_k, new_d
    return lab


def test_border_passes_match_a_reference_over_all_points():
    from perception.planes.scanline_fit import region_planes
    from perception.planes.scanline_lines import extract_lines, valid_points
    from perception.planes.scanline_refine import refine_points, region_moments
    from perception.planes.scanline_regions import grow, neighbours, seeds

    cloud = nodding_lidar_scan(
        straight_stairs(3, RISE, GOING, WIDTH), pitches_deg=np.arange(15.0, 55.0, 1.0),
        fov_deg=120.0, step_deg=0.5, noise_sigma=0.01, rng=np.random.default_rng(9),
    )  # fmt: skip
    cfg = ScanlineConfig()
    cols = cloud.shape[1]
    idx, row, col, x, y, z = valid_points(np.ascontiguousarray(cloud.points), cols)
    st, en, m, sigma = extract_lines(
        x, y, z, row, cfg.gap_distance, cfg.run_length, cfg.split_factor,
        cfg.min_line_points, cfg.min_line_length, cfg.sigma_floor, cfg.max_split_rounds,
    )  # fmt: skip
    src, dst, down_ptr, nbr, ptr = neighbours(st, en, row, col, x, y, z, cfg.row_gap_distance)
    tri = seeds(m, sigma, src, dst, down_ptr, cfg.seed_factor, cfg.sigma_floor)
    label, num = grow(
        m, sigma, nbr, ptr, tri, cfg.grow_factor, cfg.offset_factor, cfg.min_plane_points,
        cfg.min_plane_lines, cfg.max_grow_iterations,
    )  # fmt: skip
    assert num >= 3
    normals, offsets, _, floored = region_planes(region_moments(m, label, num), cfg.sigma_floor)
    thr = cfg.trim_factor * floored
    where = np.full(len(cloud.points), -1, np.int32)
    where[idx] = np.arange(len(idx))
    args = (x, y, z, idx, col, cols, where, st, en, m, label, num, cfg.trim_factor)
    args += (cfg.sigma_floor,)
    trimmed = refine_points(*args, cfg.gap_distance, 0, m)
    dist = np.full(len(x), np.inf)
    for p in np.flatnonzero(trimmed >= 0):
        k = trimmed[p]
        dist[p] = abs(
            x[p] * normals[k, 0] + y[p] * normals[k, 1] + z[p] * normals[k, 2] - offsets[k]
        )
    is_end = np.zeros(len(x), bool)
    for i in np.flatnonzero(label >= 0):
        is_end[st[i]] = is_end[en[i] - 1] = True
    grown_any = False
    for passes in (1, 2, 3):
        mine = refine_points(*args, cfg.gap_distance, passes, m)
        ref = _border_reference(
            x, y, z, idx, col, cols, trimmed, dist, is_end, normals, offsets, thr,
            cfg.gap_distance, passes,
        )  # fmt: skip
        np.testing.assert_array_equal(mine, ref, err_msg=f"{passes} border passes")
        grown_any |= bool(((mine >= 0) & (trimmed < 0)).any())
    assert grown_any, "the border passes labelled no point: the test checks nothing"


def test_planes_from_arrays_builds_the_constructors_planes():
    """The dict-filling fast path gives the planes Plane(...) gives (every field equal,
    atol 0), and they behave as dataclass instances (replace, distance)."""
    import dataclasses

    from perception.planes import scanline_planes
    from perception.planes.base import Plane

    assert scanline_planes._FAST_PLANES
    rng = np.random.default_rng(13)
    K = 3
    bounds, vb = np.array([0, 4, 9, 12]), np.array([0, 3, 7, 10])
    args = (
        np.arange(12), bounds, rng.normal(size=(K, 3)), rng.normal(size=K),
        rng.normal(size=(K, 3)), rng.random((K, 3)), rng.random(K), rng.normal(size=(10, 3)), vb,
    )  # fmt: skip
    planes = scanline_planes.planes_from_arrays(*args)
    members, _, normals, offsets, centroids, eigvals, rms, polygons, _ = args
    for k, p in enumerate(planes):
        ref = Plane(
            normal=normals[k], offset=float(offsets[k]), inliers=members[bounds[k] : bounds[k + 1]],
            centroid=centroids[k], eigenvalues=eigvals[k], rms=float(rms[k]),
            polygon=polygons[vb[k] : vb[k + 1]],
        )  # fmt: skip
        assert type(p) is Plane
        for f in dataclasses.fields(Plane):
            np.testing.assert_array_equal(getattr(p, f.name), getattr(ref, f.name), err_msg=f.name)
        assert dataclasses.replace(p, rms=1.0).rms == 1.0
        np.testing.assert_allclose(p.distance(centroids[k]), normals[k] @ centroids[k] - offsets[k])
