"""Tests of improved two-point random sampling segmentation (perception/planes/two_point.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from models.errors import ConfigError
from perception.cloud import PointCloud
from perception.planes import get_segmenter
from perception.planes.two_point import (
    TwoPointConfig,
    ransac_direction,
    sample_difference_vectors,
    segment,
)
from perception.synthetic import BoxScene, cast_rays, nodding_lidar_scan, straight_stairs

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
STEPS, RISE, GOING, WIDTH = 6, 0.15, 0.30, 1.0
MIN_POINTS = 200  # a tread or riser with fewer visible points is not "well visible"
MIN_SPREAD = 0.03  # [m] nor one whose narrower in-plane standard deviation is below this


def _surfaces(points: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """True floor, treads and risers of ``straight_stairs()``: (name, mask, normal, offset).

    Normals point towards the sensor (up for treads, -x for risers); ``normal @ p = offset``.
    """
    x, y, z = points.T
    on_stair = np.abs(y) <= WIDTH / 2 + 1e-9
    out = [("floor", np.abs(z) < 1e-9, np.array([0.0, 0.0, 1.0]), 0.0)]
    for i in range(STEPS):
        top = (i + 1) * RISE
        tread = on_stair & (np.abs(z - top) < 1e-9)
        out.append((f"tread{i}", tread, np.array([0.0, 0.0, 1.0]), top))
        riser = on_stair & (np.abs(x - i * GOING) < 1e-9) & (z > i * RISE + 1e-9)
        out.append((f"riser{i}", riser, np.array([-1.0, 0.0, 0.0]), -i * GOING))
    return out


def _well_visible(points: np.ndarray, mask: np.ndarray) -> bool:
    if mask.sum() < MIN_POINTS:
        return False
    eigvals = np.linalg.eigvalsh(np.cov(points[mask].T))
    return bool(np.sqrt(eigvals[1]) >= MIN_SPREAD)


def _best_plane(seg, mask: np.ndarray):
    """The plane holding most of a true surface's points, and the fraction it holds."""
    counts = np.bincount(seg.labels[mask] + 1, minlength=len(seg.planes) + 1)[1:]
    k = int(np.argmax(counts))
    return seg.planes[k], counts[k] / mask.sum()


@pytest.fixture(scope="module")
def clean_scan() -> PointCloud:
    return nodding_lidar_scan(straight_stairs())


@pytest.fixture(scope="module")
def clean_seg(clean_scan):
    return segment(clean_scan)


def test_registered_and_method_name(clean_seg):
    assert get_segmenter("two_point") is segment
    assert clean_seg.method == "two_point"
    assert clean_seg.runtime_s > 0


def test_noise_free_recovers_every_well_visible_tread_and_riser(clean_scan, clean_seg):
    points = np.nan_to_num(clean_scan.points, nan=1e6)
    checked = []
    surfaces = []
    for name, mask, normal, offset in _surfaces(points):
        if name == "floor":
            # The flight stands between the floor's two sides, and the floor in front of
            # it is out of view (nearest floor return 7 mm before the first riser): two
            # separate surfaces, each one plane.
            for side, sign in (("left", 1.0), ("right", -1.0)):
                surfaces.append((f"floor_{side}", mask & (sign * points[:, 1] > 0), normal, offset))
        else:
            surfaces.append((name, mask, normal, offset))
    for name, mask, normal, offset in surfaces:
        if not _well_visible(points, mask):
            continue
        plane, share = _best_plane(clean_seg, mask)
        checked.append(name)
        assert share >= 0.8, f"{name}: only {share:.2f} of its points in one plane"
        # Normal within 1 deg, offset within 5 mm of the truth (normals face the sensor).
        angle = np.degrees(np.arccos(np.clip(plane.normal @ normal, -1.0, 1.0)))
        assert angle <= 1.0, f"{name}: normal {plane.normal} is {angle:.2f} deg off"
        np.testing.assert_allclose(plane.offset, offset, atol=0.005, err_msg=name)
    # Floor, the six treads' visible ones and the risers: at least 5 treads, 5 risers.
    assert sum(n.startswith("tread") for n in checked) >= 5, checked
    assert sum(n.startswith("riser") for n in checked) >= 5, checked


def test_labels_match_planes_in_original_order(clean_scan, clean_seg):
    assert clean_seg.labels.shape == (len(clean_scan),)
    assert np.all(clean_seg.labels[~clean_scan.valid] == -1)
    for k, plane in enumerate(clean_seg.planes):
        assert np.all(clean_seg.labels[plane.inliers] == k)
        assert np.abs(plane.distance(clean_scan.points[plane.inliers])).max() < 0.05


