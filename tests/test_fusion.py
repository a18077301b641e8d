"""Fusion of stair models across scans: replace by height level, keep unseen steps."""

import dataclasses
import math

import numpy as np
import pytest
from test_stairs import TOL, assert_matches, planes_for, spiral

from models.errors import ConfigError
from perception.fusion import FusionConfig, consistent, containment, fuse
from perception.fusion_edges import from_edges
from perception.stairs import reconstruct


@pytest.fixture(scope="module")
def truth():
    return spiral("left")


def test_first_scan_is_the_model(truth):
    new = reconstruct(planes_for(truth), source="lidar/test")
    fused = fuse(None, new)
    assert_matches(fused, truth, atol=TOL)
    assert fused.source == "lidar/test" and fused.extra["scans"] == 1


def test_two_partial_scans_cover_the_flight(truth):
    # Scan 1 from the foot sees treads 0-4; scan 2 from higher up sees 3-8 and the landing.
    first = reconstruct(planes_for(truth, surfaces=range(0, 5)))
    second = reconstruct(planes_for(truth, floor=False, surfaces=range(3, 10)))
    assert first.landing is None and len(first.treads) == 5
    assert second.landing is not None and second.surfaces[0].index == 0
    fused = fuse(fuse(None, first), second)
    assert_matches(fused, truth, atol=TOL)  # re-indexed bottom to top, landing last
    assert fused.extra["scans"] == 2
    conf = [t.confidence for t in fused.surfaces]
    c1 = {round(t.height, 6): t.confidence for t in first.surfaces}
    c2 = {round(t.height, 6): t.confidence for t in second.surfaces}
    for t, c in zip(fused.surfaces, conf, strict=True):
        h = round(t.height, 6)
        if h in c1 and h in c2:  # seen twice, consistently: independent evidence
            assert c == pytest.approx(1 - (1 - c1[h]) * (1 - c2[h]))
        else:  # seen once: kept as it was
            assert c == pytest.approx(c1.get(h, c2.get(h)))


def test_confidence_grows_with_sightings(truth):
    new = reconstruct(planes_for(truth, risers=False))
    c0 = new.treads[2].confidence
    fused = None
    for k in range(1, 4):
        fused = fuse(fused, new)
        assert fused.treads[2].confidence == pytest.approx(1 - (1 - c0) ** k)


def test_inconsistent_step_replaces_and_drops_confidence(truth):
    model = reconstruct(planes_for(truth))
    moved = list(model.treads)
    t = moved[4]
    shift = np.array([0.2, 0.0, 0.01])
    moved[4] = dataclasses.replace(t, center=t.center + shift, polygon=t.polygon + shift)
    new = dataclasses.replace(model, treads=tuple(moved))
    assert not consistent(model.treads[4], new.treads[4])
    # The replacement rule alone (shared-edge mending would pull the shifted tread back,
    # the position-consistency check would keep the old one).
    cfg = FusionConfig(edge_tolerance=0.0, neighbour_tolerance=0.0)
    fused = fuse(model, new, cfg)
    np.testing.assert_allclose(fused.treads[4].center, new.treads[4].center)  # newest wins
    assert fused.treads[4].confidence == pytest.approx(0.5 * t.confidence)
    assert fused.treads[3].confidence > t.confidence  # the others are consistent


