"""Which treads of a fused stair model the mission may plan onto (ours).

The mission (:mod:`sim.mission`) climbs only onto trusted treads. A tread is distrusted
(:func:`distrust` names why) for its fused confidence (:mod:`perception.fusion`), for a
width or depth off the other treads' medians (a partial or merged outline), or for its
position: a rise off the median rise (a missed or false step, a height error), a centre
not one median going from its neighbours' (along their mean ascent; across it, within
the tolerance plus half the width difference: :func:`perception.tread_pairs.centre_fits`;
a displaced outline: with lidar outliers or a large pose error single scans put treads 10-30 cm off,
docs/robustness.md), or an outline overlapping a neighbour's. The thresholds are fields
of :class:`sim.mission_config.MissionConfig` (``min_tread_confidence`` 0.7,
``width_tolerance`` 0.05 m, ``depth_tolerance`` 0.15, ``rise_tolerance`` 0.15,
``position_tolerance`` 0.08 m, ``max_overlap`` 0.35); the papers have no such rule
(Oßwald et al. 2011 climb every reconstructed step).

Geometry: the centre check is :func:`perception.tread_pairs.centre_fits`, the rule the
fusion uses too (``(along, across)`` of :func:`perception.tread_pairs.pair_offsets` is
``(going, 0)`` on a regular flight, straight or spiral; across it a pair may be off by
``position_tolerance`` plus half its width difference, since a partial view's centre is off
the walking line by up to half the width it misses).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from models.geometry import StairModel, Tread
from perception.tread_pairs import centre_fits, containment, pair_offsets

if TYPE_CHECKING:
    from sim.mission_config import MissionConfig


def _pair_problem(
    a: Tread, b: Tread, going: float | None, config: MissionConfig, names: tuple[str, str]
) -> tuple[str | None, str]:
    """Why the consecutive surfaces ``a`` (below) and ``b`` do not fit together.

    ``b``'s centre must fit ``a``'s by :func:`perception.tread_pairs.centre_fits` with
    ``going`` and ``position_tolerance``: within the tolerance of ``going`` along the
    pair's mean ascent, and across it within the tolerance plus half their width
    difference (a partial view's centre is off the walking line by up to half the width
    it misses).

    Returns:
        ``(offset, overlap)``: why ``b``'s centre is not one going from ``a``'s, and why
        their outlines overlap; '' for a check that passes (or is disabled). ``offset``
        is None when the centre check is not made (a landing in the pair, or no going):
        such a pair clears no tread in :func:`distrust`.
    """
    offset, overlap = None, ""
    if going is not None and config.position_tolerance > 0 and not (a.is_landing or b.is_landing):
        offset = ""
        if not centre_fits(a, b, going, config.position_tolerance):
            along, across = pair_offsets(a, b)
            offset = (
                f"{names[1]} centre {along:.3f} m along and {across:+.3f} m across from "
                f"{names[0]}'s, median going {going:.3f} m"
            )
    shared = containment(a, b)
    if config.max_overlap > 0 and shared > config.max_overlap:
        overlap = f"{names[0]} and {names[1]} outlines overlap by {100 * shared:.0f} %"
    return offset, overlap


def _levels(model: StairModel) -> tuple[np.ndarray, float]:
    """Surface heights and the median rise (tread 0's rise above the floor included) [m]."""
    heights = np.array([s.height for s in model.surfaces])
    rises = np.diff(heights)
    if model.treads and math.isfinite(model.treads[0].rise):
        rises = np.concatenate([[model.treads[0].rise], rises])
    return heights, float(np.median(rises))


def neighbour_problems(
    model: StairModel, k: int, config: MissionConfig
) -> list[tuple[str | None, str]]:
    """Position consistency of tread ``k`` with each neighbouring surface one rise away.

    One entry per pair ``(k - 1, k)`` and ``(k, k + 1)`` whose heights differ by about one
    median rise (within half of it; a larger gap means a step is missing, checked by the
    rise rule): ``(offset, overlap)`` of :func:`_pair_problem`, '' where the pair fits. The going is
    the median centre-to-centre distance of the other consecutive tread pairs (at least
    two needed, else only the overlap is checked).
    """
    surfaces = model.surfaces
    if len(surfaces) < 3:
        return []
    heights, rise = _levels(model)

    def one_rise(i: int) -> bool:
        return abs(heights[i + 1] - heights[i] - rise) <= 0.5 * rise

    goings = [
        pair_offsets(model.treads[i], model.treads[i + 1])[0]
        for i in range(len(model.treads) - 1)
        if k not in (i, i + 1) and one_rise(i)
    ]
    going = float(np.median(goings)) if len(goings) >= 2 else None
    problems = []
    for j in (k - 1, k):  # the pairs (k - 1, k) and (k, k + 1)
        if 0 <= j < len(surfaces) - 1 and one_rise(j):
            names = tuple(
                "the landing" if s.is_landing else f"tread {s.index}" for s in surfaces[j : j + 2]
            )
            problems.append(_pair_problem(surfaces[j], surfaces[j + 1], going, config, names))
    return problems


def distrust(model: StairModel, k: int, config: MissionConfig) -> str:
    """Why tread ``k`` of the fused model is not safe to plan onto, or '' (ours).

    In order: fused confidence below ``min_tread_confidence``; width (the seen one,
    :attr:`models.geometry.Tread.observed_width`, not a flight-width prior) or depth off the
    medians over the model's other treads by more than ``width_tolerance`` [m] or
    ``depth_tolerance`` (fraction; needs two other treads); then position consistency
    (needs three surfaces): the rise above the surface below (the floor for tread 0), or
    the height against the mean of the two neighbours' (when they are two rises apart),
    off by more than ``rise_tolerance`` times the median rise (building codes allow
    ~1 cm of variation between rises, fault-free fused heights are within ~0.5 cm); and
    (:func:`neighbour_problems`), against each neighbouring surface one rise away, the
    centre off the median going by more than ``position_tolerance`` [m] along the pair's
    ascent (across it: the tolerance plus half the width difference), or the outlines
    overlapping by more than ``max_overlap``. The centre check is symmetric, so its blame
    goes to a tread only when it fails with *every* neighbour it has (a good tread next
    to a displaced one still fits its other neighbour); an overlap distrusts both treads
    (either outline may be the wrong one). A tolerance of 0 disables its check. The
    landing is always trusted.
    """
    if k >= len(model.treads):
        return ""
    t = model.treads[k]
    if t.confidence < config.min_tread_confidence:
        return f"confidence {t.confidence:.2f} < {config.min_tread_confidence:.2f}"
    others = [o for i, o in enumerate(model.treads) if i != k]
    if len(others) >= 2:
        width = float(np.median([o.observed_width for o in others]))
        depth = float(np.median([o.depth for o in others]))
        if config.width_tolerance > 0 and abs(t.observed_width - width) > config.width_tolerance:
            return f"width {t.observed_width:.3f} m, the others' median {width:.3f} m"
        if config.depth_tolerance > 0 and abs(t.depth - depth) > config.depth_tolerance * depth:
            return f"depth {t.depth:.3f} m, the others' median {depth:.3f} m"
    if len(model.surfaces) < 3:
        return ""
    heights, rise = _levels(model)
    below = heights[k] - heights[k - 1] if k > 0 else t.rise
    tol = config.rise_tolerance * rise
    if config.rise_tolerance > 0 and math.isfinite(below) and abs(below - rise) > tol:
        return f"rise {below:.3f} m above the surface below, median rise {rise:.3f} m"
    if config.rise_tolerance > 0 and 0 < k < len(heights) - 1:
        # Between two neighbours one rise below and above: off their mean height (a
        # tread registered too high or low; its neighbours see half the kink each).
        lo, hi = heights[k - 1], heights[k + 1]
        if abs(hi - lo - 2 * rise) <= rise and abs(heights[k] - (lo + hi) / 2) > tol:
            off = heights[k] - (lo + hi) / 2
            return f"height {100 * off:+.1f} cm off the mean of its neighbours'"
    problems = neighbour_problems(model, k, config)
    overlaps = [o for _, o in problems if o]
    if overlaps:
        return overlaps[0]
    # Displaced: every pair whose centres were checked disagrees (one good neighbour
    # clears a tread; a pair with the landing has no centre check).
    checked = [off for off, _ in problems if off is not None]
    if checked and all(checked):
        return checked[0]
    return ""


def _safe_side(model: StairModel, k: int, config: MissionConfig) -> bool:
    """Tread ``k`` passes :func:`distrust` but for its confidence and for being narrower
    than the others (the landing, or past the treads: True)."""
    if k >= len(model.treads):
        return True
    lax = dataclasses.replace(config, min_tread_confidence=0.0, width_tolerance=0.0)
    if distrust(model, k, lax):
        return False
    others = [o.observed_width for i, o in enumerate(model.treads) if i != k]
    tol = config.width_tolerance
    return not (
        others and tol > 0 and model.treads[k].observed_width > float(np.median(others)) + tol
    )


def vouched_by_neighbours(model: StairModel, k: int, config: MissionConfig) -> bool:
    """True when tread ``k`` fails only on confidence or narrowness and fits both neighbours.

    The lidar cannot see the tread right in front of the feet, so rescanning cannot raise
    its confidence or complete a partial (narrower) view of it. Both are on the safe side
    as long as what was seen is where it should be: a narrower outline is a part of the
    real tread, and the footstep planner only places soles inside it. So when the tread
    and the one above it are not wider than the others' median by more than
    ``width_tolerance`` and pass every other check, and tread ``k`` fits the surface below
    and the one above (:func:`neighbour_problems`: two pairs, no problem; one pair for
    tread 0), its geometry is vouched for by them (ours).
    """
    if k >= len(model.treads):
        return True
    if not (_safe_side(model, k, config) and _safe_side(model, k + 1, config)):
        return False
    problems = neighbour_problems(model, k, config)
    return len(problems) == (2 if k > 0 else 1) and not any(any(p) for p in problems)


def trusted(model: StairModel, k: int, config: MissionConfig) -> bool:
    """True when tread ``k`` of the fused model is safe to plan onto (:func:`distrust`)."""
    return not distrust(model, k, config)


__all__ = ["distrust", "neighbour_problems", "pair_offsets", "trusted", "vouched_by_neighbours"]