def test_noisy_tread_heights_within_1cm():
    rng = np.random.default_rng(7)
    clean = nodding_lidar_scan(straight_stairs())
    noisy = nodding_lidar_scan(straight_stairs(), noise_sigma=0.01, rng=rng)
    seg = segment(noisy)
    points = np.nan_to_num(clean.points, nan=1e6)  # truth per ray from the noise-free scan
    found = 0
    for name, mask, normal, offset in _surfaces(points):
        if not _well_visible(points, mask) or name == "floor":
            continue
        plane, share = _best_plane(seg, mask)
        if name.startswith("riser"):
            # Risers too (measured with seeds 1, 7, 11, 12, 13: >= 65 % of their points
            # in one plane, normals within 2.2 deg); bounds here: 50 % and 3 deg.
            angle = np.degrees(np.arccos(np.clip(plane.normal @ normal, -1.0, 1.0)))
            assert share >= 0.5 and angle <= 3.0, f"{name}: {share:.2f}, {angle:.2f} deg"
            continue
        assert share >= 0.8, f"{name}: only {share:.2f} of its points in one plane"
        assert abs(plane.normal[2]) > np.cos(np.radians(3.0)), f"{name}: {plane.normal}"
        # Tread height = the plane's height at the true tread's centre, within 1 cm.
        cx, cy = points[mask, 0].mean(), points[mask, 1].mean()
        n = plane.normal
        height = (plane.offset - n[0] * cx - n[1] * cy) / n[2]
        np.testing.assert_allclose(height, offset, atol=0.01, err_msg=name)
        found += 1
    assert found >= 5


def test_same_seed_same_labels(clean_scan):
    a = segment(clean_scan, TwoPointConfig(seed=3))
    b = segment(clean_scan, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.extra["directions"], b.extra["directions"])


def test_difference_vectors_and_main_directions(clean_scan, clean_seg):
    rng = np.random.default_rng(0)
    points = clean_scan.points[clean_scan.valid]
    cfg = TwoPointConfig()
    vectors, first = sample_difference_vectors(points, cfg, rng)
    assert len(vectors) > 0.95 * cfg.num_vectors and first.max() < len(points)
    lengths = np.linalg.norm(vectors, axis=1)
    assert lengths.min() >= cfg.neighbour_min - 1e-9 and lengths.max() <= cfg.neighbour_max
    unit = vectors / lengths[:, None]
    normal, support = ransac_direction(unit, vectors, cfg, rng)
    # Floor and treads hold most of V: the first direction is vertical (within 0.5 deg),
    # and difference vectors of exact tread points are exactly horizontal.
    assert abs(normal[2]) > np.cos(np.radians(0.5)) and support.mean() > 0.5
    dirs = clean_seg.extra["directions"]
    assert abs(dirs[0][2]) > np.cos(np.radians(0.1))  # refined on the segments
    assert any(abs(d[0]) > np.cos(np.radians(0.1)) for d in dirs[1:])  # then the risers


def test_unorganized_merged_viewpoints_keep_original_order():
    """Two scans from different places, concatenated and shuffled, with NaN rows."""
    a = nodding_lidar_scan(straight_stairs(), sensor_position=(-0.7, 0.0, 1.2))
    b = nodding_lidar_scan(straight_stairs(), sensor_position=(-0.4, 0.3, 1.4))
    points = np.concatenate([a.points, b.points])
    origins = np.concatenate([a.origins, b.origins])
    perm = np.random.default_rng(0).permutation(len(points))
    cloud = PointCloud(points=points[perm], origins=origins[perm])
    assert not cloud.organized and np.isnan(cloud.points).any()
    seg = segment(cloud)
    assert np.all(seg.labels[~cloud.valid] == -1)
    pts = np.nan_to_num(cloud.points, nan=1e6)
    # tread5 is the 1.3 m deep landing: the higher sensor sees its far part through scan
    # lines more than 10 cm apart, which no clustering distance of a few cm links.
    for name, mask, normal, offset in _surfaces(pts):
        if name in ("tread5",) or not name.startswith("tread") or not _well_visible(pts, mask):
            continue
        plane, share = _best_plane(seg, mask)
        assert share >= 0.8, name
        np.testing.assert_allclose(plane.normal, normal, atol=0.02, err_msg=name)
        np.testing.assert_allclose(plane.offset, offset, atol=0.005, err_msg=name)


