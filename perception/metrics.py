"""Stair model vs ground truth: the error rows of Table I of Oßwald et al. 2011.

Oßwald, Gutmann, Hornung and Bennewitz, "From 3D Point Clouds to Climbing Stairs: A
Comparison of Plane Segmentation Approaches for Humanoids", Humanoids 2011, Sec. VII,
Table I, report for each segmentation method the mean and standard deviation of the
absolute step height, width and depth errors [cm], of the angle between planes that
should be parallel [deg], of the deviation from 90 deg between planes that should be
perpendicular [deg], and the runtime; :data:`TABLE_I` holds the paper's values.

What we compute (and how it maps to the paper):

- Matching: every estimated surface (treads and landing) is matched one-to-one to the
  true surface closest in height, among those within ``match_height`` [m] in height and
  ``match_xy`` [m] in xy (distance from the estimated centre to the true outline).
  Unmatched estimates are ``false_steps``; ``steps_found`` counts matched true surfaces
  (landing included); ``steps_visible`` is the number of true surfaces the caller says
  were in view (None when not given).
- ``height_cm``: |height error| over all matched surfaces. ``width_cm``, ``depth_cm``:
  |width error| and |depth error| over matched treads (the landing excluded: its far end
  is rarely in view, and the paper measures steps).
- With the scan's points (``points``, ours): a true tread's width is observable when
  returns on it reach both of its ends across the ascent (within ``END_TOLERANCE``,
  5 cm); ``width_cm_observable`` is the width error over the matched treads whose width
  was observable, ``width_unobservable`` counts the others (an end out of view: no
  method can measure that width from this scan). ``width_cm`` keeps all treads.
- From the model alone (no planes): ``parallel_deg`` pools, per matched tread, the tilt of
  the plane through the estimated outline against the true tread plane (horizontal) and
  the yaw error (estimated riser direction against the true riser direction);
  ``perpendicular_deg`` is the deviation from 90 deg between the estimated tread plane and
  its riser, taken as the vertical plane through the outline's front edge.
- With the segmented planes (:func:`plane_angle_errors`), as in the paper:
  ``parallel_deg`` pools the angle of each tread's supporting plane to the horizontal and
  the angle between consecutive risers minus the angle between the model's front edges
  (the turn; 0 on straight flights); ``perpendicular_deg`` is
  |angle(tread plane, its riser plane) - 90|.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from models.geometry import StairModel, Tread, polygon_signed_area, wrap_angle
from perception.planes.base import Plane

TABLE_I: dict[str, dict[str, tuple[float, float] | float]] = {
    "scanline": {
        "height_cm": (0.42, 0.31),
        "width_cm": (3.40, 1.95),
        "depth_cm": (1.17, 0.67),
        "parallel_deg": (2.22, 2.17),
        "perpendicular_deg": (4.97, 2.13),
        "runtime_s": 0.025,
    },
    "two_point": {
        "height_cm": (0.68, 0.54),
        "width_cm": (2.25, 1.97),
        "depth_cm": (0.90, 0.61),
        "parallel_deg": (1.14, 1.13),
        "perpendicular_deg": (3.12, 1.47),
        "runtime_s": 3.1,
    },
}
"""Oßwald et al. 2011, Table I: (mean, std) per error row for scan-line grouping and
two-point random sampling; ``runtime_s`` is the segmentation time per scan [s]."""

ERROR_KEYS = ("height_cm", "width_cm", "depth_cm", "parallel_deg", "perpendicular_deg")

END_TOLERANCE = 0.05
"""Returns this close to a tread's end (across the ascent) see that end [m] (ours)."""
ON_TREAD_HEIGHT = 0.02
"""Returns within this of a true tread's height, inside its outline, are on it [m] (ours)."""


def width_observable(tread: Tread, points: np.ndarray) -> bool:
    """Whether ``points`` (N, 3) [m] on the true ``tread`` reach both its ends across the
    ascent (within :data:`END_TOLERANCE`), so that its width could be measured."""
    pts = np.asarray(points, float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    near = pts[np.abs(pts[:, 2] - tread.height) <= ON_TREAD_HEIGHT]
    if len(near) == 0:
        return False
    poly = np.asarray(tread.polygon, float)[:, :2]
    e = np.roll(poly, -1, axis=0) - poly
    rel = near[:, None, :2] - poly[None]
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    area = polygon_signed_area(poly)
    inside = np.all(np.sign(area) * cross >= 0, axis=1)
    if not inside.any():
        return False
    w = np.array([-math.sin(tread.yaw), math.cos(tread.yaw)])
    s, ends = near[inside, :2] @ w, poly @ w
    return bool(s.min() <= ends.min() + END_TOLERANCE and s.max() >= ends.max() - END_TOLERANCE)


def _stats(values: list[float]) -> list[float]:
    """[mean, std] (population std), NaNs for no values."""
    if not values:
        return [math.nan, math.nan]
    a = np.asarray(values, float)
    return [float(a.mean()), float(a.std())]


def _xy_distance_to_polygon(p: np.ndarray, poly: np.ndarray) -> float:
    """Distance [m] in xy from a point to a convex polygon (0 inside)."""
    poly = np.asarray(poly, float)[:, :2]
    q = np.asarray(p, float)[:2]
    e = np.roll(poly, -1, axis=0) - poly
    rel = q - poly
    cross = e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0]
    area = polygon_signed_area(poly)
    if np.all(np.sign(area) * cross >= 0):
        return 0.0
    t = np.clip(np.sum(rel * e, axis=1) / np.maximum(np.sum(e * e, axis=1), 1e-18), 0, 1)
    return float(np.min(np.linalg.norm(rel - t[:, None] * e, axis=1)))


