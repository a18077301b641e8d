"""The stair model's riser choice by the crease of the tread pair (issue #5,
:mod:`perception.stairs_risers`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_stairs import TOL, front_edge, sample_polygon, sample_riser

from models.errors import ConfigError
from models.staircase import StairSpec, ground_truth
from perception.planes.base import make_plane
from perception.stairs import StairConfig, reconstruct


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


@pytest.mark.parametrize("value", [0, 1, "yes", None])
def test_top_back_riser_validated(value):
    with pytest.raises(ConfigError, match="top_back_riser"):
        StairConfig(top_back_riser=value)


@pytest.mark.parametrize("value", [0.0, -1.0, 90.0, "3", True])
def test_riser_crease_deg_validated(value):
    with pytest.raises(ConfigError, match="riser_crease_deg"):
        StairConfig(riser_crease_deg=value)


# ------------------------------------------- the first tread, a tread without a facing side


def _turned_pair(a, b, z0, z1):
    """A riser along a-b seen as two pieces: the first 40 % along the line, the rest
    (60 %, wider) turned 8 deg about its centre."""
    aligned = sample_riser(a, a + 0.4 * (b - a), z0, z1, 0.01)
    c0, c1 = a + 0.4 * (b - a), b
    mid, half = 0.5 * (c0 + c1), 0.5 * (c1 - c0)
    ang = math.radians(8.0)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    turned = sample_riser(mid - rot @ half, mid + rot @ half, z0, z1, 0.01)
    return aligned, turned


def test_first_tread_riser_by_its_own_side():
    """The first tread has no tread below: the crease is its own front side only (the
    floor's outline is never built). Of two riser pieces, the one along it wins (yaw to
    1 mrad); with ``riser_crease_deg=None`` the wider, turned one (off by > 2 deg)."""
    truth = _straight()
    groups = _groups(truth, skip_riser=0)
    t = truth.treads[0]
    a, b = front_edge(t)
    groups += list(_turned_pair(a, b, 0.0, t.height))
    planes, _ = _planes(groups)
    viewpoint = np.array([-1.0, 0.0, 1.2])  # in front of the flight, above the floor
    crease = reconstruct(planes, viewpoint=viewpoint).treads[0]
    widest = reconstruct(planes, StairConfig(riser_crease_deg=None), viewpoint=viewpoint)
    np.testing.assert_allclose(crease.height, t.height, atol=TOL)
    np.testing.assert_allclose(crease.yaw, t.yaw, atol=TOL)  # 1 mrad
    assert abs(widest.treads[0].yaw - t.yaw) > math.radians(2.0)


def _level(xy, z):
    from perception.stairs_outline import Level, prepare_outlines

    pts = sample_polygon(np.array(xy, float), z, 0.02)
    lv = Level([make_plane(pts, np.arange(len(pts)))])
    prepare_outlines([lv])
    return lv


def _passed(lv, risers):
    from perception.stairs_edge_kernels import line_offsets

    out = []
    for r in risers:
        (nx, ny), c = r.n_xy, r.c_xy
        out.append((r, line_offsets(lv.poly, nx, ny, c)[1]))
    return out


def _risers_at(x, z0, z1):
    """The two pieces of a riser on the line x = ``x`` from y = -0.5 to 0.5, z0 to z1."""
    from perception.stairs_edges import make_risers

    a, b = np.array([x, -0.5]), np.array([x, 0.5])
    vertical = [make_plane(g, np.arange(len(g))) for g in _turned_pair(a, b, z0, z1)]
    risers = make_risers(vertical, [z1], StairConfig())
    assert len(risers) == 2
    return sorted(risers, key=lambda r: r.width)  # aligned (narrow), turned (wide)


def test_near_crease_tread_without_facing_side():
    """A tread whose outline has no side within ``edge_search_deg`` (50 deg) of the
    riser's normal (a triangle pointing at it: sides 69 deg off) gives no crease: without
    a tread below, every passing riser is kept (the widest then wins); with a tread
    below whose back side faces the riser, the crease is that side, and the piece turned
    by 8 deg is dropped."""
    from perception.stairs_edges import _near_crease, hull_line

    cfg = StairConfig()
    tip = _level([[0.1, 0.0], [0.9, -0.3], [0.9, 0.3]], 0.30)  # counter-clockwise
    aligned, turned = _risers_at(0.1, 0.15, 0.30)
    passed = _passed(tip, [aligned, turned])
    assert all(abs(side) >= cfg.edge_band for _, side in passed)  # off the line (as attach_risers)
    for r in (aligned, turned):  # about either riser's normal
        toward = -abs(r.n_xy[0]), -math.copysign(r.n_xy[1], r.n_xy[0])
        assert hull_line(tip, toward, cfg, cfg.edge_search_deg) is None
    kept = _near_crease(passed, tip, None, cfg)
    assert [r for r, _ in kept] == [aligned, turned]
    lower = _level([[-0.2, -0.5], [0.1, -0.5], [0.1, 0.5], [-0.2, 0.5]], 0.15)
    assert hull_line(lower, (1.0, 0.0), cfg, cfg.edge_search_deg) is not None
    kept = _near_crease(passed, tip, lower, cfg)
    assert [r for r, _ in kept] == [aligned]


def test_near_crease_first_tread_own_side():
    """The first tread (no tread below) with a front side facing the riser: the crease is
    that side alone; the piece turned by 8 deg is dropped, and with a 10 deg tolerance
    both are kept."""
    from perception.stairs_edges import _near_crease

    rect = _level([[0.1, -0.5], [0.4, -0.5], [0.4, 0.5], [0.1, 0.5]], 0.30)
    aligned, turned = _risers_at(0.1, 0.0, 0.30)
    passed = _passed(rect, [aligned, turned])
    kept = _near_crease(passed, rect, None, StairConfig())
    assert [r for r, _ in kept] == [aligned]
    loose = _near_crease(passed, rect, None, StairConfig(riser_crease_deg=10.0))
    assert [r for r, _ in loose] == [aligned, turned]


def _top_without_tread_above(truth, k: int, *, overshoot: float, riser_above: bool):
    """Floor, treads 0..k with their front risers, tread ``k``'s outline running
    ``overshoot`` [m] past its back edge (stray returns), and (with ``riser_above``) the
    riser of tread ``k + 1`` but not that tread."""
    groups = _groups(truth)
    groups = groups[: 1 + 2 * (k + 1)]  # floor + (tread, riser) per surface up to k
    t = truth.treads[k]
    assert abs(t.yaw) < 1e-12  # straight flight along +x
    x0, x1 = t.center[0] - t.depth / 2, t.center[0] + t.depth / 2 + overshoot
    y0, y1 = t.center[1] - t.width / 2, t.center[1] + t.width / 2
    poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    groups[1 + 2 * k] = sample_polygon(poly, t.height, 0.02)
    if riser_above:
        above = truth.treads[k + 1]
        a, b = front_edge(above)
        groups.append(sample_riser(a, b, t.height, above.height, 0.01))
    return groups


def test_top_tread_back_edge_from_the_riser_above():
    """The chain's top tread (the tread above out of view) is bounded by the riser above it
    (:func:`perception.stairs_risers.top_back_riser`): its depth is exact (1 mm) although
    its outline runs 4 cm past its back edge; without that riser, or with the rule off
    (``top_back_riser=False``, the default), the back edge comes from the outline and the
    depth is 4 cm too long."""
    truth, k = _straight(), 2
    on = StairConfig(top_back_riser=True)
    seen = _planes(_top_without_tread_above(truth, k, overshoot=0.04, riser_above=True))[0]
    with_riser = reconstruct(seen, on)
    without = reconstruct(
        _planes(_top_without_tread_above(truth, k, overshoot=0.04, riser_above=False))[0], on
    )
    off = reconstruct(seen)
    assert len(with_riser.treads) == k + 1 and len(without.treads) == k + 1
    np.testing.assert_allclose(off.treads[k].depth, truth.treads[k].depth + 0.04, atol=TOL)
    np.testing.assert_allclose(with_riser.treads[k].depth, truth.treads[k].depth, atol=TOL)
    np.testing.assert_allclose(without.treads[k].depth, truth.treads[k].depth + 0.04, atol=TOL)
    for est, t in zip(with_riser.treads, truth.treads, strict=False):
        np.testing.assert_allclose(est.center, t.center, atol=TOL)


def test_top_tread_back_edge_extent_from_its_outline():
    """The riser above the top tread sets its back line, not the line's extent: a riser
    running 8 cm past the tread's left end (lidar seed 0 mission, scan 2: 5 cm past the
    true corner, the tread 0.968 m wide against 0.90, and fusion rebuilt it as too wide)
    leaves its width and back corners as the outline's (1 mm)."""
    truth, k = _straight(), 2
    groups = _top_without_tread_above(truth, k, overshoot=0.04, riser_above=False)
    t, above = truth.treads[k], truth.treads[k + 1]
    a, b = front_edge(above)
    u = (b - a) / np.linalg.norm(b - a)
    groups.append(sample_riser(a - 0.08 * u, b, t.height, above.height, 0.01))
    model = reconstruct(_planes(groups)[0], StairConfig(top_back_riser=True))
    assert len(model.treads) == k + 1
    got = model.treads[k]
    np.testing.assert_allclose(got.depth, t.depth, atol=TOL)  # the riser's line [m]
    np.testing.assert_allclose(got.width, t.width, atol=TOL)  # the outline's extent [m]
    np.testing.assert_allclose(got.polygon[[1, 2], :2], t.polygon[[1, 2], :2], atol=TOL)