def test_config_validation():
    with pytest.raises(ConfigError, match="neighbour_min"):
        TwoPointConfig(neighbour_min=0.08)
    with pytest.raises(ConfigError, match="min_cluster_size"):
        TwoPointConfig(min_cluster_size=1)
    with pytest.raises(ConfigError, match="merge_angle_deg"):
        TwoPointConfig(merge_angle_deg=0.0)
    with pytest.raises(ConfigError, match="slice_thickness"):
        dataclasses.replace(TwoPointConfig(), slice_thickness=-0.01)


def test_tiny_cloud_gives_no_planes():
    seg = segment(PointCloud(points=np.full((5, 3), np.nan)))
    assert seg.planes == [] and np.all(seg.labels == -1)


def _hoover_correct(labels: np.ndarray, truth: np.ndarray, threshold: float = 0.8) -> list[int]:
    """Ground-truth planes detected with >= 80 % mutual overlap (Hoover et al. 1996)."""
    hits = []
    for g in np.unique(truth[truth >= 10]):
        mask = truth == g
        inside = labels[mask]
        inside = inside[inside >= 0]
        if len(inside) == 0:
            continue
        k = int(np.bincount(inside).argmax())
        overlap = int(np.sum(inside == k))
        if overlap >= threshold * mask.sum() and overlap >= threshold * np.sum(labels == k):
            hits.append(int(g))
    return hits


@pytest.mark.parametrize(
    "name, floor",
    [
        # Measured with the defaults: 9 of 12 labelled planes (5 before the reassignment
        # and the local-orientation veto).
        ("test_100", 8),
        # Measured: 19 of 38 (12 before); 250k points, ~1.5 s here.
        pytest.param("test_500", 17, marks=pytest.mark.slow),
    ],
)
def test_ppe_labelled_cloud_hoover(name, floor):
    """Planes found with >= 80 % mutual overlap; the scenes are clutters of small planes
    in many orientations, which a few global main directions serve poorly."""
    path = DATA / "ppe" / f"{name}.pcd"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    from pypcd4 import PointCloud as PCD

    arr = PCD.from_path(path).numpy(("x", "y", "z", "intensity"))
    truth = arr[:, 3].astype(int)
    seg = segment(PointCloud(points=arr[:, :3]))
    hits = _hoover_correct(seg.labels, truth)
    assert len(hits) >= floor, hits