def match_surfaces(
    estimated: StairModel,
    truth: StairModel,
    *,
    match_height: float | None = None,
    match_xy: float = 0.15,
) -> list[tuple[Tread, Tread]]:
    """One-to-one (estimated, true) pairs, greedily by height difference.

    Args:
        estimated: Perceived model.
        truth: Ground-truth model.
        match_height: Largest height difference of a pair [m]; default half the smallest
            true rise.
        match_xy: Largest xy distance from the estimated centre to the true outline [m].
    """
    est, tru = list(estimated.surfaces), list(truth.surfaces)
    if match_height is None:
        rises = [t.rise for t in tru if math.isfinite(t.rise) and t.rise > 0]
        match_height = 0.5 * min(rises) if rises else 0.05
    cands = []
    for i, e in enumerate(est):
        for j, t in enumerate(tru):
            dz = abs(e.height - t.height)
            if dz <= match_height and _xy_distance_to_polygon(e.center, t.polygon) <= match_xy:
                cands.append((dz, i, j))
    pairs, used_e, used_t = [], set(), set()
    for _, i, j in sorted(cands):
        if i not in used_e and j not in used_t:
            used_e.add(i)
            used_t.add(j)
            pairs.append((est[i], tru[j]))
    return pairs


def _outline_normal(t: Tread) -> np.ndarray:
    """Upward unit normal of the plane through a tread's outline vertices."""
    pts = np.asarray(t.polygon, float)
    if len(pts) < 3:
        return np.array([0.0, 0.0, 1.0])
    c = pts - pts.mean(axis=0)
    n = np.linalg.eigh(c.T @ c)[1][:, 0]
    return n if n[2] >= 0 else -n