@pytest.mark.parametrize("shift", [(0.2, 0.0), (0.0, 0.15)])
def test_displaced_sighting_does_not_replace_a_tread_that_fits(truth, shift):
    """Position consistency: a sighting 20 cm along or 15 cm across from where its fused
    neighbours put it (an outlier-corrupted scan) loses against the fused tread."""
    model = reconstruct(planes_for(truth))
    t = model.treads[4]
    R = np.array([[np.cos(t.yaw), -np.sin(t.yaw)], [np.sin(t.yaw), np.cos(t.yaw)]])
    d = np.array([*(R @ np.array(shift)), 0.0])
    moved = list(model.treads)
    moved[4] = dataclasses.replace(t, center=t.center + d, polygon=t.polygon + d)
    new = dataclasses.replace(model, treads=tuple(moved))
    fused = fuse(model, new, FusionConfig(edge_tolerance=0.0))
    # The fused tread keeps the old centre exactly (to float precision) and its confidence.
    np.testing.assert_allclose(fused.treads[4].center, t.center, atol=1e-12)
    assert fused.treads[4].confidence == pytest.approx(t.confidence)
    # ...while a sighting within the tolerance (3 cm along) still replaces it.
    d3 = np.array([*(R @ np.array([0.03, 0.0])), 0.0])
    moved[4] = dataclasses.replace(t, center=t.center + d3, polygon=t.polygon + d3)
    fused = fuse(model, dataclasses.replace(model, treads=tuple(moved)), FusionConfig())
    np.testing.assert_allclose(fused.treads[4].center, t.center + d3, atol=1e-12)


def _partial(t, cut, shift):
    """Tread ``t`` seen without ``cut`` [m] of its left end (its centre half the cut to the
    right), then moved ``shift`` [m] across the ascent (to the left)."""
    R = np.array([[np.cos(t.yaw), -np.sin(t.yaw)], [np.sin(t.yaw), np.cos(t.yaw)]])
    p = np.asarray(t.polygon, float).copy()  # [f0, b0, b1, f1]: f1, b1 at the left end
    for end, start in ((3, 0), (2, 1)):
        p[end] = p[start] + (p[end] - p[start]) * (1 - cut / t.width)
    d = np.array([*(R @ np.array([0.0, shift - cut / 2])), 0.0])
    return dataclasses.replace(
        t,
        polygon=p + np.array([*(R @ [0.0, shift]), 0.0]),
        center=t.center + d,
        width=t.width - cut,
    )


@pytest.mark.parametrize("shift", [0.0, 0.2, 0.3])
def test_displaced_partial_sighting_loses_like_a_full_one(truth, shift):
    """One centre rule for full and partial sightings (perception.tread_pairs.centre_fits):
    a sighting 8 cm narrower (a partial view: its centre 4 cm off) is allowed 8 cm plus
    half the 8 cm width difference across; moved 20 or 30 cm across it loses against the
    fused tread (before, the across check was skipped for partial views and the displaced
    sighting replaced the tread: 16-26 cm off). Narrow-tread completion and edge mending
    are off, so that only the replacement rule acts."""
    model = reconstruct(planes_for(truth))
    t = model.treads[4]
    moved = list(model.treads)
    moved[4] = _partial(t, 0.08, shift)
    new = dataclasses.replace(model, treads=tuple(moved))
    fused = fuse(model, new, FusionConfig(edge_tolerance=0.0, complete_narrow=False))
    # The fused tread keeps the old centre (to float precision): a partial view in place
    # confirms it, a displaced one is implausible.
    np.testing.assert_allclose(fused.treads[4].center, t.center, atol=1e-12)
    # With position consistency off, the displaced sightings replace the tread.
    off = FusionConfig(edge_tolerance=0.0, complete_narrow=False, neighbour_tolerance=0.0)
    dist = np.linalg.norm(fuse(model, new, off).treads[4].center[:2] - t.center[:2])
    if shift > 0:
        assert dist > shift - 0.05, dist  # 4 cm of the move is the cut's half width