def test_single_exact_plane_is_one_plane():
    """All points in one histogram bin: the slice must be centred on them, not end there."""
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0, 2, (5000, 2)), np.full(5000, 0.5)])
    seg = segment(PointCloud(points=points))
    assert len(seg.planes) == 1 and len(seg.planes[0].inliers) == 5000
    np.testing.assert_allclose(seg.planes[0].normal, [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(seg.planes[0].offset, 0.5, atol=1e-9)  # [m]


def test_real_anymal_staircase_treads_are_a_riser_apart():
    """ANYmal's scan of a staircase (riser ~0.17 m per the data README): tread heights."""
    path = DATA / "plane_seg" / "anymal_stair_climb_06.pcd"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    from pypcd4 import PointCloud as PCD

    points = PCD.from_path(path).numpy(("x", "y", "z"))
    seg = segment(PointCloud(points=points))
    big_flat = sorted(
        (p for p in seg.planes if abs(p.normal[2]) > np.cos(np.radians(5))),
        key=lambda p: -len(p.inliers),
    )
    levels: list[float] = []  # the largest plane per 4 cm height band
    for plane in big_flat:
        if len(plane.inliers) >= 2000 and all(abs(plane.centroid[2] - z) > 0.04 for z in levels):
            levels.append(float(plane.centroid[2]))
    heights = np.sort(levels)
    # Measured with the defaults: 0.594, 1.101, 1.265 m (3 and 1 rises of 0.17 m above the
    # floor: 0.169 m and 0.164 m each). The treads at 0.76 and 0.94 m come out in pieces:
    # this cloud is an elevation map on a 2 cm grid (18323 distinct of 107772 points,
    # no vertical risers, treads tilted differently by ~1 deg), which one slicing
    # direction per orientation serves poorly. Bound: >= 3 levels, each a whole number
    # of 0.17 m rises above the lowest, within 2 cm.
    assert len(heights) >= 3, heights
    rises = (heights - heights[0]) / 0.17
    np.testing.assert_allclose(rises, np.round(rises), atol=0.02 / 0.17, err_msg=str(heights))
    assert np.ptp(heights) > 3 * 0.17 - 0.02


def _winder_scan(num_steps=6, rise=0.15, going=0.30, width=1.0, turn_deg=18.0):
    """Ideal nodding-lidar scan of winders: step i is a box turned by i * turn about a
    vertical axis at the walking-line radius (boxes overlap at their ends; the solid is
    their union). Returns the cloud and, per step, (riser normal, point on riser)."""
    theta = np.radians(turn_deg)
    pivot = np.array([going / 2, going / (2 * np.sin(theta / 2)), 0.0])
    # The rays of nodding_lidar_scan's defaults: pitch 10-60 deg by 0.5, 728 beams.
    pitch, yaw = np.meshgrid(
        np.radians(np.arange(10.0, 60.0, 0.5)),
        np.radians(np.linspace(120, -120, 728)),
        indexing="ij",
    )
    dirs = np.stack(
        [np.cos(yaw) * np.cos(pitch), np.sin(yaw), -np.cos(yaw) * np.sin(pitch)], axis=-1
    ).reshape(-1, 3)
    origins = np.broadcast_to(np.array([-0.7, 0.0, 1.2]), dirs.shape).copy()
    ranges = cast_rays(BoxScene(np.array([[-5.0, -5.0, -0.1, 8.0, 8.0, 0.0]])), origins, dirs, 5.6)
    risers = []
    for i in range(num_steps):
        c, s = np.cos(i * theta), np.sin(i * theta)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        depth = going + (1.0 if i == num_steps - 1 else 0.0)
        box = np.array([[0.0, -width / 2, 0.0, depth, width / 2, (i + 1) * rise]])
        local = cast_rays(BoxScene(box), (origins - pivot) @ rot + pivot, dirs @ rot, 5.6)
        ranges = np.fmin(ranges, local)
        risers.append((rot @ np.array([-1.0, 0.0, 0.0]), pivot - rot @ pivot))
    return PointCloud(points=origins + dirs * ranges[:, None], origins=origins), risers


def test_winder_treads_and_risers():
    """Risers turning 18 deg per step: each needs its own main direction."""
    cloud, risers = _winder_scan()
    seg = segment(cloud)
    points = np.nan_to_num(cloud.points, nan=1e6)
    for i in range(6):  # every tread level, within 5 mm, normal within 1 deg
        z = (i + 1) * RISE
        levels = [p for p in seg.planes if abs(p.normal[2]) > np.cos(np.radians(1.0))]
        assert min(abs(p.centroid[2] - z) for p in levels) < 0.005, (i, z)
    found = 0
    for i, (normal, on_riser) in enumerate(risers):
        mask = (np.abs((points - on_riser) @ normal) < 1e-6) & (points[:, 2] > i * RISE + 0.01)
        mask &= points[:, 2] < (i + 1) * RISE - 0.01
        if mask.sum() < 400:
            continue
        plane, share = _best_plane(seg, mask)
        angle = np.degrees(np.arccos(np.clip(abs(plane.normal @ normal), -1.0, 1.0)))
        found += share >= 0.5 and angle <= 1.0
    # Measured: of the 5 risers with >= 400 points, 0 and 1 whole, 2 (61 %) and 4 (80 %)
    # in one plane, 3 in two coplanar pieces (40 % + 36 %). An earlier version, removing
    # every supporter from V after each round, found riser 0 only.
    assert found >= 4


@pytest.mark.parametrize(
    "seed", [7, pytest.param(1, marks=pytest.mark.slow), pytest.param(11, marks=pytest.mark.slow)]
)
def test_noisy_risers_get_back_the_strips_tread_slices_took(seed):
    """A tread's slice holds the top and bottom 2 cm of the adjacent risers; the final
    reassignment gives them back by plane distance (1 cm range noise)."""
    clean = nodding_lidar_scan(straight_stairs())
    noisy = nodding_lidar_scan(straight_stairs(), noise_sigma=0.01, rng=np.random.default_rng(seed))
    seg = segment(noisy)
    points = np.nan_to_num(clean.points, nan=1e6)
    shares = {}
    for name, mask, normal, _ in _surfaces(points):
        if name == "floor" or not _well_visible(points, mask):
            continue
        plane, share = _best_plane(seg, mask)
        expected = normal if name.startswith("tread") else -normal  # risers: no origins
        # Within 4 deg (treads 0.4 deg, risers 1.7 deg measured on seeds 1, 3, 5, 7, 11,
        # but 3.7 deg for the farthest, sparsest riser of seeds 1 and 3: its core, the
        # border refit's, is fitted 10.7 cm tall with 1 cm noise; 0.1 / 0.4 deg without).
        assert abs(plane.normal @ expected) > np.cos(np.radians(4.0)), (name, plane.normal)
        shares[name] = share
    # Measured (seeds 1, 7, 11): risers 0.73-0.96 of their points in one plane, treads
    # 0.94-1.00; the slices alone gave the risers about 0.6. Bounds: 0.65 and 0.9.
    risers = [v for k, v in shares.items() if k.startswith("riser")]
    treads = [v for k, v in shares.items() if k.startswith("tread")]
    assert len(risers) >= 5 and min(risers) >= 0.65, shares
    assert len(treads) >= 5 and min(treads) >= 0.9, shares


def test_new_config_fields_are_validated():
    with pytest.raises(ConfigError, match="local_planarity"):
        TwoPointConfig(local_planarity=0.0)
    with pytest.raises(ConfigError, match="segment_max_points"):
        TwoPointConfig(segment_max_points=0)
    with pytest.raises(ConfigError, match="merge_cell"):
        TwoPointConfig(merge_cell=-0.1)
    with pytest.raises(ConfigError, match="local_normal_deg"):
        TwoPointConfig(local_normal_deg=90.0)


def test_small_cloud_is_segmented_whole_and_large_one_on_a_subset():
    """Clouds above ``segment_max_points`` are segmented on a random subset; every point
    is still labelled (the reassignment), so a single exact plane is one plane either way."""
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(0, 3, (30000, 2)), np.full(30000, 0.2)])
    for limit in (15000, 40000):
        seg = segment(PointCloud(points=points), TwoPointConfig(segment_max_points=limit))
        assert len(seg.planes) == 1, limit
        assert len(seg.planes[0].inliers) == 30000, limit
        np.testing.assert_allclose(seg.planes[0].offset, 0.2, atol=1e-9)  # [m]


