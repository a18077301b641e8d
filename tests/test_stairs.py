"""Stair reconstruction from planes (Oßwald et al. 2011, Sec. VI-B) on exact synthetic data.

Two sources of planes: an ideal nodding lidar over the box staircase of
:mod:`perception.synthetic` with points grouped by the surface they hit, and points
sampled directly on the treads and risers of :func:`models.staircase.ground_truth`
(straight flights and spirals turning left and right). The helpers here are also used by
``test_fusion.py`` and ``test_metrics.py``.
"""

import dataclasses
import math

import numpy as np
import pytest

from models.errors import ConfigError, PerceptionError
from models.geometry import StairModel
from models.staircase import StairSpec, ground_truth
from perception.planes.base import make_plane
from perception.stairs import StairConfig, reconstruct
from perception.synthetic import nodding_lidar_scan, straight_stairs

TOL = 1e-3
"""Exact planes give the model to 1 mm (1 mrad for yaws): plane hulls may keep collinear
boundary points (OpenCV's hull does), and edge bounds then pick up vertices of the
neighbouring sides near a corner."""

# ---------------------------------------------------------------- helpers


def sample_polygon(poly_xy: np.ndarray, z: float, spacing: float) -> np.ndarray:
    """Grid points inside a convex ccw polygon plus points along its boundary, at height z."""
    poly_xy = np.asarray(poly_xy, float)
    lo, hi = poly_xy.min(0), poly_xy.max(0)
    gx, gy = np.meshgrid(
        np.arange(lo[0], hi[0] + 1e-9, spacing), np.arange(lo[1], hi[1] + 1e-9, spacing)
    )
    q = np.column_stack([gx.ravel(), gy.ravel()])
    e = np.roll(poly_xy, -1, 0) - poly_xy
    rel = q[:, None, :] - poly_xy[None]
    inside = np.all(e[None, :, 0] * rel[:, :, 1] - e[None, :, 1] * rel[:, :, 0] >= -1e-12, axis=1)
    s = np.linspace(0.0, 1.0, 20, endpoint=False)[:, None]
    border = np.concatenate(
        [a + s * (b - a) for a, b in zip(poly_xy, np.roll(poly_xy, -1, 0), strict=True)]
    )
    pts = np.concatenate([q[inside], border])
    return np.column_stack([pts, np.full(len(pts), z)])


def front_edge(tread) -> tuple[np.ndarray, np.ndarray]:
    """The outline edge facing against the ascent (where the riser stands)."""
    poly = np.asarray(tread.polygon)[:, :2]
    e = np.roll(poly, -1, 0) - poly
    n = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1)[:, None]
    i = int(np.argmin(n @ np.array([math.cos(tread.yaw), math.sin(tread.yaw)])))
    return poly[i], poly[(i + 1) % len(poly)]


def sample_riser(a, b, z0: float, z1: float, spacing: float) -> np.ndarray:
    """Grid on the vertical rectangle above segment a-b from z0 to z1."""
    s = np.linspace(0, 1, max(int(np.linalg.norm(b - a) / spacing), 2) + 1)
    zz = np.linspace(z0, z1, max(int((z1 - z0) / spacing), 2) + 1)
    S, Z = np.meshgrid(s, zz)
    return np.column_stack([a + S.ravel()[:, None] * (b - a), Z.ravel()])


def planes_from_groups(groups: list[np.ndarray]):
    pts = np.concatenate(groups)
    planes, off = [], 0
    for g in groups:
        planes.append(make_plane(pts, np.arange(off, off + len(g))))
        off += len(g)
    return planes