def test_centre_fits_allows_half_the_width_difference_across(truth):
    """The shared rule: along within the tolerance of the going; across within the
    tolerance plus half the pair's width difference [m]."""
    from perception.tread_pairs import across_allowance, centre_fits, pair_offsets

    a, b = truth.treads[3], truth.treads[4]
    going, _ = pair_offsets(a, b)
    narrow = _partial(b, 0.12, 0.0)  # 6 cm off the walking line, allowed 8 + 6 cm
    assert across_allowance(a, narrow, 0.08) == pytest.approx(0.14, abs=1e-9)
    assert centre_fits(a, narrow, going, 0.08)
    assert centre_fits(a, _partial(b, 0.12, -0.07), going, 0.08)  # 13 cm off
    assert not centre_fits(a, _partial(b, 0.12, -0.09), going, 0.08)  # 15 cm off
    assert not centre_fits(a, _partial(b, 0.0, 0.09), going, 0.08)  # full width, 9 cm
    assert not centre_fits(a, b, going + 0.09, 0.08)  # along: no width allowance


def test_partial_landing_view_does_not_demote_landing(truth):
    model = reconstruct(planes_for(truth))
    land = model.landing
    as_tread = dataclasses.replace(land, is_landing=False, depth=0.25)
    later = dataclasses.replace(model, treads=model.treads + (as_tread,), landing=None)
    fused = fuse(model, later)
    assert fused.landing is not None and fused.landing.depth == pytest.approx(land.depth)
    assert len(fused.treads) == len(truth.treads)


def test_new_landing_drops_false_steps_above_it(truth):
    model = reconstruct(planes_for(truth))
    top = model.landing
    ghost = dataclasses.replace(
        model.treads[0], center=top.center + np.array([0.0, 0.0, 0.12]), is_landing=False
    )
    old = dataclasses.replace(model, treads=model.treads + (ghost,), landing=None)
    fused = fuse(old, model)
    assert fused.landing is not None
    assert all(t.height < fused.landing.height for t in fused.treads)
    assert [t.index for t in fused.surfaces] == list(range(len(truth.surfaces)))


def test_consistency_tolerances(truth):
    t = truth.treads[1]
    assert consistent(t, dataclasses.replace(t, yaw=t.yaw + math.radians(5)))
    assert not consistent(t, dataclasses.replace(t, yaw=t.yaw + math.radians(15)))
    shift = np.array([0.15, 0.0, 0.0])  # more than half a going: another surface
    assert not consistent(
        t, dataclasses.replace(t, center=t.center + shift, polygon=t.polygon + shift)
    )


def test_partial_view_is_consistent(truth):
    """The front 40 % of a tread seen first, the whole tread later: the same step."""
    full = truth.treads[5]
    u = np.array([math.cos(full.yaw), math.sin(full.yaw), 0.0])
    poly = full.polygon.copy()
    rel = (poly - full.center) @ u
    poly[rel > 0] -= np.outer(rel[rel > 0] + 0.1 * full.depth, u)  # cut at 40 % depth
    part = dataclasses.replace(
        full,
        polygon=poly,
        depth=0.4 * full.depth,
        center=full.center - 0.3 * full.depth * u,
        confidence=0.5,
    )
    assert containment(part, full) == pytest.approx(1.0)
    assert consistent(part, full)
    old = dataclasses.replace(truth, treads=truth.treads[:5] + (part,), landing=None)
    new = dataclasses.replace(
        truth, treads=tuple(dataclasses.replace(t, confidence=0.8) for t in truth.treads)
    )
    fused = fuse(old, new)
    assert fused.treads[5].confidence == pytest.approx(1 - 0.5 * 0.2)
    np.testing.assert_allclose(fused.treads[5].depth, full.depth)


def test_partial_view_after_full_keeps_geometry(truth):
    """The whole tread first, then only its front 40 %: confirmed, not shrunk."""
    full = truth.treads[5]
    u = np.array([math.cos(full.yaw), math.sin(full.yaw), 0.0])
    poly = full.polygon.copy()
    rel = (poly - full.center) @ u
    poly[rel > 0] -= np.outer(rel[rel > 0] + 0.1 * full.depth, u)
    part = dataclasses.replace(
        full, polygon=poly, depth=0.4 * full.depth, center=full.center - 0.3 * full.depth * u
    )
    old = dataclasses.replace(
        truth, treads=tuple(dataclasses.replace(t, confidence=0.6) for t in truth.treads)
    )
    new = dataclasses.replace(truth, treads=(dataclasses.replace(part, confidence=0.5),))
    fused = fuse(old, new)
    t5 = fused.treads[5]
    np.testing.assert_allclose(t5.depth, full.depth)
    np.testing.assert_allclose(t5.polygon, full.polygon)
    assert t5.confidence == pytest.approx(1 - 0.4 * 0.5)


