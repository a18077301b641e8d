"""Geometry of two treads of one flight: centre offsets, the centre-fit rule, overlap (ours).

Shared by the fusion of stair models (:mod:`perception.fusion`, which keeps a plausible
tread against a displaced sighting) and by the mission's trust checks (:mod:`sim.trust`,
which refuses to plan onto a displaced tread), so that both judge a pair of treads by one
rule. The papers have no such rule (Oßwald et al. 2011, Sec. VI-B fuse by height only).

For consecutive treads the chord between their centres (on the walking line) points
along the mean of their yaws (exact for a circular walking line) and its length is the
going on the walking line, so ``(along, across)`` of :func:`pair_offsets` is
``(going, 0)`` on a regular flight, straight or spiral.

The centre-fit rule (:func:`centre_fits`): the upper tread's centre is within
``tolerance`` [m] of one ``going`` along the pair's mean ascent, and within
``tolerance`` plus half the pair's width difference across it. The allowance is there
because a partial (narrower) view is a part of the real tread whose centre is off the
walking line by up to half the width it misses; it is granted to every pair, rather than
skipping the across check for partial views, so that a partial view displaced farther
than its missing width explains is still caught (fusion skipped the check for partial
sightings before; the mission's trust checks allowed the width difference). Callers
choose ``tolerance`` (fusion: ``FusionConfig.neighbour_tolerance`` 0.08 m; trust:
``MissionConfig.position_tolerance`` 0.08 m).
"""

from __future__ import annotations

import math

import numpy as np

from models.geometry import (
    Tread,
    counter_clockwise,
    polygon_area,
    wrap_angle,
)  # re-exported (fusion)


def pair_offsets(lower: Tread, upper: Tread) -> tuple[float, float]:
    """Centre of ``upper`` relative to ``lower`` in the pair's mean ascent direction.

    Args:
        lower: The lower tread of the pair.
        upper: The upper tread (for consecutive treads, one rise above ``lower``).

    Returns:
        ``(along, across)`` [m]: along the mean of the two yaws (the chord of the walking
        line: for a circular walking line the chord between two centres points along the
        mean of their tangents) and to the left of it. For consecutive treads ``along`` is
        the going on the walking line and ``across`` is 0.
    """
    psi = lower.yaw + wrap_angle(upper.yaw - lower.yaw) / 2
    d = np.asarray(upper.center, float)[:2] - np.asarray(lower.center, float)[:2]
    c, s = math.cos(psi), math.sin(psi)
    return float(c * d[0] + s * d[1]), float(-s * d[0] + c * d[1])


def across_allowance(lower: Tread, upper: Tread, tolerance: float) -> float:
    """Largest ``|across|`` of :func:`pair_offsets` that fits: ``tolerance`` plus half the
    pair's width difference (a partial view's centre is off the walking line by up to
    half the width it misses) [m]."""
    return tolerance + abs(lower.observed_width - upper.observed_width) / 2


def centre_fits(lower: Tread, upper: Tread, going: float, tolerance: float) -> bool:
    """The centre-fit rule (module docstring): ``upper`` sits one ``going`` [m] from
    ``lower`` within ``tolerance`` [m] along the pair's mean ascent and within
    :func:`across_allowance` across it."""
    along, across = pair_offsets(lower, upper)
    return abs(along - going) <= tolerance and abs(across) <= across_allowance(
        lower, upper, tolerance
    )


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Intersection of two convex xy polygons (Sutherland-Hodgman), (K, 2) [m]."""
    clip = counter_clockwise(clip)  # the side test below needs the inside on the left
    out = [tuple(p) for p in subject]
    for a, b in zip(clip, np.roll(clip, -1, axis=0), strict=True):
        if not out:
            break
        ex, ey = b[0] - a[0], b[1] - a[1]

        def side(p, a=a, ex=ex, ey=ey):
            return ex * (p[1] - a[1]) - ey * (p[0] - a[0])

        src, out = out, []
        for i, p in enumerate(src):
            q = src[i - 1]
            sp, sq = side(p), side(q)
            if sp >= 0:
                if sq < 0:
                    t = sq / (sq - sp)
                    out.append((q[0] + t * (p[0] - q[0]), q[1] + t * (p[1] - q[1])))
                out.append(p)
            elif sq >= 0:
                t = sq / (sq - sp)
                out.append((q[0] + t * (p[0] - q[0]), q[1] + t * (p[1] - q[1])))
    return np.array(out, float).reshape(-1, 2)


def containment(a: Tread, b: Tread) -> float:
    """Fraction of the smaller outline's area (xy) inside the other outline, in [0, 1]."""
    pa, pb = np.asarray(a.polygon, float)[:, :2], np.asarray(b.polygon, float)[:, :2]
    small = min(polygon_area(pa), polygon_area(pb))
    if len(pa) < 3 or len(pb) < 3 or small <= 0:
        return 0.0
    inter = clip_convex(pa, pb)
    return min(polygon_area(inter) / small, 1.0) if len(inter) >= 3 else 0.0


__all__ = [
    "across_allowance",
    "centre_fits",
    "clip_convex",
    "containment",
    "pair_offsets",
    "polygon_area",
    "wrap_angle",
]
