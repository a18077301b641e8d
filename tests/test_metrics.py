"""Table I errors (Oßwald et al. 2011) of stair models against ground truth."""

import dataclasses
import math

import numpy as np
import pytest
from test_stairs import (
    front_edge,
    planes_for,
    planes_from_groups,
    sample_riser,
    spiral,
    surface_points,
)

from models.geometry import StairModel
from models.staircase import StairSpec, ground_truth
from perception.metrics import ERROR_KEYS, TABLE_I, plane_angle_errors, stair_errors
from perception.stairs import reconstruct

KEYS = {*ERROR_KEYS, "steps_found", "steps_visible", "false_steps"}


def perturb(model: StairModel, fn) -> StairModel:
    treads = tuple(fn(k, t) for k, t in enumerate(model.treads))
    return dataclasses.replace(model, treads=treads)


@pytest.mark.parametrize(
    "truth",
    [spiral("left"), spiral("right"), ground_truth(StairSpec(num_steps=5, turn_per_step_deg=0))],
    ids=["left", "right", "straight"],
)
def test_truth_against_itself_is_zero(truth):
    r = stair_errors(truth, truth, visible=range(len(truth.surfaces)))
    assert set(r) == KEYS
    for key in ERROR_KEYS:
        np.testing.assert_allclose(r[key], [0.0, 0.0], atol=1e-9, err_msg=key)
    n = len(truth.surfaces)
    assert (r["steps_found"], r["steps_visible"], r["false_steps"]) == (n, n, 0)