# Compiled kernels (perception/planes/two_point_*_kernels.py) against numpy / scipy references.


def test_grid_components_equal_scipy_connected_components():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from perception.planes.two_point_slicing import _grid_keys, grid_components

    rng = np.random.default_rng(3)
    coords = rng.uniform(-1.0, 1.0, size=(1200, 2)) * np.array([1.0, 0.3])
    group = rng.integers(0, 3, size=len(coords))
    cell = 0.03
    comp = grid_components(coords, group, cell)
    # Reference: the cells' 8-connected graph labelled by scipy (numbered as scipy does).
    keys, row = _grid_keys(coords, group, cell)
    cells, inverse = np.unique(keys, return_inverse=True)
    src, dst = [np.arange(len(cells))], [np.arange(len(cells))]
    for step in (1, row - 1, row, row + 1):
        pos = np.minimum(np.searchsorted(cells, cells + step), len(cells) - 1)
        hit = cells[pos] == cells + step
        src.append(np.flatnonzero(hit))
        dst.append(pos[hit])
    src, dst = np.concatenate(src), np.concatenate(dst)
    graph = coo_matrix((np.ones(len(src)), (src, dst)), shape=(len(cells),) * 2)
    num, ref = connected_components(graph.tocsr(), directed=False)
    assert num > 10, "the fixture should have many components"
    np.testing.assert_array_equal(comp, ref[inverse])


def test_radix_argsort_is_a_stable_argsort():
    from perception.planes.two_point_sort_kernels import radix_argsort

    rng = np.random.default_rng(4)
    for high in (1, 50, 2**20, 2**40):
        keys = rng.integers(0, high, size=3000).astype(np.int64)
        np.testing.assert_array_equal(radix_argsort(keys), np.argsort(keys, kind="stable"))
    assert len(radix_argsort(np.zeros(0, np.int64))) == 0