def surface_points(
    truth: StairModel,
    *,
    spacing: float = 0.02,
    risers: bool = True,
    floor: bool = True,
    drop_risers=(),
    surfaces=None,
) -> list[np.ndarray]:
    """Point groups (floor, then per surface its tread and front riser) of a true model."""
    groups = []
    if floor:
        floor_xy = np.array([[-1.5, -1.5], [0.0, -1.5], [0.0, 1.5], [-1.5, 1.5]])
        groups.append(sample_polygon(floor_xy, 0.0, 2 * spacing))
    all_surfaces = truth.surfaces
    keep = range(len(all_surfaces)) if surfaces is None else surfaces
    for k in keep:
        t = all_surfaces[k]
        prev = all_surfaces[k - 1].height if k > 0 else 0.0
        groups.append(sample_polygon(t.polygon[:, :2], t.height, spacing))
        if risers and k not in drop_risers:
            a, b = front_edge(t)
            groups.append(sample_riser(a, b, prev, t.height, spacing))
    return groups


def planes_for(truth: StairModel, **kwargs):
    """Planes fitted to the exact surfaces of a true model (see :func:`surface_points`)."""
    return planes_from_groups(surface_points(truth, **kwargs))


def spiral(turn: str = "left", **kwargs) -> StairModel:
    spec = dict(num_steps=10, rise=0.12, going=0.28, width=0.9, straight_steps=3)
    spec.update(kwargs)
    return ground_truth(StairSpec(turn=turn, turn_per_step_deg=18.0, **spec))


def assert_matches(model: StairModel, truth: StairModel, atol: float, *, width_atol=None):
    """Same surfaces, landing flags, and poses/sizes within ``atol`` [m] (yaw: atol rad)."""
    assert len(model.treads) == len(truth.treads)
    assert (model.landing is None) == (truth.landing is None)
    for e, t in zip(model.surfaces, truth.surfaces, strict=True):
        msg = f"surface {t.index}"
        assert e.index == t.index and e.is_landing == t.is_landing, msg
        np.testing.assert_allclose(e.center, t.center, atol=atol, err_msg=msg)
        np.testing.assert_allclose(e.yaw, t.yaw, atol=atol, err_msg=msg)
        np.testing.assert_allclose(e.rise, t.rise, atol=atol, err_msg=msg)
        np.testing.assert_allclose(e.depth, t.depth, atol=atol, err_msg=msg)
        np.testing.assert_allclose(e.width, t.width, atol=width_atol or atol, err_msg=msg)


# ---------------------------------------------------------------- lidar scan of boxes


def test_straight_flight_from_nodding_lidar_scan():
    n, rise, going, width = 6, 0.15, 0.30, 1.0
    scene = straight_stairs(n, rise, going, width)
    cloud = nodding_lidar_scan(scene, pitches_deg=np.arange(0.0, 60.0, 0.5))
    P = cloud.points
    x, z = P[:, 0], P[:, 2]
    eps = 1e-6
    groups = {"floor": np.flatnonzero(np.abs(z) < eps)}
    for k in range(n):
        x1 = (k + 1) * going + (1.0 if k == n - 1 else 0.0)
        on_top = (np.abs(z - (k + 1) * rise) < eps) & (x >= k * going - eps) & (x <= x1 + eps)
        on_riser = (np.abs(x - k * going) < eps) & (z >= k * rise - eps) & (z <= (k + 1) * rise)
        groups[f"tread{k}"] = np.flatnonzero(on_top)
        groups[f"riser{k}"] = np.flatnonzero(on_riser & ~on_top)
    assert all(len(g) >= 50 for g in groups.values()), {k: len(g) for k, g in groups.items()}
    planes = [make_plane(P, g, viewpoint=cloud.origins[0]) for g in groups.values()]

    model = reconstruct(planes, viewpoint=cloud.origins[0], source="lidar/exact")
    assert model.source == "lidar/exact"
    assert len(model.treads) == n - 1 and model.landing is not None
    for k, t in enumerate(model.treads):
        msg = f"tread {k}"
        # Heights and depths come from plane intersections: exact up to rounding (1 mm).
        np.testing.assert_allclose(t.height, (k + 1) * rise, atol=1e-3, err_msg=msg)
        np.testing.assert_allclose(t.rise, rise, atol=1e-3, err_msg=msg)
        np.testing.assert_allclose(t.depth, going, atol=1e-3, err_msg=msg)
        np.testing.assert_allclose(t.center[:2], [(k + 0.5) * going, 0.0], atol=1e-3)
        np.testing.assert_allclose(t.yaw, 0.0, atol=1e-3, err_msg=msg)
        # Widths are bounded by the outermost beams: one beam spacing (0.33 deg at
        # ~2 m, < 1.2 cm) short at most.
        assert width - 0.012 <= t.width <= width + 1e-6, msg
        assert t.confidence == pytest.approx(0.9)
    landing = model.landing
    assert landing.is_landing and landing.index == n - 1
    np.testing.assert_allclose(landing.height, n * rise, atol=1e-3)
    # The landing is 1.3 m deep; the scan reaches most of it.
    assert 1.0 <= landing.depth <= 1.3 + 1e-6


