"""Riser choice by the crease of the tread pair, for the stair model.

A helper of stage 3 of the reconstruction of Oßwald et al. 2011, Sec. VI-B
(:mod:`perception.stairs_edges`: a vertical plane is a riser when its top lies at a
tread's height and its bottom not below the level under it; the tread's edge is where
the riser meets it). The paper gives no threshold for choosing among several risers
that pass these tests; ours (issue #5, ``StairConfig.riser_crease_deg``, 3 deg):

Of the risers passing the tests, the widest won, even when turned away from the tread
pair's crease (stereo two-point, seed 0: a piece 8 deg off the crease beat one 3 deg off
by 2 cm of width; the two treads' edges moved by 4 cm). Now the angle in xy between each
riser's normal and the crease normal (the normals of the facing straight sides of the
tread's and of the lower tread's outlines, :func:`crease_angle`) is taken; risers more
than ``riser_crease_deg`` further from it than the best one are dropped, and the widest
of the rest wins.

Tried and not kept: cutting each riser's polygon to the height slab of its
quantile-clipped inliers (so that a few stray points cannot set its foot below the level
under it). It helped two-point's depth row averaged over segmenter seeds, but in the
closed-loop campaign seeds 1, 2 and 4 stopped and seed 3 fell (all reached the top
without it).

The top tread's back riser (ours, issue #5): the paper bounds a tread by the lines where
its plane meets its own riser and the next step's riser. The top tread of a chain has no
next tread in the chain (that step's tread out of view or not segmented), but its riser
may well be seen; before, the back edge then came from the outline, whose far side is
where the scan stopped, not an edge (lidar two-point, seeds 0-9: 15 such treads, mean
depth error 3.29 cm, a quarter of the depth row). :func:`top_back_riser` takes as the top
tread's back riser a vertical plane passing the riser tests one median rise above it:
its bottom not below the tread (``riser_top_tolerance``), its line within
``riser_max_distance`` of the outline, the tread and the tread below it (for a lone
tread the viewpoint) in front of it, facing the ascent within ``edge_search_deg``; the
widest wins. That riser sets the back line only; the line's extent (the back corners, the
width) comes from the tread's outline, not from the riser's ends as for the other treads
(:func:`perception.stairs_treads.tread_record`): the riser belongs to the next step, whose
tread is not in the chain to check them. In the lidar mission of seed 0 (scan 2) its
bottom ran 5 cm past the true outer corner and the top tread came out 0.968 m wide (truth
0.90, its outline's extent 0.899); fusion then kept that outline over the next scan's
narrower one and rebuilt it as too wide between its neighbours' edges, 0.316 m deep (truth
0.280).

Conventions: world z up; lines ``n . q = c`` in xy with unit ``n`` [m].
"""

from __future__ import annotations

import math

from perception.stairs_config import StairConfig
from perception.stairs_edge_kernels import line_offsets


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


def top_back_riser(top, ref, candidates: list, cfg: StairConfig):
    """The back riser of the chain's top tread (module docstring), or None.

    Args:
        top: The top tread (:class:`perception.stairs_outline.Level`).
        ref: A point in front of the step, xy [m]: the centroid of the tread below, or for
            a lone tread the viewpoint; None gives None.
        candidates: :class:`perception.stairs_edges.Riser` s whose top lies one rise above
            ``top`` (``make_risers`` with that height).
        cfg: Thresholds.
    """
    if ref is None or not candidates:
        return None
    ax, ay = top.cxy[0] - ref[0], top.cxy[1] - ref[1]
    norm = math.hypot(ax, ay)
    if norm == 0.0:
        return None
    ax, ay = ax / norm, ay / norm
    cos_search = math.cos(math.radians(cfg.edge_search_deg))
    best, best_w = None, 0.0
    for r in candidates:
        if r.reaches_below(top.z - cfg.riser_top_tolerance, cfg.min_riser_width):
            continue
        (nx, ny), c = r.n_xy, r.c_xy
        if abs(nx * ax + ny * ay) < cos_search:
            continue
        near, side = line_offsets(top.poly, nx, ny, c)
        if near > cfg.riser_max_distance or abs(side) < cfg.edge_band:
            continue
        if (nx * ref[0] + ny * ref[1] - c) * side < 0:
            continue  # the tread and the step below it on different sides
        if (nx * ax + ny * ay) * side > 0:
            continue  # the tread lies past the riser along the ascent: not its back riser
        if r.width > best_w:  # the widest, the first of equal widths
            best, best_w = r, r.width
    return best


__all__ = ["crease_angle", "top_back_riser"]