@pytest.mark.parametrize(
    "field,value",
    [
        ("level_fraction", 0.7),
        ("position_tolerance", 0.0),
        ("yaw_tolerance_deg", 0),
        ("min_containment", 0.0),
        ("partial_area_fraction", 1.5),
        ("misfit_factor", 1.5),
        ("rebuild_depth_slack", -0.01),
    ],
)
def test_config_validation(field, value):
    with pytest.raises(ConfigError, match=field):
        FusionConfig(**{field: value})


@pytest.mark.slow
def test_three_simulated_scans_fuse_to_the_whole_flight():
    """Noise-free lidar sweeps of the MuJoCo scene from the start pose and two poses
    further up (robot floating, gravity off), scan-line planes, fused: every tread and the
    landing, at the true heights."""
    mujoco = pytest.importorskip("mujoco")
    from models.scene import SceneSpec, compile_scene
    from perception.metrics import stair_errors
    from perception.planes import get_segmenter
    from sim.lidar import LidarConfig, LidarNoiseConfig, run_sweep, stepping_advance

    spec = SceneSpec()
    model = compile_scene(spec)
    model.opt.gravity[:] = 0
    cfg = LidarConfig(noise=LidarNoiseConfig.off())
    fused = None
    for k, (dx, dz) in enumerate([(0.0, 0.0), (0.56, 0.24), (0.98, 0.48)]):
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("start").id)
        data.qpos[0] += dx
        data.qpos[2] += dz
        mujoco.mj_forward(model, data)
        sweep = run_sweep(model, data, cfg, np.random.default_rng(k), stepping_advance(model, data))
        cloud = sweep.to_cloud()
        viewpoint = np.nanmean(cloud.origins[cloud.valid], axis=0)
        planes = get_segmenter("scanline")(cloud).planes
        fused = fuse(fused, reconstruct(planes, viewpoint=viewpoint))
    from models.staircase import ground_truth

    truth = ground_truth(spec.stairs)
    r = stair_errors(fused, truth)
    assert r["steps_found"] == len(truth.surfaces) and r["false_steps"] == 0
    assert r["height_cm"][0] < 0.1  # exact ranges: heights to 1 mm
    assert r["depth_cm"][0] < 3.0 and r["width_cm"][0] < 3.0
    assert fused.landing is not None and fused.extra["scans"] == 3


def test_tread_wider_than_both_neighbours_is_rebuilt_from_their_edges(truth):
    """A tread outline merged 15 cm past its left end (e.g. with points of the next
    surface) is rebuilt between its neighbours' shared edges."""
    model = reconstruct(planes_for(truth))
    t = model.treads[5]
    left = np.array([-math.sin(t.yaw), math.cos(t.yaw), 0.0])
    poly = t.polygon.copy()
    poly[2:] += 0.15 * left  # the left-back and left-front corners
    wide = dataclasses.replace(
        t, polygon=poly, width=t.width + 0.15, center=t.center + 0.075 * left
    )
    treads = list(model.treads)
    treads[5] = wide
    fused = fuse(None, dataclasses.replace(model, treads=tuple(treads)))
    got, ref = fused.treads[5], truth.treads[5]
    # Rebuilt width and centre within 1 cm of the truth [m].
    np.testing.assert_allclose(got.width, ref.width, atol=0.01)
    np.testing.assert_allclose(got.center[:2], ref.center[:2], atol=0.01)
    off = FusionConfig(complete_narrow=False, edge_tolerance=0.0)
    np.testing.assert_allclose(
        fuse(None, dataclasses.replace(model, treads=tuple(treads)), off).treads[5].width,
        t.width + 0.15,
    )