# ---------------------------------------------------------------- sampled true surfaces


@pytest.mark.parametrize("turn", ["left", "right"])
def test_spiral_exact(turn):
    truth = spiral(turn)
    model = reconstruct(planes_for(truth))
    assert_matches(model, truth, atol=TOL)
    for t in model.surfaces:
        poly = t.polygon
        area = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
        assert area > 0, "polygon must be counter-clockwise from above"
        np.testing.assert_allclose(poly[:, 2], t.height, atol=1e-9)
        assert t.contains_xy(t.center, margin=0.05)
    truth_polys = [t.polygon for t in truth.surfaces[:-1]]
    for e, tp in zip(model.treads, truth_polys, strict=True):
        # Treads are the true quadrilaterals (same vertex set, up to order).
        d = np.linalg.norm(e.polygon[:, None, :] - tp[None, :, :], axis=2)
        np.testing.assert_allclose(d.min(axis=1), 0.0, atol=TOL)


def test_straight_spec_exact():
    truth = ground_truth(StairSpec(num_steps=6, turn_per_step_deg=0.0))
    assert_matches(reconstruct(planes_for(truth)), truth, atol=TOL)


@pytest.mark.parametrize("turn", ["left", "right"])
@pytest.mark.parametrize(
    "kwargs",
    [dict(risers=False), dict(drop_risers=(1, 4, 5, 9)), dict(risers=False, floor=False)],
    ids=["no_risers", "some_risers", "no_risers_no_floor"],
)
def test_missing_risers(turn, kwargs):
    truth = spiral(turn)
    model = reconstruct(planes_for(truth, **kwargs))
    # Edges from the tread outlines alone are still exact on exact data.
    assert_matches(model, truth, atol=TOL)
    assert all(t.confidence < 0.9 + 1e-9 for t in model.surfaces)


def test_first_rise_from_riser_without_floor():
    truth = spiral("left")
    model = reconstruct(planes_for(truth, floor=False, surfaces=range(4, 10)))
    assert [round(t.height, 6) for t in model.surfaces] == [
        round(t.height, 6) for t in truth.surfaces[4:]
    ]
    np.testing.assert_allclose([t.rise for t in model.surfaces], 0.12, atol=TOL)
    assert model.surfaces[0].index == 0  # indices are per model, fusion re-indexes