def test_known_offsets():
    truth = spiral("left")
    # Heights +1 / +3 cm alternating (mean 2, std 1), width -2 cm, depth +3 cm, yaw +2 deg.
    est = perturb(
        truth,
        lambda k, t: dataclasses.replace(
            t,
            center=t.center + [0, 0, 0.01 if k % 2 == 0 else 0.03],
            polygon=t.polygon + [0, 0, 0.01 if k % 2 == 0 else 0.03],
            width=t.width - 0.02,
            depth=t.depth + 0.03,
            yaw=t.yaw + math.radians(2.0),
        ),
    )
    r = stair_errors(est, truth)
    n = len(truth.treads)
    h = [1.0 if k % 2 == 0 else 3.0 for k in range(n)] + [0.0]  # the landing is unchanged
    np.testing.assert_allclose(r["height_cm"], [np.mean(h), np.std(h)], atol=1e-9)
    np.testing.assert_allclose(r["width_cm"], [2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(r["depth_cm"], [3.0, 0.0], atol=1e-9)
    # Parallel pools tread tilt (0) and yaw error (2 deg) per tread: mean 1, std 1.
    np.testing.assert_allclose(r["parallel_deg"], [1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(r["perpendicular_deg"], [0.0, 0.0], atol=1e-9)


def test_tilted_treads():
    """Each tread pitched 3 deg about its front edge: 3 deg off parallel and off 90."""
    truth = spiral("right")

    def pitch(k, t):
        a, b = front_edge(t)
        d = (b - a) / np.linalg.norm(b - a)
        n_in = np.array([-d[1], d[0]])  # into the tread (the outline is ccw)
        poly = t.polygon.copy()
        poly[:, 2] = t.height + (poly[:, :2] - a) @ n_in * math.tan(math.radians(3.0))
        return dataclasses.replace(t, polygon=poly)

    r = stair_errors(perturb(truth, pitch), truth)
    np.testing.assert_allclose(r["perpendicular_deg"], [3.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(r["parallel_deg"], [1.5, 1.5], atol=1e-6)  # tilt 3, yaw 0


def test_missing_and_false_steps():
    truth = spiral("left")
    kept = tuple(t for t in truth.treads if t.index not in (2, 5))
    far = dataclasses.replace(truth.treads[0], center=truth.treads[0].center + [5.0, 5.0, 0])
    est = dataclasses.replace(truth, treads=kept + (far,))
    r = stair_errors(est, truth, visible={0, 1, 2, 3, 4})
    assert r["steps_found"] == len(truth.surfaces) - 2
    assert r["false_steps"] == 1
    assert r["steps_visible"] == 5


def test_nothing_matched_gives_nan():
    truth = spiral("left", num_steps=4)
    far = perturb(truth, lambda k, t: dataclasses.replace(t, center=t.center + [9.0, 0, 0]))
    far = dataclasses.replace(far, landing=None)
    r = stair_errors(far, truth)
    assert r["steps_found"] == 0 and r["false_steps"] == len(truth.treads)
    assert all(np.isnan(r[k]).all() for k in ERROR_KEYS)


def test_reconstruction_errors_small():
    truth = spiral("left")
    planes = planes_for(truth)
    r = stair_errors(reconstruct(planes), truth, planes=planes)
    for key in ERROR_KEYS:
        # Exact planes: errors below 0.1 cm / 0.1 deg (hull details, see test_stairs.TOL).
        np.testing.assert_allclose(r[key], [0.0, 0.0], atol=0.1, err_msg=key)


def test_plane_angles_of_tilted_tread_planes():
    """Tread point sets pitched 2 deg about their own centroid: 2 deg from horizontal and
    88 deg to their risers."""
    truth = spiral("left", num_steps=6)
    groups = surface_points(truth)
    a = math.radians(2.0)
    tilted = []
    for g in groups:
        if np.ptp(g[:, 2]) < 1e-9 and len(tilted) > 0:  # a tread (the floor is first)
            c = g.mean(axis=0)
            g = g.copy()
            g[:, 2] += (g[:, 0] - c[0]) * math.tan(a)
        tilted.append(g)
    planes = planes_from_groups(tilted)
    r = plane_angle_errors(planes, truth)
    n_treads = len(truth.surfaces)
    assert set(r) == {"parallel_deg", "perpendicular_deg"}
    # parallel pools tilt per tread (2 deg) and riser-vs-riser minus turn (0).
    vals = [2.0] * n_treads + [0.0] * (n_treads - 1)
    np.testing.assert_allclose(r["parallel_deg"], [np.mean(vals), np.std(vals)], atol=0.05)
    # Pitch about the y axis: a riser whose normal makes angle theta with x is off 90 deg
    # by asin(sin 2deg |cos theta|).
    expected = []
    for t in truth.surfaces:
        a0, b0 = front_edge(t)
        theta = math.atan2(b0[1] - a0[1], b0[0] - a0[0]) - math.pi / 2
        expected.append(math.degrees(math.asin(math.sin(a) * abs(math.cos(theta)))))
    np.testing.assert_allclose(
        r["perpendicular_deg"], [np.mean(expected), np.std(expected)], atol=0.01
    )


def test_riser_beyond_the_front_edge_is_not_taken():
    """A vertical plane on the line of a tread's front edge but past its end (a winder's edge
    points at the newel, whose far side lies on that line) is not that tread's riser, even
    when it is larger and turned 5 deg: the angles stay those of the true risers (0)."""
    truth = spiral("left", num_steps=6)
    groups = surface_points(truth)
    t = truth.surfaces[4]
    a0, b0 = front_edge(t)
    d = (b0 - a0) / np.linalg.norm(b0 - a0)
    start = b0 + d * 0.15  # 15 cm past the edge's end, on its line
    c, s_ = math.cos(math.radians(5.0)), math.sin(math.radians(5.0))
    d_rot = np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1]])
    decoy = sample_riser(start, start + 0.2 * d_rot, t.height - 0.5, t.height, 0.01)
    clean = plane_angle_errors(planes_from_groups(groups), truth)
    with_decoy = plane_angle_errors(planes_from_groups([*groups, decoy]), truth)
    for key in ("parallel_deg", "perpendicular_deg"):
        np.testing.assert_allclose(with_decoy[key], clean[key], atol=1e-9, err_msg=key)
        np.testing.assert_allclose(clean[key], [0.0, 0.0], atol=1e-6, err_msg=key)


def test_table_one_values():
    assert TABLE_I["scanline"]["height_cm"] == (0.42, 0.31)
    assert TABLE_I["two_point"]["perpendicular_deg"] == (3.12, 1.47)
    assert TABLE_I["scanline"]["runtime_s"] == 0.025 and TABLE_I["two_point"]["runtime_s"] == 3.1
    for row in TABLE_I.values():
        assert set(ERROR_KEYS) <= set(row)


def test_width_observable_needs_both_ends_in_view():
    """A tread's width counts as observable only when returns reach both its ends; the
    observable-width row then leaves out the tread whose end was cut off (width_cm keeps it)."""
    from perception.metrics import width_observable

    truth = spiral("left")
    pts = np.concatenate(surface_points(truth, spacing=0.02))
    for t in truth.treads:
        assert width_observable(t, pts), t.index
    k = 5
    t = truth.treads[k]
    w = np.array([-math.sin(t.yaw), math.cos(t.yaw)])
    ends = t.polygon[:, :2] @ w
    on_k = (np.abs(pts[:, 2] - t.height) < 1e-9) & (pts[:, :2] @ w > ends.max() - 0.10)
    cut = pts[~on_k]  # the last 10 cm of tread k's width out of view
    assert not width_observable(t, cut)
    est = perturb(
        truth, lambda i, s: dataclasses.replace(s, width=s.width - (0.1 if i == k else 0))
    )
    r = stair_errors(est, truth, points=cut)
    n = len(truth.treads)
    np.testing.assert_allclose(r["width_cm"], [10.0 / n, math.sqrt(100.0 / n - (10.0 / n) ** 2)])
    np.testing.assert_allclose(r["width_cm_observable"], [0.0, 0.0], atol=1e-9)
    assert r["width_unobservable"] == 1
    assert "width_cm_observable" not in stair_errors(est, truth)  # only with points
