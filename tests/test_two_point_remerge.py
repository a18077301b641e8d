"""The second merge of ``two_point`` (:func:`perception.planes.two_point_refine.remerge`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from perception.planes.two_point import segment
from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_refine import point_voxels, remerge
from perception.synthetic import nodding_lidar_scan, straight_stairs


def _patch(rng, x0, x1, y0, y1, z, n=400):
    """Horizontal patch of ``n`` points at height ``z`` [m], 1 mm noise."""
    return np.column_stack(
        [rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), z + rng.normal(0, 0.001, n)]
    )


def _wall(rng, x, y0, y1, z0, z1, n=400):
    """Vertical patch ``x = const``, 1 mm noise."""
    return np.column_stack(
        [x + rng.normal(0, 0.001, n), rng.uniform(y0, y1, n), rng.uniform(z0, z1, n)]
    )


def _groups(*sizes):
    bounds = np.cumsum([0, *sizes])
    return [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def test_remerge_joins_adjacent_parallel_pieces_only():
    rng = np.random.default_rng(0)
    tread = _patch(rng, 0.0, 0.5, 0.0, 0.3, 0.0)
    end = _patch(rng, 0.5, 0.6, 0.0, 0.3, 0.01)  # 1 cm above, touching: same plane (<= 3 cm)
    high = _patch(rng, 0.6, 0.7, 0.0, 0.3, 0.05)  # touching, 5 cm above: another plane
    far = _patch(rng, 2.0, 2.5, 0.0, 0.3, 0.0)  # coplanar, not adjacent
    wall = _wall(rng, 0.0, 0.0, 0.3, 0.0, 0.2)  # meets the tread at 90 deg
    points = np.vstack([tread, end, high, far, wall])
    config = TwoPointConfig()
    groups = _groups(400, 400, 400, 400, 400)
    out = remerge(points, groups, config, point_voxels(points, config))
    sizes = sorted(len(g) for g in out)
    assert sizes == [400, 400, 400, 800], sizes
    merged = next(g for g in out if len(g) == 800)
    np.testing.assert_array_equal(merged, np.arange(800))  # tread + its end piece, sorted
    # Every point kept exactly once.
    np.testing.assert_array_equal(np.sort(np.concatenate(out)), np.arange(len(points)))


def test_remerge_single_and_empty_groups():
    rng = np.random.default_rng(1)
    points = _patch(rng, 0, 1, 0, 1, 0.0)
    config = TwoPointConfig()
    voxels = point_voxels(points, config)
    out = remerge(points, [np.arange(400), np.array([], dtype=np.int64)], config, voxels)
    assert len(out) == 1
    np.testing.assert_array_equal(out[0], np.arange(400))


def test_remerge_keeps_noise_free_stairs_exact():
    # Noise-free synthetic stairs: the second merge only joins pieces of one face (19 -> 17
    # planes here), so every plane still fits its points to numerical precision.
    cloud = nodding_lidar_scan(straight_stairs())
    with_remerge = segment(cloud, TwoPointConfig())
    without = segment(cloud, dataclasses.replace(TwoPointConfig(), remerge=False))
    assert len(with_remerge.planes) < len(without.planes)
    for p in with_remerge.planes:
        assert p.rms <= 1e-9, p.rms  # [m]


def test_remerge_leaves_crumbs_alone():
    """A group smaller than ``min_cluster_size`` (here one point 2 cm above a tread, whose
    fit would be the default (0, 0, 1)) joins no plane; it is returned as it is."""
    rng = np.random.default_rng(2)
    tread = _patch(rng, 0.0, 0.5, 0.0, 0.3, 0.0)
    crumb = np.array([[0.25, 0.15, 0.02]])
    points = np.vstack([tread, crumb])
    config = TwoPointConfig()
    out = remerge(points, _groups(len(tread), 1), config, point_voxels(points, config))
    assert sorted(len(g) for g in out) == [1, len(tread)]