def test_clutter_rejected():
    """A wall, handrail top and side, a sloped rail, a post and a far table do not change
    the model."""
    truth = spiral("left", num_steps=6)
    groups = surface_points(truth)
    rng = np.random.default_rng(0)
    # Side wall along the straight part (2 m tall): too tall for a riser.
    s, zz = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 2.0, 40))
    groups.append(np.column_stack([s.ravel() * 0.84, np.full(s.size, 0.5), zz.ravel()]))
    # Horizontal handrail top, 5 cm wide, 0.9 m above the second tread: too narrow.
    rail = sample_polygon(
        np.array([[0, -0.5], [0.84, -0.5], [0.84, -0.45], [0, -0.45]]), 1.14, 0.01
    )
    groups.append(rail)
    # The rail's 5 cm tall vertical side: not a riser (top matches no tread).
    groups.append(sample_riser(np.array([0, -0.5]), np.array([0.84, -0.5]), 1.09, 1.14, 0.01))
    # A sloped rail (25 deg): neither horizontal nor vertical.
    u = rng.uniform(0, 1, (400, 2))
    groups.append(np.column_stack([u[:, 0] * 0.8, -0.55 + 0.05 * u[:, 1], 0.9 + u[:, 0] * 0.37]))
    # A post: vertical, 4 cm wide.
    groups.append(sample_riser(np.array([0.3, 0.5]), np.array([0.34, 0.5]), 0.0, 1.0, 0.01))
    # A table 3 m to the side at the height of the second tread: not adjacent.
    table = np.array([[0.0, 3.0], [1.0, 3.0], [1.0, 4.0], [0.0, 4.0]])
    groups.append(sample_polygon(table, 0.24, 0.05))
    model = reconstruct(planes_from_groups(groups))
    assert_matches(model, truth, atol=TOL)


def test_stacked_and_bad_planes_rejected():
    """A small plane half a rise above tread 2 and lying over it (a segmentation artefact),
    a badly fitting 'horizontal' plane spanning two treads, and a post behind tread 1 whose
    top is at tread 1's height (tread 1's own riser unseen) do not change the model."""
    truth = spiral("left")
    groups = surface_points(truth, drop_risers=(1,))
    t2 = truth.treads[2]
    a, b = front_edge(t2)
    u = np.array([math.cos(t2.yaw), math.sin(t2.yaw)])
    left = np.array([-u[1], u[0]])
    mid = (a + b) / 2
    patch = np.array([mid + 0.05 * u - 0.3 * left, mid + 0.25 * u - 0.3 * left])
    patch = np.concatenate([patch, patch[::-1] + 0.6 * left])
    groups.append(sample_polygon(patch, t2.height + 0.06, 0.05))  # 0.2 x 0.6 m, few points
    rng = np.random.default_rng(3)
    xy = rng.uniform([0.0, -0.4], [0.5, 0.4], (2000, 2))
    z = rng.choice([0.12, 0.24], 2000)  # two treads' points in one plane: rms 6 cm
    groups.append(np.column_stack([xy, z]))
    behind = truth.treads[1].polygon[1, :2] + np.array([0.05, 0.0])  # past the back corner
    groups.append(sample_riser(behind, behind + [0.0, 0.2], 0.12, 0.24, 0.01))
    planes = planes_from_groups(groups)
    assert planes[-2].rms > StairConfig().max_plane_rms
    model = reconstruct(planes)
    assert_matches(model, truth, atol=TOL)


def test_tilted_sensor():
    """A 2 deg pitch and 1 deg roll error of the whole cloud: rises, depths and widths stay."""
    truth = spiral("right")
    groups = surface_points(truth)
    a, b = math.radians(2.0), math.radians(1.0)
    Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    R = Ry @ Rx
    model = reconstruct(planes_from_groups([g @ R.T for g in groups]))
    assert len(model.treads) == len(truth.treads) and model.landing is not None
    for e, t in zip(model.surfaces, truth.surfaces, strict=True):
        # A rigid rotation keeps shapes; rises are measured along z (cos 2.2 deg ~ 0.999).
        np.testing.assert_allclose(e.rise, t.rise, atol=2e-3)
        if not t.is_landing:
            np.testing.assert_allclose(e.depth, t.depth, atol=2e-3)
            np.testing.assert_allclose(e.width, t.width, atol=2e-3)
    tilt = [
        np.degrees(
            np.arccos(
                np.clip(np.linalg.svd(e.polygon - e.polygon.mean(0))[2][2] @ [0, 0, 1], -1, 1)
            )
        )
        for e in model.treads
    ]
    np.testing.assert_allclose(np.minimum(tilt, 180 - np.array(tilt)), 2.236, atol=0.01)


