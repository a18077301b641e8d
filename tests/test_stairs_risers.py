"""Riser robustness of the stair model (issue #5): height extents by quantile, and the
riser choice by the crease of the tread pair (:mod:`perception.stairs_risers`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_stairs import TOL, front_edge, sample_polygon, sample_riser

from models.errors import ConfigError
from models.staircase import StairSpec, ground_truth
from perception.pipeline import robust_outline
from perception.planes.base import make_plane
from perception.stairs import StairConfig, reconstruct
from perception.stairs_risers import robust_riser_heights

QUANTILE = 0.02  # PerceptionConfig.outline_quantile's default


def _straight():
    return ground_truth(StairSpec(num_steps=6, turn_per_step_deg=0.0))


def _planes(groups):
    pts = np.concatenate(groups)
    planes, off = [], 0
    for g in groups:
        planes.append(make_plane(pts, np.arange(off, off + len(g))))
        off += len(g)
    return planes, pts


def _groups(truth, *, spacing=0.02, riser_spacing=0.01, skip_riser=None):
    """Floor, then per surface its tread and (but for ``skip_riser``) its front riser."""
    floor_xy = np.array([[-1.5, -1.5], [0.0, -1.5], [0.0, 1.5], [-1.5, 1.5]])
    groups = [sample_polygon(floor_xy, 0.0, 2 * spacing)]
    surfaces = truth.surfaces
    for k, t in enumerate(surfaces):
        prev = surfaces[k - 1].height if k > 0 else 0.0
        groups.append(sample_polygon(t.polygon[:, :2], t.height, spacing))
        if k != skip_riser:
            a, b = front_edge(t)
            groups.append(sample_riser(a, b, prev, t.height, riser_spacing))
    return groups


def test_stray_points_keep_their_riser():
    """A riser 0.36 -> 0.48 m with 14 of its 1197 points in a column at one end reaching
    11 cm below the level under it (the step side of the seed-0 lidar frame): its polygon
    is cut to [0.36, 0.48] m (5 mm), the riser is attached again (both edges of tread 3
    from risers: confidence 0.9) and the model stays exact (1 mm)."""
    truth = _straight()
    k = 3
    groups = _groups(truth)
    t, below = truth.treads[k], truth.treads[k - 1]
    a, b = front_edge(t)
    riser_index = 1 + 2 * k + 1  # floor, then tread and riser per surface
    stray = np.column_stack(
        [np.repeat(a[None], 14, 0), np.linspace(below.height - 0.11, below.height, 14)]
    )
    groups[riser_index] = np.concatenate([groups[riser_index], stray])
    planes, pts = _planes(groups)
    riser = planes[riser_index]
    assert len(riser.inliers) == 1197
    np.testing.assert_allclose(riser.polygon[:, 2].min(), below.height - 0.11, atol=1e-9)

    fixed = robust_riser_heights(riser, pts, QUANTILE)
    # 5 mm: the slab is that of a uniform spread with the 2 % quantiles of 13 point rows
    np.testing.assert_allclose(fixed.polygon[:, 2].min(), below.height, atol=5e-3)
    np.testing.assert_allclose(fixed.polygon[:, 2].max(), t.height, atol=5e-3)

    old = reconstruct(planes)
    new = reconstruct([robust_outline(p, pts, QUANTILE) for p in planes])
    tread = {round(s.height, 2): s for s in new.treads}[round(t.height, 2)]
    np.testing.assert_allclose(tread.confidence, 0.9, atol=1e-12)
    old_tread = {round(s.height, 2): s for s in old.treads}[round(t.height, 2)]
    assert old_tread.confidence < 0.9  # the riser was thrown out
    for e, s in zip(new.surfaces, truth.surfaces, strict=True):
        np.testing.assert_allclose(e.depth, s.depth, atol=TOL, err_msg=f"surface {s.index}")
        np.testing.assert_allclose(e.yaw, s.yaw, atol=TOL, err_msg=f"surface {s.index}")


def test_clean_riser_is_returned_unchanged():
    """A riser whose polygon lies within its quantile slab is the same object (no copy),
    as are horizontal planes' and planes with fewer than 100 points."""
    truth = _straight()
    planes, pts = _planes(_groups(truth))
    for p in planes:
        assert robust_riser_heights(p, pts, QUANTILE) is p


def _two_riser_pieces(truth, k: int):
    """Tread ``k``'s front riser seen as two pieces: a narrow one (40 % of the width)
    along the crease, a wider one (60 %) turned 8 deg about its centre."""
    groups = _groups(truth, skip_riser=k)
    t, below = truth.treads[k], truth.treads[k - 1]
    a, b = front_edge(t)
    aligned = sample_riser(a, a + 0.4 * (b - a), below.height, t.height, 0.01)
    c0, c1 = a + 0.4 * (b - a), b
    mid, half = 0.5 * (c0 + c1), 0.5 * (c1 - c0)
    ang = math.radians(8.0)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    turned = sample_riser(mid - rot @ half, mid + rot @ half, below.height, t.height, 0.01)
    return groups + [aligned, turned]


def test_riser_nearest_the_crease_wins():
    """Of two riser pieces passing every test, the one along the crease (40 % wide) is
    taken over the wider one turned by 8 deg: the tread's yaw is exact (1 mrad); with
    ``riser_crease_deg=None`` (the widest wins) it is off by more than 2 deg."""
    truth = _straight()
    k = 3
    planes, _ = _planes(_two_riser_pieces(truth, k))
    h = truth.treads[k].height
    crease = {round(s.height, 2): s for s in reconstruct(planes).treads}[round(h, 2)]
    widest = {
        round(s.height, 2): s
        for s in reconstruct(planes, StairConfig(riser_crease_deg=None)).treads
    }[round(h, 2)]
    np.testing.assert_allclose(crease.yaw, truth.treads[k].yaw, atol=TOL)
    assert abs(widest.yaw - truth.treads[k].yaw) > math.radians(2.0)


@pytest.mark.parametrize("value", [0.0, -1.0, 90.0, "3"])
def test_riser_crease_deg_validated(value):
    with pytest.raises(ConfigError, match="riser_crease_deg"):
        StairConfig(riser_crease_deg=value)


def test_quantiles_match_numpy():
    """The partial-sort quantiles equal ``numpy.quantile``'s (linear method) to 1e-12 m."""
    from perception.stairs_risers import _quantiles

    rng = np.random.default_rng(0)
    for n in (100, 101, 1037, 5000):
        z = rng.normal(0.5, 0.05, size=n)
        np.testing.assert_allclose(
            _quantiles(z, QUANTILE), np.quantile(z, [QUANTILE, 1 - QUANTILE]), atol=1e-12
        )


def test_clip_cuts_a_convex_polygon_exactly():
    """A unit square in the xz plane cut to 0.25 <= z <= 0.5 is the rectangle with those
    heights (1e-12 m), its vertices in the square's order."""
    from perception.stairs_risers import _clip

    up = np.array([0.0, 0.0, 1.0])
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], float)
    cut = _clip(_clip(square, up, 0.25), -up, -0.5)
    want = [[1, 0, 0.25], [1, 0, 0.5], [0, 0, 0.5], [0, 0, 0.25]]
    np.testing.assert_allclose(cut, want, atol=1e-12)
