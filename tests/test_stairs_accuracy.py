"""Stair-model accuracy on partial views (issue #5): the flight-width prior and the
partly seen tread whose back edge is bounded by the tread above, not by a riser."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from test_stairs import (
    TOL,
    _cut_along_ascent,
    _is_riser_of,
    clip_halfplane,
    front_edge,
    planes_from_groups,
    sample_polygon,
    sample_riser,
    spiral,
    surface_points,
)

from models.errors import ConfigError
from models.geometry import StairModel
from perception.stairs import StairConfig, reconstruct


def _cut_winder_groups(truth: StairModel, k: int, keep_to: float):
    """Every surface of ``truth`` with risers, but tread ``k`` (a winder) and both its
    risers seen only from their right end up to ``keep_to`` of the width."""
    t, nxt = truth.treads[k], truth.treads[k + 1]
    w = np.array([-math.sin(t.yaw), math.cos(t.yaw)])
    cut = _cut_along_ascent(t, 0.0, keep_to)
    s_hi = (cut @ w).max()
    groups = surface_points(truth, surfaces=[s for s in range(len(truth.surfaces)) if s != k])
    groups = [g for g in groups if not _is_riser_of(g, nxt)]
    groups.append(sample_polygon(cut, t.height, 0.02))
    for tread, z0, z1 in ((t, truth.treads[k - 1].height, t.height), (nxt, t.height, nxt.height)):
        a, b = front_edge(tread)
        right, left = (a, b) if a @ w < b @ w else (b, a)
        end = right + (left - right) * (s_hi - right @ w) / ((left - right) @ w)
        groups.append(sample_riser(right, end, z0, z1, 0.02))
    return groups


def test_cut_tread_takes_the_flight_width_and_says_so():
    """A winder with its inner 40 % out of view shows 0.54 m of the flight's 0.9 m: with
    the flight-width prior it reports the width of its fully seen neighbours (to 1 mm) and
    keeps the 0.54 m it saw in ``width_seen``; the other treads are measured (None)."""
    truth = spiral("left")
    k = 5
    planes = planes_from_groups(_cut_winder_groups(truth, k, 0.6))
    model = reconstruct(planes, StairConfig(walking_line="extents"))
    e = next(s for s in model.treads if abs(s.height - truth.treads[k].height) < 0.01)
    np.testing.assert_allclose(e.width, truth.treads[k].width, atol=TOL)
    assert e.width_seen is not None
    np.testing.assert_allclose(e.width_seen, 0.6 * truth.treads[k].width, atol=0.02)
    np.testing.assert_allclose(e.observed_width, e.width_seen, atol=0.0)
    others = [s for s in model.treads if s is not e]
    assert others and all(s.width_seen is None for s in others)
    assert all(s.observed_width == s.width for s in others)
    # The outline stays the observed one: it is not widened by the prior.
    w = np.array([-math.sin(e.yaw), math.cos(e.yaw)])
    s = np.asarray(e.polygon)[:, :2] @ w
    np.testing.assert_allclose(np.ptp(s), e.width_seen, atol=0.03)
    # The round trip through JSON keeps the flag, and old files without it still load.
    again = StairModel.from_dict(model.to_dict())
    got = next(s for s in again.treads if s.index == e.index)
    np.testing.assert_allclose(got.width_seen, e.width_seen, atol=1e-12)
    d = model.to_dict()
    assert all("width_seen" not in t for t in d["treads"] if t["index"] != e.index)


def test_without_the_prior_the_cut_tread_reports_what_it_saw():
    truth = spiral("left")
    k = 5
    planes = planes_from_groups(_cut_winder_groups(truth, k, 0.6))
    cfg = StairConfig(walking_line="extents", flight_width_prior=False)
    model = reconstruct(planes, cfg)
    e = next(s for s in model.treads if abs(s.height - truth.treads[k].height) < 0.01)
    np.testing.assert_allclose(e.width, 0.6 * truth.treads[k].width, atol=0.02)
    assert all(s.width_seen is None for s in model.surfaces)


def test_fully_seen_flight_is_not_touched_by_the_prior():
    """Exact surfaces: every width measured, the same model with and without the prior."""
    truth = spiral("right")
    planes = planes_from_groups(surface_points(truth))
    on = reconstruct(planes, StairConfig())
    off = reconstruct(planes, StairConfig(flight_width_prior=False))
    assert all(s.width_seen is None for s in on.surfaces)
    for a, b in zip(on.surfaces, off.surfaces, strict=True):
        np.testing.assert_allclose(a.width, b.width, atol=0.0)
        np.testing.assert_allclose(a.depth, b.depth, atol=0.0)


def test_partly_seen_tread_bounded_by_the_tread_above_takes_the_going():
    """A winder seen only over its back 10 cm (its front under the robot), and the riser
    above it unseen (its back edge from its outline, on the next
    tread's front edge): its front edge is put one median going in front (to 1 mm), not
    18 cm too shallow; with ``partial_back_from_outline=False`` it stays shallow."""
    truth = spiral("left")
    k = 5
    t, nxt = truth.treads[k], truth.treads[k + 1]
    nb_a, nb_b = front_edge(nxt)
    n = np.array([math.cos(t.yaw), math.sin(t.yaw)])
    c_back = max(nb_a @ n, nb_b @ n)
    strip = clip_halfplane(t.polygon[:, :2], -n, -(c_back - 0.10))
    groups = surface_points(truth, surfaces=[s for s in range(len(truth.surfaces)) if s != k])
    groups = [g for g in groups if not _is_riser_of(g, nxt)]
    groups.append(sample_polygon(strip, t.height, 0.01))
    cfg = StairConfig(walking_line="extents")
    model = reconstruct(planes_from_groups(groups), cfg)
    e = next(s for s in model.treads if abs(s.height - t.height) < 0.01)
    np.testing.assert_allclose(e.depth, t.depth, atol=TOL)  # 1 mm
    np.testing.assert_allclose(e.center[:2], t.center[:2], atol=TOL)
    old = reconstruct(
        planes_from_groups(groups), dataclasses.replace(cfg, partial_back_from_outline=False)
    )
    e = next(s for s in old.treads if abs(s.height - t.height) < 0.01)
    assert e.depth < t.depth - 0.15, e.depth


@pytest.mark.parametrize(
    "field,value",
    [
        ("flight_width_tolerance", 0.0),
        ("flight_width_tolerance", math.inf),
        ("flight_width_min_treads", 0),
        ("flight_width_min_treads", True),
        ("flight_width_prior", 1),
        ("partial_back_from_outline", "yes"),
    ],
)
def test_config_validation(field, value):
    with pytest.raises(ConfigError, match=field):
        StairConfig(**{field: value})


def test_winder_with_a_ragged_back_side_takes_the_run_turn():
    """A winder whose riser above is unseen and whose outline ends on a side turned 10 deg
    off the true back edge (a ragged far boundary of the view): its back edge becomes its
    front edge turned by the run's turn about the run's axis, so its depth on the walking
    line is the true going (to 1 mm), not the ragged side's, with ``winder_ragged_back``
    on; with it off (the default) it stays off by more than 1 cm."""
    truth = spiral("left")
    k = 5
    t, nxt = truth.treads[k], truth.treads[k + 1]
    a, b = front_edge(nxt)  # tread k's back edge
    n_b = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)
    if n_b @ np.array([math.cos(t.yaw), math.sin(t.yaw)]) < 0:
        n_b = -n_b
    rot = math.radians(10.0)
    n_r = np.array(
        [
            math.cos(rot) * n_b[0] - math.sin(rot) * n_b[1],
            math.sin(rot) * n_b[0] + math.cos(rot) * n_b[1],
        ]
    )
    m = (a + b) / 2 - 0.01 * n_b
    ragged = clip_halfplane(t.polygon[:, :2], n_r, float(n_r @ m))
    groups = surface_points(truth, surfaces=[s for s in range(len(truth.surfaces)) if s != k])
    groups = [g for g in groups if not _is_riser_of(g, nxt)]
    groups.append(sample_polygon(ragged, t.height, 0.01))
    fa, fb = front_edge(t)
    groups.append(sample_riser(fa, fb, truth.treads[k - 1].height, t.height, 0.02))
    cfg = StairConfig(walking_line="extents", winder_ragged_back=True)
    model = reconstruct(planes_from_groups(groups), cfg)
    e = next(s for s in model.treads if abs(s.height - t.height) < 0.01)
    np.testing.assert_allclose(e.depth, t.depth, atol=TOL)  # 1 mm
    np.testing.assert_allclose(e.yaw, t.yaw, atol=TOL)
    old = reconstruct(
        planes_from_groups(groups), dataclasses.replace(cfg, winder_ragged_back=False)
    )
    e = next(s for s in old.treads if abs(s.height - t.height) < 0.01)
    assert abs(e.depth - t.depth) > 0.01, e.depth


def test_vertical_risers_put_both_treads_on_one_edge():
    """Every riser's points leaning 4 deg about its mid height, its top along the ascent
    (the tilt range noise gives lidar risers): the fitted riser plane meets the tread below
    0.4 cm in front of the true edge and the tread above 0.4 cm behind it, so each depth
    between two risers is 0.8 cm short; with
    ``vertical_risers`` the riser is perpendicular to the treads through its centroid and
    every depth is the true going (to 1 mm)."""
    truth = spiral("left")
    groups = []
    lean = math.tan(math.radians(4.0))
    for g in surface_points(truth):
        if np.ptp(g[:, 2]) > 1e-6:  # a riser: its top along the ascent
            a, b = g[np.argmin(g[:, 0] + g[:, 1])], g[np.argmax(g[:, 0] + g[:, 1])]
            n = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm((b - a)[:2])
            t = next(s for s in truth.surfaces if abs(s.height - g[:, 2].max()) < 1e-6)
            if n @ np.array([math.cos(t.yaw), math.sin(t.yaw)]) < 0:
                n = -n
            zmid = 0.5 * (g[:, 2].min() + g[:, 2].max())
            g = g.copy()
            g[:, :2] += np.outer((g[:, 2] - zmid) * lean, n)
        groups.append(g)
    planes = planes_from_groups(groups)
    tilted = reconstruct(planes, StairConfig())
    upright = reconstruct(planes, StairConfig(vertical_risers=True))
    assert len(upright.treads) == len(truth.treads) == len(tilted.treads)
    for e, t in zip(upright.treads, truth.treads, strict=True):
        np.testing.assert_allclose(e.depth, t.depth, atol=TOL, err_msg=f"tread {t.index}")
    inner = [e.depth - t.depth for e, t in zip(tilted.treads, truth.treads, strict=True)][1:-1]
    np.testing.assert_allclose(inner, -0.12 * lean, atol=2e-3)  # 0.84 cm short, to 2 mm