def test_noisy_points():
    truth = spiral("left")
    rng = np.random.default_rng(42)
    groups = [g + rng.normal(0.0, 0.005, g.shape) for g in surface_points(truth)]  # 5 mm
    model = reconstruct(planes_from_groups(groups))
    assert len(model.treads) == len(truth.treads) and model.landing is not None
    for e, t in zip(model.treads, truth.treads, strict=True):
        np.testing.assert_allclose(e.height, t.height, atol=2e-3)  # plane fits average noise
        np.testing.assert_allclose(e.depth, t.depth, atol=0.01)
        np.testing.assert_allclose(e.width, t.width, atol=0.03)  # hull grows with noise
        np.testing.assert_allclose(e.yaw, t.yaw, atol=math.radians(1.0))


def test_partial_landing_is_a_tread():
    """Only the first 25 cm of the landing seen: it is the top tread, not a landing."""
    truth = spiral("left", num_steps=6)
    groups = surface_points(truth, surfaces=range(5))
    land = truth.landing
    u = np.array([math.cos(land.yaw), math.sin(land.yaw)])
    a, b = front_edge(land)
    partial = np.array([a, a + 0.25 * u, b + 0.25 * u, b])
    groups.append(sample_polygon(partial, land.height, 0.02))
    groups.append(sample_riser(a, b, truth.treads[-1].height, land.height, 0.02))
    model = reconstruct(planes_from_groups(groups))
    assert model.landing is None and len(model.treads) == 6
    np.testing.assert_allclose(model.treads[-1].depth, 0.25, atol=TOL)


def clip_halfplane(poly: np.ndarray, n: np.ndarray, c: float) -> np.ndarray:
    """Part of a convex polygon with n . q <= c (xy)."""
    out = []
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        sp, sq = n @ p - c, n @ q - c
        if sp <= 0:
            out.append(p)
        if sp * sq < 0:
            out.append(p + (q - p) * sp / (sp - sq))
    return np.array(out)


def test_partial_top_winder_keeps_the_turn():
    """The top winder seen only up to a ragged boundary (short sides, as at the edge of the
    sensor's view): its yaw continues the turn of the winders below."""
    truth = spiral("left")
    k = 6  # a winder, with winders below it
    groups = surface_points(truth, surfaces=range(k))
    t = truth.treads[k]
    a, b = front_edge(t)
    d = (b - a) / np.linalg.norm(b - a)
    n_in = np.array([-d[1], d[0]])
    part = t.polygon[:, :2]
    for ang in np.radians([-60, -30, 0, 30, 60]):  # an arc 0.2 m around the front midpoint
        n_cut = math.cos(ang) * n_in + math.sin(ang) * d
        part = clip_halfplane(part, n_cut, n_cut @ ((a + b) / 2) + 0.2)
    groups.append(sample_polygon(part, t.height, 0.02))
    groups.append(sample_riser(a, b, truth.treads[k - 1].height, t.height, 0.02))
    planes = planes_from_groups(groups)
    model = reconstruct(planes)
    assert model.landing is None and len(model.treads) == k + 1
    assert_matches(
        dataclasses.replace(model, treads=model.treads[:k]),
        dataclasses.replace(truth, treads=truth.treads[:k], landing=None),
        atol=TOL,
    )
    np.testing.assert_allclose(model.treads[k].yaw, t.yaw, atol=TOL)  # the same 18 deg turn
    # Trusting the short middle side instead would take the front edge's normal (9 deg off).
    trusting = reconstruct(planes, StairConfig(min_back_fraction=0.01))
    np.testing.assert_allclose(abs(trusting.treads[k].yaw - t.yaw), math.radians(9.0), atol=TOL)


