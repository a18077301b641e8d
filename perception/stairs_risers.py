"""Riser robustness for the stair model: height extents by quantile, choice by the crease.

Helpers of stage 3 of the reconstruction of Oßwald et al. 2011, Sec. VI-B
(:mod:`perception.stairs_edges`: a vertical plane is a riser when its top lies at a
tread's height and its bottom not below the level under it; the tread's edge is where
the riser meets it). The paper gives no thresholds for this stage; ours (issue #5):

- **Height extents by quantile** (:func:`robust_riser_heights`): a riser's lowest and
  highest points were its polygon's, so a handful of stray points (a step's side face
  within the plane's tolerance, floor returns at a riser's foot) set them, and the
  bottom test then threw the riser out (lidar two-point, seed-0 bench frames: 14 of 1037
  points reached 8.9 cm below the level under the riser 0.96 -> 1.08 m, 3 of 602 floor
  points 8.3 cm below the one under 0.12 -> 0.24 m). As horizontal outlines are
  (:func:`perception.pipeline.robust_outline`, ``outline_quantile``, 0.02 there), the
  inliers' heights give ``lo, hi`` of a uniform spread with the same ``q`` / ``1 - q``
  quantiles, ``mid -+ e / 2`` with ``e = (z_{1-q} - z_q) / (1 - 2 q)``; the polygon is
  cut to that height slab (it only shrinks; a polygon inside the slab is kept as it is,
  e.g. the stereo segmenter's hull of the filtered depth image; rebuilding the hull
  from the full-resolution inliers made stereo widths worse).
- **Choice by the crease** (:func:`crease_angle`, ``StairConfig.riser_crease_deg``,
  3 deg): of the risers passing the tests, the widest won, even when turned away from
  the tread pair's crease (stereo two-point, seed 0: a piece 8 deg off the
  crease beat one 3 deg off by 2 cm of width; the two treads' edges moved by 4 cm). Now
  the angle in xy between each riser's normal and the crease normal (the normals of the
  facing straight sides of the tread's and of the lower tread's outlines) is taken;
  risers more than ``riser_crease_deg`` further from it than the best one are dropped,
  the widest of the rest wins.

Conventions: world z up; lines ``n . q = c`` in xy with unit ``n`` [m].
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from perception.planes.base import Plane

RISER_MAX_NZ = math.sin(math.radians(15.0))
"""Planes whose normal is at most this far from horizontal (|n_z|, 15 deg: the stair
model's ``vertical_max_tilt_deg`` default) get robust height extents."""

MIN_POINTS = 100
"""Planes with fewer inliers keep their polygon (as horizontal outlines, 100 points in
:mod:`perception.pipeline`)."""


def robust_riser_heights(plane: Plane, points: np.ndarray, quantile: float) -> Plane:
    """``plane`` with its polygon cut to the height slab of its quantile-clipped inliers.

    Args:
        plane: A segmented plane; non-vertical or small planes are returned unchanged.
        points: The cloud's points (N, 3) [m] that ``plane.inliers`` index.
        quantile: ``q`` in (0, 0.25).

    Returns:
        The plane, with a new polygon when the slab cuts it (module docstring).
    """
    if abs(float(plane.normal[2])) > RISER_MAX_NZ or len(plane.inliers) < MIN_POINTS:
        return plane
    poly = np.asarray(plane.polygon, float)
    if len(poly) < 3:
        return plane
    lo, hi = _quantiles(points[plane.inliers, 2], quantile)
    half, mid = 0.5 * (hi - lo) / (1.0 - 2.0 * quantile), 0.5 * (lo + hi)
    cut, up = poly, np.array([0.0, 0.0, 1.0])
    if poly[:, 2].min() < mid - half:
        cut = _clip(cut, up, mid - half)
    if poly[:, 2].max() > mid + half:
        cut = _clip(cut, -up, -(mid + half))
    if cut is poly or len(cut) < 3:
        return plane
    return dataclasses.replace(plane, polygon=cut)


def _quantiles(z: np.ndarray, q: float) -> tuple[float, float]:
    """The ``q`` and ``1 - q`` quantiles of ``z`` (numpy's default, linear interpolation
    between order statistics) from one partial sort (a tenth of ``numpy.quantile``'s cost
    for a few hundred values)."""
    n = len(z)
    ks = []
    for v in (q * (n - 1), (1.0 - q) * (n - 1)):
        i = int(math.floor(v))
        ks.append((i, min(i + 1, n - 1), v - i))
    part = np.partition(z, sorted({k for i, j, _ in ks for k in (i, j)}))
    return tuple(float(part[i] + (part[j] - part[i]) * g) for i, j, g in ks)


def _clip(poly: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """The convex polygon ``poly`` (K, 3) cut by the half-space ``a . p >= b``
    (Sutherland-Hodgman, vectorized; vertex order kept): per edge ``i -> i + 1``, vertex
    ``i`` when inside, then the crossing point when the edge crosses the boundary."""
    k = len(poly)
    s = poly @ a - b
    s_next = np.concatenate((s[1:], s[:1]))
    inside = s >= 0
    cross = inside != (s_next >= 0)
    t = np.divide(s, s - s_next, out=np.zeros(k), where=cross)
    both = np.empty((2 * k, 3))
    both[0::2] = poly
    both[1::2] = poly + t[:, None] * (np.concatenate((poly[1:], poly[:1])) - poly)
    keep = np.empty(2 * k, dtype=bool)
    keep[0::2], keep[1::2] = inside, cross
    return both[keep]


def crease_angle(n_xy: tuple, sides: list) -> float | None:
    """Mean angle [rad] in xy between a riser's line and the crease.

    Only the turn about the vertical counts: a riser's pitch (its fitted tilt from
    vertical, a few degrees of range noise) does not rank it (stereo normalized cuts,
    seed-0 bench frames: the widest riser pitched 9.9 deg gave the better edge than a
    narrower one pitched 4.9 deg, both within 1 deg of the crease in xy).

    Args:
        n_xy: The riser's unit horizontal normal ``(nx, ny)``, either sign.
        sides: Unit horizontal normals ``(nx, ny)`` of the outline sides facing the riser
            (the tread's front side, the lower tread's back side), or None where a tread
            has no such straight side.

    Returns:
        The mean of ``acos |n_xy . side|`` over the sides given, None without any.
    """
    angles = [
        math.acos(min(1.0, abs(n_xy[0] * s[0] + n_xy[1] * s[1]))) for s in sides if s is not None
    ]
    return sum(angles) / len(angles) if angles else None


__all__ = ["MIN_POINTS", "RISER_MAX_NZ", "crease_angle", "robust_riser_heights"]