def test_shared_edge_disagreement_is_mended_by_the_odd_width(truth):
    """Tread 4's front edge shifted 8 cm sideways and 3 cm shorter (width 3 cm below the
    others): it takes tread 3's back edge, and tread 3 keeps its geometry."""
    model = reconstruct(planes_for(truth))
    t = model.treads[4]
    along = t.polygon[3] - t.polygon[0]
    along /= np.linalg.norm(along)
    poly = t.polygon.copy()
    poly[0] += 0.11 * along  # right-front corner 11 cm to the left
    poly[3] += 0.08 * along  # left-front corner 8 cm to the left
    cut = dataclasses.replace(t, polygon=poly, width=t.width - 0.03)
    treads = list(model.treads)
    treads[4] = cut
    odd = dataclasses.replace(model, treads=tuple(treads))
    fused = fuse(None, odd)
    # Mended outline within 1 mm of the intact one; tread 3 untouched [m].
    np.testing.assert_allclose(fused.treads[4].polygon[:, :2], t.polygon[:, :2], atol=1e-3)
    np.testing.assert_allclose(fused.treads[3].polygon, model.treads[3].polygon)
    off = fuse(None, odd, FusionConfig(edge_tolerance=0.0))
    np.testing.assert_allclose(off.treads[4].polygon, poly)


def test_steps_above_a_fused_landing_demote_it(truth):
    """A partial view called tread 6 the landing; a later scan sees 6 and 7 as treads."""
    full = reconstruct(planes_for(truth))
    old = dataclasses.replace(
        full,
        treads=full.treads[:6],
        landing=dataclasses.replace(full.treads[6], is_landing=True),
    )
    new = dataclasses.replace(full, treads=full.treads[6:8], landing=None)
    fused = fuse(old, new)
    assert fused.landing is None
    assert len(fused.treads) == 8
    np.testing.assert_allclose(fused.treads[7].center, full.treads[7].center)


def test_irregular_depth_between_regular_neighbours_is_rebuilt(truth):
    """A tread whose outline runs 17 cm into the next one (depth 0.45 m, as a demoted
    landing's hull did in a seed-0 run), with any outline, is rebuilt between its
    neighbours' shared edges: depth back to the true going within 1 mm."""
    model = reconstruct(planes_for(truth))
    t = model.treads[4]
    u = np.array([np.cos(t.yaw), np.sin(t.yaw), 0.0])
    poly = t.polygon.copy()
    poly[[1, 2]] += 0.17 * u  # back edge 17 cm forward
    hull = np.concatenate([poly, poly[2:3] - 0.05 * u])  # a 5-vertex outline
    treads = list(model.treads)
    treads[4] = dataclasses.replace(t, polygon=hull, depth=t.depth + 0.17)
    fused = fuse(None, dataclasses.replace(model, treads=tuple(treads)))
    np.testing.assert_allclose(fused.treads[4].depth, truth.treads[4].depth, atol=1e-3)
    np.testing.assert_allclose(fused.treads[4].center, truth.treads[4].center, atol=1e-3)
    off = FusionConfig(complete_narrow=False)
    assert fuse(None, dataclasses.replace(model, treads=tuple(treads)), off).treads[4].depth > 0.4


def _narrow(t, cut):
    """Tread ``t`` without ``cut`` [m] of its left end (outline, width and centre)."""
    return _partial(t, cut, 0.0)