def test_wrongly_oriented_step_ends_the_run():
    """Steps whose yaws jump by more than max_turn_deg split the flight; the longest
    consistently turning run is kept (here steps 2-5, turning 18 deg each; wrapping
    through +-180 deg is no jump)."""
    from perception.stairs import _consistent_turns

    yaws = [0.0, 80.0, 160.0, 178.0, -164.0, -146.0, -30.0]
    steps = [
        {"u": (math.cos(math.radians(y)), math.sin(math.radians(y))), "k": k}
        for k, y in enumerate(yaws)
    ]
    kept = _consistent_turns(steps, math.radians(StairConfig().max_turn_deg))
    assert [s["k"] for s in kept] == [2, 3, 4, 5]


def test_no_tread_raises():
    truth = spiral("left", num_steps=4)
    groups = surface_points(truth)
    risers_only = [p for p in planes_from_groups(groups) if abs(p.normal[2]) < 0.5]
    with pytest.raises(PerceptionError, match="no horizontal plane"):
        reconstruct(risers_only)


@pytest.mark.parametrize(
    "field,value",
    [
        ("horizontal_max_tilt_deg", 0.0),
        ("min_rise", -0.1),
        ("max_rise", 0.01),
        ("rise_regularity", 1.5),
        ("landing_depth_factor", 0.9),
        ("floor_height", math.inf),
        ("confidence_per_riser", 0.4),
    ],
)
def test_config_validation(field, value):
    with pytest.raises(ConfigError, match=field):
        StairConfig(**{field: value})


def test_many_vertices_path_matches_batched(monkeypatch):
    """Above the batching limit (stereo gives hundreds of planes) the level-by-level path
    gives the same model."""
    import perception.stairs as stairs_module

    truth = spiral("right")
    planes = planes_for(truth, drop_risers=(2, 6))
    batched = reconstruct(planes)
    monkeypatch.setattr(stairs_module, "_MAX_BATCH_VERTICES", 0)
    each = reconstruct(planes)
    assert_matches(each, truth, atol=TOL)
    for a, b in zip(batched.surfaces, each.surfaces, strict=True):
        np.testing.assert_allclose(a.polygon, b.polygon, atol=1e-12)


def test_winder_with_a_cut_back_edge_keeps_its_walking_line():
    """A winder whose back edge (and the riser behind it) is seen only in part, its front
    edge whole: depth and centre are taken on the walking line through the middle of both
    edges' extents, not between the two edges' own midpoints (on a winder the going
    changes across the width: the cut edge's midpoint is 18 cm off the walking line, which
    moves the depth between midpoints by ~3 cm)."""
    truth = spiral("left")
    k = 5  # a winder between winders
    t, nxt = truth.treads[k], truth.treads[k + 1]
    fa, fo = front_edge(t)
    ba, bo = front_edge(nxt)  # the back edge of tread k: where the next riser stands
    if np.linalg.norm(ba - fa) > np.linalg.norm(bo - fa):
        ba, bo = bo, ba  # ba: the back end on fa's side
    bc = ba + 0.4 * (bo - ba)  # the back edge is seen from bc to bo only
    d = (bc - fa) / np.linalg.norm(bc - fa)
    n_cut = np.array([d[1], -d[0]])
    if n_cut @ (t.center[:2] - fa) > 0:
        n_cut = -n_cut
    groups = surface_points(truth, surfaces=[s for s in range(len(truth.surfaces)) if s != k + 1])
    groups[1 + 2 * k] = sample_polygon(
        clip_halfplane(t.polygon[:, :2], n_cut, n_cut @ fa), t.height, 0.02
    )
    groups.append(sample_polygon(nxt.polygon[:, :2], nxt.height, 0.02))
    groups.append(sample_riser(bc, bo, t.height, nxt.height, 0.02))
    planes = planes_from_groups(groups)
    model = reconstruct(planes, StairConfig(walking_line="extents"))
    assert_matches(model, truth, atol=TOL)  # all surfaces, tread k included, to 1 mm
    # Between the edges' own midpoints (the default) the cut moves tread k by ~1 cm.
    mid = reconstruct(planes)
    off = np.linalg.norm(mid.treads[k].center[:2] - t.center[:2])
    assert 0.005 < off < 0.02, off