def test_group_planes_match_lapack():
    from perception.planes.two_point_fit_kernels import group_planes

    rng = np.random.default_rng(5)
    num = 40
    group = rng.integers(0, num, size=6000)
    # Noisy planes of random orientation (sigma 1 cm over ~1 m), one per group.
    normals = rng.normal(size=(num, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    pts = rng.uniform(-0.5, 0.5, size=(len(group), 3))
    pts -= np.einsum("ij,ij->i", pts, normals[group])[:, None] * normals[group]
    pts += 0.01 * rng.normal(size=(len(group), 1)) * normals[group]
    mask = rng.random(len(group)) < 0.8
    counts, mean, fitted, eigvals = group_planes(pts, group, mask, num)
    for g in range(num):
        sel = pts[mask & (group == g)]
        np.testing.assert_allclose(counts[g], len(sel), err_msg="counts exact")
        np.testing.assert_allclose(mean[g], sel.mean(axis=0), atol=1e-12, err_msg="mean [m]")
        cov = np.cov(sel.T, bias=True)
        w, v = np.linalg.eigh(cov)
        # Eigenvalues to 1e-12 m^2, normal to 1e-8 (sign arbitrary).
        np.testing.assert_allclose(eigvals[g], np.maximum(w, 0), atol=1e-12)
        np.testing.assert_allclose(abs(fitted[g] @ v[:, 0]), 1.0, atol=1e-8)


def test_local_orientation_matches_a_numpy_block_reference(clean_scan):
    from perception.planes.two_point_local import local_orientation, voxel_keys

    rng = np.random.default_rng(6)
    pts = clean_scan.points[clean_scan.valid]
    pts = pts + 0.005 * rng.normal(size=pts.shape)  # 5 mm noise
    pts = pts - pts.mean(axis=0)
    config = TwoPointConfig()
    normals, planar = local_orientation(pts, config)
    # Reference: covariance of each point's block of 27 voxels, LAPACK eigenvalues.
    keys, offsets = voxel_keys(pts, config.local_cell)
    check = rng.choice(len(pts), 300, replace=False)
    agree = 0
    for i in check:
        block = pts[np.isin(keys, keys[i] + offsets)]
        w, v = np.linalg.eigh(np.cov(block.T, bias=True))
        ref = w[0] <= config.local_planarity * w[1] and w[1] >= 0.05 * w[2]
        ref = ref and len(block) >= config.min_support
        agree += ref == planar[i]
        if ref and planar[i]:
            np.testing.assert_allclose(abs(normals[i] @ v[:, 0]), 1.0, atol=1e-6)
    assert agree == len(check), f"planar flags agree on {agree}/{len(check)} points"


def test_bench_entry_point_times_saved_clouds(tmp_path, clean_scan, capsys):
    from perception.planes.scanline_bench import save_clouds
    from perception.planes.two_point_bench import main

    path = tmp_path / "clouds.npz"
    save_clouds(path, [clean_scan])
    assert main(["--clouds", str(path), "--calls", "2"]) == 0
    out = capsys.readouterr().out
    assert "cloud0:" in out and "CPU median" in out and "all 2 calls" in out


def test_band_neighbour_grid_equals_kdtree_query():
    from scipy.spatial import cKDTree

    from perception.planes.two_point_sampling import nearest_within

    rng = np.random.default_rng(7)
    # Points on three planes plus clutter, queries partly outside the centres' box.
    centres = rng.uniform(-0.5, 0.5, size=(4000, 3)) * np.array([1.0, 1.0, 0.05])
    centres = np.concatenate([centres, rng.uniform(-0.6, 0.6, size=(500, 3))])
    query = np.concatenate([centres[rng.integers(0, len(centres), 2000)], rng.normal(size=(50, 3))])
    for k, radius in ((16, 0.07), (2, 0.07), (5, 0.2)):
        dist, index = nearest_within(query, centres, k, radius)
        ref_dist, ref_index = cKDTree(centres).query(query, k=k, distance_upper_bound=radius)
        # Same neighbours in the same order (exact), distances to 1e-15 m, inf where none.
        np.testing.assert_array_equal(index, ref_index, err_msg=f"{k=} {radius=}")
        np.testing.assert_array_equal(np.isinf(dist), np.isinf(ref_dist))
        fin = np.isfinite(ref_dist)
        np.testing.assert_allclose(dist[fin], ref_dist[fin], rtol=0, atol=1e-15)


def test_voxel_centroids_and_centring_match_numpy():
    from perception.planes.two_point_neighbour_kernels import finite_centred
    from perception.planes.two_point_sampling import voxel_centroids

    rng = np.random.default_rng(8)
    pts = rng.normal(size=(5000, 3)) * 0.4
    # Reference: np.unique voxel keys and weighted bincounts (the numpy formulation).
    keys = np.floor(pts / 0.03).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    _, inverse = np.unique((keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2],
                           return_inverse=True)  # fmt: skip
    sums = np.stack([np.bincount(inverse, weights=pts[:, a]) for a in range(3)], axis=1)
    np.testing.assert_array_equal(voxel_centroids(pts, 0.03), sums / np.bincount(inverse)[:, None])
    cloud = np.where(rng.random((len(pts), 1)) < 0.1, np.nan, pts + 5.0)
    cloud[3, 1] = np.inf
    valid, centred = finite_centred(cloud)
    ref_valid = np.flatnonzero(np.isfinite(cloud).all(axis=1))
    np.testing.assert_array_equal(valid, ref_valid)
    kept = cloud[ref_valid]
    np.testing.assert_array_equal(centred, kept - kept.mean(axis=0), err_msg="same bits")


def test_ransac_on_active_rows_equals_ransac_on_their_copy(clean_scan):
    config = TwoPointConfig()
    pts = clean_scan.points[clean_scan.valid]
    vectors, _ = sample_difference_vectors(pts - pts.mean(axis=0), config, np.random.default_rng(9))
    unit = vectors / np.linalg.norm(vectors, axis=1)[:, None]
    rows = np.flatnonzero(np.random.default_rng(10).random(len(unit)) < 0.6)
    n_rows, sup_rows = ransac_direction(unit, vectors, config, np.random.default_rng(11), rows=rows)
    n_copy, sup_copy = ransac_direction(
        unit[rows], vectors[rows], config, np.random.default_rng(11)
    )
    np.testing.assert_array_equal(n_rows, n_copy, err_msg="same draws, same normal")
    np.testing.assert_array_equal(sup_rows, sup_copy)


def test_dense_groups_equal_numpy_neighbour_counts():
    from perception.planes.two_point_local import voxel_keys
    from perception.planes.two_point_sort_kernels import radix_argsort
    from perception.planes.two_point_voxel_kernels import dense_groups, voxel_neighbours

    rng = np.random.default_rng(12)
    pts = rng.uniform(-0.5, 0.5, size=(3000, 3))
    num = 4
    chosen = rng.integers(-1, num, size=len(pts))
    keys, offsets = voxel_keys(pts, 0.06)
    voxel, order, starts, around = voxel_neighbours(keys, offsets, radix_argsort(keys))
    members, bounds = dense_groups(voxel, order, starts, around, chosen, num, 3)
    for p in range(num):
        mine = np.flatnonzero(chosen == p)
        # Reference: points of plane p in each point's block of 27 voxels (itself included).
        count = np.array([np.isin(keys[mine], keys[i] + offsets).sum() for i in mine])
        np.testing.assert_array_equal(members[bounds[p] : bounds[p + 1]], mine[count >= 3])


# Border refit (perception/planes/two_point_border.py).


def _rounded_step(rng: np.random.Generator):
    """A tread, the riser above it and the next tread, 1 cm grid, 1 mm noise; the riser's
    bottom 2 cm bulge towards the viewer (up to 4 mm at the crease) and its top 2 cm recede
    (up to 3 mm at the nosing), as block-median stereo depth rounds a step. Returns
    (points (N, 3) [m], groups [tread0, riser, tread1])."""
    y = np.arange(-0.5, 0.5, 0.01)
    u = np.arange(0.005, 0.3, 0.01)
    h = np.arange(0.005, 0.12, 0.01)
    tread0 = np.stack(np.meshgrid(-u, y, [0.0], indexing="ij"), -1).reshape(-1, 3)
    tread1 = np.stack(np.meshgrid(u, y, [0.12], indexing="ij"), -1).reshape(-1, 3)
    riser = np.stack(np.meshgrid([0.0], y, h, indexing="ij"), -1).reshape(-1, 3)
    z = riser[:, 2]
    riser[:, 0] -= 0.004 * np.clip(1 - z / 0.02, 0, 1)  # bulge at the foot [m]
    riser[:, 0] += 0.003 * np.clip(1 - (0.12 - z) / 0.02, 0, 1)  # rounded nosing [m]
    points = np.concatenate([tread0, riser, tread1])
    points += 0.001 * rng.normal(size=points.shape)
    sizes = np.cumsum([0, len(tread0), len(riser), len(tread1)])
    groups = [np.arange(sizes[k], sizes[k + 1]) for k in range(3)]
    return points - points.mean(axis=0), groups


def _tls(points: np.ndarray, groups: list) -> tuple[np.ndarray, np.ndarray]:
    normals = np.array([np.linalg.eigh(np.cov(points[g].T))[1][:, 0] for g in groups])
    offsets = np.array([n @ points[g].mean(axis=0) for n, g in zip(normals, groups, strict=True)])
    return normals, offsets


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(a @ b))))))