def _front_normal(t: Tread) -> np.ndarray:
    """Horizontal outward unit normal of the outline edge facing against the ascent."""
    poly = np.asarray(t.polygon, float)[:, :2]
    e = np.roll(poly, -1, axis=0) - poly
    if polygon_signed_area(poly) < 0:
        e = -e
    length = np.maximum(np.linalg.norm(e, axis=1), 1e-12)
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / length[:, None]
    u = np.array([math.cos(t.yaw), math.sin(t.yaw)])
    k = int(np.argmin(n @ u))
    return np.array([n[k, 0], n[k, 1], 0.0])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions (sign-free, as between planes) [deg]."""
    c = abs(float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(c, 1.0)))


def plane_angle_errors(
    planes: list[Plane],
    model: StairModel,
    *,
    height_tolerance: float = 0.03,
    riser_distance: float = 0.10,
) -> dict[str, list[float]]:
    """Parallel and perpendicular angle errors of the planes supporting a model's treads.

    For each tread: its supporting plane is the largest horizontal plane (normal within
    15 deg of z) whose centroid lies within ``height_tolerance`` [m] of the tread's height
    and inside its outline (grown by ``riser_distance``); its riser the vertical plane
    with the most inliers (normal within 15 deg of horizontal, within 20 deg of the front
    edge's normal) whose top is within ``2 * height_tolerance`` of the height, whose line
    passes within ``riser_distance`` [m] of the front edge's midpoint and whose centroid
    lies along the front edge, not beyond its ends by more than ``riser_distance`` (a
    winder's front edge points at the newel: its line also meets the far side of the
    newel post).

    Returns:
        ``{"parallel_deg": [mean, std], "perpendicular_deg": [mean, std]}``.
    """
    horizontal = [p for p in planes if abs(p.normal[2]) >= math.cos(math.radians(15.0))]
    vertical = [p for p in planes if abs(p.normal[2]) <= math.sin(math.radians(15.0))]
    parallel, perpendicular = [], []
    prev_riser, prev_front = None, None
    for t in model.surfaces:
        support = [
            p
            for p in horizontal
            if abs(p.centroid[2] - t.height) <= height_tolerance
            and _xy_distance_to_polygon(p.centroid, t.polygon) <= riser_distance
        ]
        n_front = _front_normal(t)
        outline = np.asarray(t.polygon, float)[:, :2]
        proj = outline @ n_front[:2]
        on_front = outline[proj >= proj.max() - 0.01]
        d = np.array([-n_front[1], n_front[0]])
        along = on_front @ d
        mid = (on_front[np.argmin(along)] + on_front[np.argmax(along)]) / 2  # front edge midpoint
        risers = []
        for p in vertical:
            n = np.asarray(p.normal, float)
            if _angle_deg(n, n_front) > 20.0:
                continue
            if abs(float(np.max(np.asarray(p.polygon)[:, 2])) - t.height) > 2 * height_tolerance:
                continue
            nh = n[:2] / np.linalg.norm(n[:2])
            if abs(float(nh @ (mid - p.centroid[:2]))) > riser_distance:
                continue
            lateral = float(p.centroid[:2] @ d)
            if not along.min() - riser_distance <= lateral <= along.max() + riser_distance:
                continue
            risers.append(p)
        tread_plane = max(support, key=lambda p: len(p.inliers)) if support else None
        riser = max(risers, key=lambda p: len(p.inliers), default=None)
        if tread_plane is not None:
            parallel.append(_angle_deg(tread_plane.normal, np.array([0.0, 0.0, 1.0])))
            if riser is not None:
                perpendicular.append(abs(90.0 - _angle_deg(tread_plane.normal, riser.normal)))
        if riser is not None and prev_riser is not None:
            turn = _angle_deg(n_front, prev_front)
            parallel.append(abs(_angle_deg(riser.normal[:2], prev_riser.normal[:2]) - turn))
        prev_riser, prev_front = riser, n_front
    return {"parallel_deg": _stats(parallel), "perpendicular_deg": _stats(perpendicular)}


def stair_errors(
    estimated: StairModel,
    truth: StairModel,
    *,
    visible: Iterable[int] | None = None,
    planes: list[Plane] | None = None,
    match_height: float | None = None,
    match_xy: float = 0.15,
    points: np.ndarray | None = None,
) -> dict:
    """The rows of Table I for one estimated model (see the module docstring).

    Args:
        estimated: Perceived (possibly fused) model.
        truth: Ground-truth model.
        visible: Indices of the true surfaces (treads and landing) that were in view.
        planes: The segmented planes the model came from; when given, the angle rows
            come from them (:func:`plane_angle_errors`), else from the model.
        match_height: See :func:`match_surfaces`.
        match_xy: See :func:`match_surfaces`.
        points: The scan's points (N, 3) [m], world frame; when given, also
            ``width_cm_observable`` and ``width_unobservable`` (:func:`width_observable`).

    Returns:
        ``height_cm``, ``width_cm``, ``depth_cm``, ``parallel_deg``, ``perpendicular_deg``
        as ``[mean, std]`` (NaN when nothing matched), and the counts ``steps_found``,
        ``steps_visible`` (None unless ``visible`` is given) and ``false_steps``.
    """
    pairs = match_surfaces(estimated, truth, match_height=match_height, match_xy=match_xy)
    height, width, depth, parallel, perpendicular = [], [], [], [], []
    width_seen, unseen = [], 0
    for e, t in pairs:
        height.append(100.0 * abs(e.height - t.height))
        if e.is_landing or t.is_landing:
            continue
        width.append(100.0 * abs(e.width - t.width))
        if points is not None:
            if width_observable(t, points):
                width_seen.append(width[-1])
            else:
                unseen += 1
        depth.append(100.0 * abs(e.depth - t.depth))
        n_e = _outline_normal(e)
        parallel.append(_angle_deg(n_e, _outline_normal(t)))
        parallel.append(abs(math.degrees(wrap_angle(e.yaw - t.yaw))))
        perpendicular.append(abs(90.0 - _angle_deg(n_e, _front_normal(e))))
    out = {
        "height_cm": _stats(height),
        "width_cm": _stats(width),
        "depth_cm": _stats(depth),
        "parallel_deg": _stats(parallel),
        "perpendicular_deg": _stats(perpendicular),
    }
    if planes is not None:
        out.update(plane_angle_errors(planes, estimated))
    if points is not None:
        out["width_cm_observable"] = _stats(width_seen)
        out["width_unobservable"] = unseen
    out["steps_found"] = len(pairs)
    out["steps_visible"] = len(set(visible)) if visible is not None else None
    out["false_steps"] = len(estimated.surfaces) - len(pairs)
    return out


__all__ = [
    "ERROR_KEYS",
    "TABLE_I",
    "match_surfaces",
    "plane_angle_errors",
    "stair_errors",
    "width_observable",
]