@pytest.mark.parametrize("stray_width", [0.0, 0.3])
def test_one_stray_return_below_does_not_refuse_a_riser(stray_width):
    """A riser whose outline reaches 10 cm under the tread below over less than
    ``min_riser_width`` along its line (one stray return, a hull spike) stays tread ``k``'s
    front riser (both treads keep the confidence of two riser edges, 0.9); reaching that low
    over 30 cm (a plane going down, as a wall) it is refused (0.7 each)."""
    truth, k = _straight(), 3
    groups = _groups(truth, skip_riser=k)
    t, below = truth.treads[k], truth.treads[k - 1]
    a, b = front_edge(t)
    riser = sample_riser(a, b, below.height, t.height, 0.01)
    u = (b - a) / np.linalg.norm(b - a)
    stray = np.array([[*(a + s * u), below.height - 0.10] for s in (0.4, 0.4 + stray_width)])
    planes, _ = _planes(groups + [np.concatenate([riser, stray])])
    model = reconstruct(planes)
    got = {round(s.height, 2): s for s in model.treads}
    conf = 0.9 if stray_width == 0.0 else 0.7
    for j in (k - 1, k):
        np.testing.assert_allclose(
            got[round(truth.treads[j].height, 2)].confidence, conf, atol=1e-9
        )
    np.testing.assert_allclose(got[round(t.height, 2)].depth, t.depth, atol=TOL)