def test_border_points_are_those_near_a_plane_at_an_angle():
    from perception.planes.two_point_border import border_points
    from perception.planes.two_point_refine import point_voxels

    points, groups = _rounded_step(np.random.default_rng(20))
    config = TwoPointConfig()
    normals, offsets = _tls(points, groups)
    label = np.full(len(points), -1, dtype=np.int64)
    for k, g in enumerate(groups):
        label[g] = k
    _, order, starts, around = point_voxels(points, config)
    band = np.full(3, 0.02)  # [m]
    cos_apart = np.cos(np.radians(11.0))
    border = border_points(
        points, order, starts, around, label, 3, normals, offsets, cos_apart, band
    )
    # Reference: distance to another plane at > 11 deg below 2 cm (every point here has
    # the other planes in its block of 6 cm voxels, or is farther than 6 cm from them).
    dist = np.abs(points @ normals.T - offsets)
    apart = np.abs(normals @ normals.T) < cos_apart
    ref = ((dist < 0.02) & apart[label]).any(axis=1)
    np.testing.assert_array_equal(border, ref)
    assert 0.2 < border[groups[1]].mean() < 0.5, "riser: top and bottom 2 of 12 cm"
    # Parallel planes never count: the two treads are 12 cm apart anyway, and with the
    # riser turned parallel to them nothing is border.
    flat = normals.copy()
    flat[1] = normals[0]
    none = border_points(points, order, starts, around, label, 3, flat, offsets, cos_apart, band)
    assert not none[groups[0]].any() and not none[groups[2]].any()