# ---------------------------------------------------------------- single-scan depth fixes


def _cut_along_ascent(t, keep_from: float, keep_to: float):
    """Tread ``t``'s outline kept between fractions of its width across the ascent (0 at
    the end on the right of the ascent), and the matching part of its front edge."""
    w = np.array([-math.sin(t.yaw), math.cos(t.yaw)])
    poly = t.polygon[:, :2]
    s = poly @ w
    lo, hi = s.min() + keep_from * (s.max() - s.min()), s.min() + keep_to * (s.max() - s.min())
    return clip_halfplane(clip_halfplane(poly, w, hi), -w, -lo)


def test_winder_cut_at_one_end_takes_the_run_walking_line():
    """A winder whose inner 40 % is out of view (tread, front and back risers): its own
    extents' middle lies 18 cm outside the walking line, where the going is 5.6 cm longer;
    the run of winders shares one axis and radii, so depth and centre stay on the walking
    line (Oßwald et al. 2011 treat straight flights only; this is our extension)."""
    truth = spiral("left")  # left turn: the newel, the inner end, on the left of the ascent
    k = 5  # a winder between winders
    t, nxt = truth.treads[k], truth.treads[k + 1]
    w = np.array([-math.sin(t.yaw), math.cos(t.yaw)])  # across the ascent, to the left
    cut = _cut_along_ascent(t, 0.0, 0.6)
    s_hi = (cut @ w).max()
    groups = surface_points(truth, surfaces=[s for s in range(len(truth.surfaces)) if s != k])
    groups = [g for g in groups if not _is_riser_of(g, nxt)]
    groups.append(sample_polygon(cut, t.height, 0.02))
    for tread, z0, z1 in ((t, truth.treads[k - 1].height, t.height), (nxt, t.height, nxt.height)):
        a, b = front_edge(tread)  # each riser seen from its right end up to the cut
        right, left = (a, b) if a @ w < b @ w else (b, a)
        end = right + (left - right) * (s_hi - right @ w) / ((left - right) @ w)
        groups.append(sample_riser(right, end, z0, z1, 0.02))
    model = reconstruct(planes_from_groups(groups), StairConfig(walking_line="extents"))
    e = next(s for s in model.treads if abs(s.height - t.height) < 0.01)
    np.testing.assert_allclose(e.depth, t.depth, atol=TOL)  # 1 mm, not 5.6 cm
    np.testing.assert_allclose(e.center[:2], t.center[:2], atol=TOL)
    np.testing.assert_allclose(e.yaw, t.yaw, atol=TOL)


def _is_riser_of(points: np.ndarray, tread) -> bool:
    """Whether a point group is the vertical riser in front of ``tread``."""
    a, b = front_edge(tread)
    if np.ptp(points[:, 2]) < 1e-6:
        return False
    d = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)
    return bool(np.allclose((points[:, :2] - a) @ d, 0.0, atol=1e-9))


def test_facing_outline_sides_share_the_line_midway():
    """No risers seen; each tread's outline pushed 2 cm out at both ends along the ascent
    (range noise smears returns past the edges along the beams): between two treads the
    lower one's back side and the upper one's front side are 4 cm apart, and both take
    the line midway, the true riser; only the first front (no tread below to pair with)
    and the last tread's back keep the 2 cm."""
    spec = StairSpec(num_steps=6, rise=0.12, going=0.28, width=0.9, turn_per_step_deg=0.0)
    truth = ground_truth(spec)
    groups = [sample_polygon(np.array([[-1.5, -1.5], [0, -1.5], [0, 1.5], [-1.5, 1.5]]), 0, 0.04)]
    for t in truth.surfaces:
        x0, x1 = t.polygon[:, 0].min() - 0.02, t.polygon[:, 0].max() + 0.02
        y0, y1 = t.polygon[:, 1].min(), t.polygon[:, 1].max()
        groups.append(
            sample_polygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), t.height, 0.02)
        )
    model = reconstruct(planes_from_groups(groups), StairConfig(shared_edge_sides="both"))
    assert len(model.treads) == len(truth.treads)
    for k, (e, t) in enumerate(zip(model.treads, truth.treads, strict=True)):
        extra = 0.02 if k == 0 else 0.0  # the first front edge keeps its 2 cm
        np.testing.assert_allclose(e.depth, t.depth + extra, atol=TOL, err_msg=f"tread {k}")
    # The default moves only the upper tread's front side: each tread keeps its back 2 cm.
    model = reconstruct(planes_from_groups(groups))
    for k, (e, t) in enumerate(zip(model.treads, truth.treads, strict=True)):
        extra = 0.04 if k == 0 else 0.02
        np.testing.assert_allclose(e.depth, t.depth + extra, atol=TOL, err_msg=f"tread {k}")