def test_unsighted_tread_is_not_reshaped_by_its_neighbours(truth):
    """Issue #5: a narrow tread at the top of scan 1 (no upper neighbour, so not rebuilt)
    is not re-shaped by its neighbours when scan 2 sees only the treads above it; a scan
    that sees it again may rebuild it."""
    full = reconstruct(planes_for(truth))
    treads = list(full.treads)
    treads[5] = _narrow(treads[5], 0.2)
    first = dataclasses.replace(full, treads=tuple(treads[:6]), landing=None)
    second = dataclasses.replace(full, treads=tuple(full.treads[6:8]), landing=None)
    after1 = fuse(None, first)  # tread 5's front edge mended to tread 4's back edge
    fused = fuse(after1, second)
    # Tread 5 keeps scan 1's outline exactly (to float precision) [m]: its cut back edge
    # is not mended to tread 6's front edge without a new sighting of it.
    np.testing.assert_allclose(fused.treads[5].polygon, after1.treads[5].polygon, atol=1e-12)
    assert fused.treads[5].confidence == pytest.approx(after1.treads[5].confidence)
    # Seen again (still narrow), now between two neighbours: rebuilt to the full width
    # (1 cm [m]) and on the neighbours' walking line (centre within 1 cm of the truth [m]).
    third = dataclasses.replace(full, treads=(treads[5],), landing=None)
    again = fuse(fused, third)
    np.testing.assert_allclose(again.treads[5].width, truth.treads[5].width, atol=0.01)
    np.testing.assert_allclose(again.treads[5].center[:2], truth.treads[5].center[:2], atol=0.01)


def test_rebuilt_tread_is_never_more_confident_than_its_sightings(truth):
    """A tread rebuilt from its neighbours' edges takes the lowest confidence among its own
    sighting and the neighbours' (here the lower neighbour's 0.3)."""
    model = reconstruct(planes_for(truth))
    treads = list(model.treads)
    treads[4] = dataclasses.replace(treads[4], confidence=0.3)
    treads[5] = _narrow(treads[5], 0.2)
    fused = fuse(None, dataclasses.replace(model, treads=tuple(treads)))
    assert fused.treads[5].width > treads[5].width + 0.1  # rebuilt
    assert fused.treads[5].confidence == pytest.approx(0.3)
    # Mending takes the lower of the pair's confidences too.
    t = model.treads[4]
    along = (t.polygon[3] - t.polygon[0]) / np.linalg.norm(t.polygon[3] - t.polygon[0])
    poly = t.polygon.copy()
    poly[0] += 0.11 * along
    poly[3] += 0.08 * along
    treads = list(model.treads)
    treads[3] = dataclasses.replace(treads[3], confidence=0.4)
    treads[4] = dataclasses.replace(t, polygon=poly, width=t.width - 0.03)
    mended = fuse(None, dataclasses.replace(model, treads=tuple(treads))).treads[4]
    np.testing.assert_allclose(mended.polygon[:, :2], t.polygon[:, :2], atol=1e-3)
    assert mended.confidence == pytest.approx(0.4)


def test_sighted_tread_that_fits_no_neighbour_loses_confidence(truth):
    """With ``misfit_factor`` 0.5, a tread seen 15 cm across from where both neighbours put
    it gets its confidence halved (so the mission rescans it); its neighbours, which fit
    their other neighbours, keep theirs. The default (1) leaves it."""
    model = reconstruct(planes_for(truth))
    t = model.treads[4]
    left = np.array([-math.sin(t.yaw), math.cos(t.yaw), 0.0])
    treads = list(model.treads)
    treads[4] = dataclasses.replace(
        t, center=t.center + 0.15 * left, polygon=t.polygon + 0.15 * left
    )
    cfg = FusionConfig(edge_tolerance=0.0, complete_narrow=False, misfit_factor=0.5)
    odd = dataclasses.replace(model, treads=tuple(treads))
    fused = fuse(None, odd, cfg)
    assert fused.treads[4].confidence == pytest.approx(0.5 * t.confidence)
    default = fuse(None, odd, dataclasses.replace(cfg, misfit_factor=1.0))
    assert default.treads[4].confidence == pytest.approx(t.confidence)
    for k in (3, 5):
        assert fused.treads[k].confidence == pytest.approx(model.treads[k].confidence)
    # A tread kept from an earlier scan is not doubted again (no compounding).
    later = dataclasses.replace(model, treads=model.treads[7:], landing=model.landing)
    assert fuse(fused, later, cfg).treads[4].confidence == pytest.approx(0.5 * t.confidence)