def test_core_fit_untilts_a_rounded_riser():
    from perception.planes.two_point_border import core_planes

    points, groups = _rounded_step(np.random.default_rng(21))
    normals, offsets = _tls(points, groups)
    fitted, _, refit = core_planes(points, groups, normals, offsets, TwoPointConfig())
    assert refit.all()
    riser_true = np.array([1.0, 0.0, 0.0])
    tls, core = _angle_deg(normals[1], riser_true), _angle_deg(fitted[1], riser_true)
    # Measured: the fit over all riser points tilts by ~1.5 deg, its core by < 0.1 deg.
    assert tls > 1.0, tls
    assert core < 0.3, core
    for k in (0, 2):  # the treads stay level (to 0.1 deg)
        assert _angle_deg(fitted[k], np.array([0.0, 0.0, 1.0])) < 0.1


def test_border_refit_keeps_labels_and_inliers(clean_scan):
    rng = np.random.default_rng(22)
    noisy = nodding_lidar_scan(straight_stairs(), noise_sigma=0.01, rng=rng)
    ref = segment(noisy, TwoPointConfig(border_band=0.0))
    seg = segment(noisy)
    np.testing.assert_array_equal(seg.labels, ref.labels)
    assert len(seg.planes) == len(ref.planes)
    moved = 0
    for p, q in zip(seg.planes, ref.planes, strict=True):
        np.testing.assert_array_equal(p.inliers, q.inliers)
        np.testing.assert_allclose(p.centroid, q.centroid, atol=1e-12)  # [m]
        # Normals keep their orientation; the plane stays within 1 cm at the centroid.
        assert p.normal @ q.normal > np.cos(np.radians(11.0))
        assert abs(p.distance(p.centroid[None])[0]) < 0.01
        np.testing.assert_allclose(np.linalg.norm(p.normal), 1.0, atol=1e-12)
        rms = np.sqrt(np.mean(p.distance(noisy.points[p.inliers]) ** 2))
        np.testing.assert_allclose(p.rms, rms, rtol=1e-6, err_msg="rms about the reported plane")
        moved += not np.array_equal(p.normal, q.normal)
    assert moved > 0, "some planes border others"


def test_border_config_is_validated():
    with pytest.raises(ConfigError, match="border_band"):
        TwoPointConfig(border_band=-0.01)
    with pytest.raises(ConfigError, match="border_min_core"):
        TwoPointConfig(border_min_core=1.5)


def test_trimmed_planes_never_readmit_points_outside_allowed():
    from perception.planes.two_point_fit_kernels import trimmed_planes

    rng = np.random.default_rng(23)
    pts = np.column_stack([rng.uniform(-1, 1, (2000, 2)), 0.002 * rng.normal(size=2000)])
    allowed = np.abs(pts[:, 0]) < 0.5
    mask = allowed.copy()
    group = np.zeros(len(pts), dtype=np.int64)
    counts, mean, _, _, sigma = trimmed_planes(
        pts, group, allowed, mask, 1, 2, 3.0, 0.001, 1.4826, 0.04, 64
    )
    assert not mask[~allowed].any()
    np.testing.assert_allclose(counts[0], mask.sum())
    np.testing.assert_allclose(sigma[0], 0.002, rtol=0.2)  # robust sigma of 2 mm noise