def test_partly_seen_tread_takes_the_going_of_its_neighbours():
    """A winder seen only over its back 10 cm (its front under the robot), with its back
    riser; its neighbours have both risers: its front edge is put one median going in
    front of the back edge, turned by the neighbours' turn (not 20 cm too shallow)."""
    truth = spiral("left")
    k = 5
    t = truth.treads[k]
    nb_a, nb_b = front_edge(truth.treads[k + 1])  # tread k's back edge
    n = np.array([math.cos(t.yaw), math.sin(t.yaw)])
    c_back = max(nb_a @ n, nb_b @ n)
    strip = clip_halfplane(t.polygon[:, :2], -n, -(c_back - 0.10))
    groups = surface_points(truth, surfaces=[s for s in range(len(truth.surfaces)) if s != k])
    groups.append(sample_polygon(strip, t.height, 0.01))
    model = reconstruct(planes_from_groups(groups), StairConfig(walking_line="extents"))
    e = next(s for s in model.treads if abs(s.height - t.height) < 0.01)
    np.testing.assert_allclose(e.depth, t.depth, atol=TOL)  # 1 mm
    np.testing.assert_allclose(e.center[:2], t.center[:2], atol=TOL)


def test_partly_seen_tread_without_a_going_in_view_is_dropped():
    """The same strip with no tread bounded by two risers in view: its depth is unknown,
    so it is left out rather than reported 20 cm too shallow."""
    truth = spiral("left")
    k = 5
    t = truth.treads[k]
    nb_a, nb_b = front_edge(truth.treads[k + 1])
    n = np.array([math.cos(t.yaw), math.sin(t.yaw)])
    strip = clip_halfplane(t.polygon[:, :2], -n, -(max(nb_a @ n, nb_b @ n) - 0.10))
    groups = surface_points(truth, surfaces=[k + 1], floor=False)
    groups.append(sample_polygon(strip, t.height, 0.01))
    model = reconstruct(planes_from_groups(groups), StairConfig(floor_height=None))
    assert all(abs(s.height - t.height) > 0.01 for s in model.surfaces)


def test_support_vertex_gaps_match_the_dense_product():
    """Gaps and extents from the sorted support-vertex search equal the dense
    edges x vertices product on random convex outlines (to 1e-12 m)."""
    from perception.stairs_outline import (
        Level,
        convex_hull_xy,
        gaps_and_extents,
        gaps_and_extents_dense,
        prepare_outlines,
    )

    rng = np.random.default_rng(3)
    levels = []
    for i in range(12):
        pts = rng.normal(size=(int(rng.integers(3, 30)), 2)) * rng.uniform(0.05, 0.5, 2)
        hull = convex_hull_xy(pts + rng.uniform(-1, 1, 2))
        poly = np.column_stack([hull[::-1] if i % 2 else hull, np.zeros(len(hull))])
        levels.append(Level([make_plane(poly, np.arange(len(poly)))]))
        levels[-1].poly = poly[:, :2]
    prepare_outlines(levels)
    for a, b in zip(gaps_and_extents(levels), gaps_and_extents_dense(levels), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
