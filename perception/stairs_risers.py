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

Conventions: world z up; lines ``n . q = c`` in xy with unit ``n`` [m].
"""

from __future__ import annotations

import math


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


__all__ = ["crease_angle"]