def test_tread_rebuilt_from_edges_drops_a_width_prior(truth):
    """A tread whose width was the flight-width prior (``width_seen`` set) and is rebuilt
    from edges has a measured width again: ``width_seen`` is cleared, not carried over."""
    t = dataclasses.replace(truth.treads[2], width_seen=0.5)
    p = np.asarray(t.polygon, float)
    rebuilt = from_edges(t, p[0], p[3], p[1], p[2])
    assert rebuilt is not None and rebuilt.width_seen is None
    np.testing.assert_allclose(rebuilt.width, truth.treads[2].width, atol=1e-9)


def test_mend_that_takes_the_depth_from_the_median_is_refused(truth):
    """Issue #5 (a lidar mission fell after such a mend): tread 4's front edge cut as in
    the test above, and tread 3's back edge 3 cm up the ascent. Taking it would leave tread
    4 3 cm shallower than the median (within ``depth_regularity``, 15 %), further from it
    than its own depth, so tread 4 keeps its outline."""
    model = reconstruct(planes_for(truth))
    t, s = model.treads[4], model.treads[3]
    along = (t.polygon[3] - t.polygon[0]) / np.linalg.norm(t.polygon[3] - t.polygon[0])
    poly = t.polygon.copy()
    poly[0] += 0.11 * along
    poly[3] += 0.08 * along
    back = s.polygon.copy()
    back[[1, 2]] += 0.03 * np.array([np.cos(s.yaw), np.sin(s.yaw), 0.0])
    treads = list(model.treads)
    treads[3] = dataclasses.replace(s, polygon=back)
    treads[4] = dataclasses.replace(t, polygon=poly, width=t.width - 0.03)
    fused = fuse(None, dataclasses.replace(model, treads=tuple(treads)))
    np.testing.assert_allclose(fused.treads[4].polygon, poly)
    assert fused.treads[4].depth == pytest.approx(t.depth)


def test_wide_tread_is_not_rebuilt_away_from_the_median_depth(truth):
    """Issue #5 (review of a seed-0 mission: a too-wide tread rebuilt 3.6 cm too deep): a
    tread 15 cm too wide but of the right depth, whose lower neighbour's back edge lies 3 cm
    up the ascent, keeps its own outline, since the rebuild would leave it 3 cm shallower
    than the median (more than ``rebuild_depth_slack``, 5 mm); with a slack of 4 cm it is
    rebuilt, 3 cm shallower (within 3 mm [m]: the rebuilt ascent is the bisector of the
    two edges' normals, which on this winder moves the depth by 1.5 mm)."""
    model = reconstruct(planes_for(truth))
    t, s = model.treads[5], model.treads[4]
    left = np.array([-math.sin(t.yaw), math.cos(t.yaw), 0.0])
    poly = t.polygon.copy()
    poly[2:] += 0.15 * left
    wide = dataclasses.replace(
        t, polygon=poly, width=t.width + 0.15, center=t.center + 0.075 * left
    )
    back = s.polygon.copy()
    back[[1, 2]] += 0.03 * np.array([np.cos(s.yaw), np.sin(s.yaw), 0.0])
    treads = list(model.treads)
    treads[4] = dataclasses.replace(s, polygon=back)
    treads[5] = wide
    odd = dataclasses.replace(model, treads=tuple(treads))
    np.testing.assert_allclose(fuse(None, odd).treads[5].polygon, poly)
    loose = fuse(None, odd, FusionConfig(rebuild_depth_slack=0.04)).treads[5]
    np.testing.assert_allclose(loose.depth, t.depth - 0.03, atol=3e-3)
