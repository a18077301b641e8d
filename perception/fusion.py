"""Fusing stair models across scans: newer steps replace older ones at the same height.

Follows Oßwald, Gutmann, Hornung and Bennewitz, "From 3D Point Clouds to Climbing Stairs",
Humanoids 2011, Sec. VI-B: the robot re-scans every few steps, and a newly extracted step
replaces a previously extracted one at the same height level; steps seen only before are
kept, since they may have left the sensor's field of view (e.g. the steps the robot
stands on). The paper gives no numbers for "same height"; we use a third of the rise.

Added here: a per-step confidence. A sighting consistent with the previous estimate
(yaw within a tolerance, and centre and size within tolerances or, for partial views,
one outline inside the other) combines as independent evidence,
``c = 1 - (1 - c_old)(1 - c_new)``; an inconsistent one restarts from the new value
times ``inconsistent_factor``. A consistent re-sighting that is only a partial view (its
outline inside the earlier one and clearly smaller in area or in width, e.g. the step under
the robot's feet or a winder cut by the edge of the view)
raises the confidence but keeps the earlier geometry (if it found more risers, its edges
are kept and widened to the earlier outline's extent); an inconsistent re-sighting that is
clearly smaller than the earlier one (a fragment at the edge of the view) does not replace
it either. And (regular going, ours) once a few treads are fused, a sighting whose depth is
far off their median, or (position consistency, ours) whose centre does not sit one median
going from the fused treads one rise below and above it (the rule of
:func:`perception.tread_pairs.centre_fits`, shared with the mission's trust checks), loses
against a plausible sighting of the same step: one scan corrupted by outliers or a pose
error cannot replace a tread that fits its neighbours. The landing comes
from the newest scan that recognised it; a later scan that sees only the front part of the
landing (so calls it a tread) does not demote it, unless that scan sees a step or a landing
above it (then the earlier "landing" was the top tread of a partial view). Finally (shared edges,
ours, :mod:`perception.fusion_edges`) a tread the newest scan saw that is clearly narrower
than both its neighbours (a partial view), clearly wider than both (a merged outline) or of
irregular depth between two regular ones is rebuilt between the lower neighbour's back edge
and the upper neighbour's front edge; and where two consecutive treads disagree on their
shared edge (midpoints more than ``edge_tolerance`` apart), the one whose copy of that
edge is shorter (by more than ``mend_width_margin``) takes the other's, if the newest
scan saw it.

Evidence (ours, issue #5): a tread no scan has just seen is never re-shaped (only kept or
replaced by a sighting); a rebuilt or mended tread is never more confident than the
sightings it is built from; and a sighted tread whose centre fits none of its neighbours
one rise away can be made to lose confidence (times ``misfit_factor``; off by default, see
there), so the mission's trust
check (:mod:`sim.trust`) rescans it before stepping onto it. The tolerances are in
:class:`perception.fusion_config.FusionConfig`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from models.geometry import StairModel, Tread
from perception.fusion_config import FusionConfig
from perception.fusion_edges import complete_narrow, mend_edges, widen
from perception.tread_pairs import centre_fits, containment, pair_offsets, wrap_angle
from perception.tread_pairs import polygon_area as _area


def consistent(old: Tread, new: Tread, config: FusionConfig | None = None) -> bool:
    """True when ``new`` re-observes ``old``: the same yaw, and either the same pose and
    size (a landing: the same pose) or one outline (a partial view) lying inside the other."""
    cfg = config if config is not None else FusionConfig()
    if abs(wrap_angle(new.yaw - old.yaw)) > math.radians(cfg.yaw_tolerance_deg):
        return False
    close = float(np.hypot(*(np.asarray(new.center)[:2] - np.asarray(old.center)[:2])))
    if close <= cfg.position_tolerance and (
        old.is_landing
        or new.is_landing
        or (
            abs(new.depth - old.depth) <= cfg.size_tolerance
            and abs(new.observed_width - old.observed_width) <= cfg.size_tolerance
        )
    ):
        return True
    return containment(old, new) >= cfg.min_containment


_MAX_RISE = 0.30  # [m]: a lone surface's rise may be its height above the floor; cap it.


def _level_tolerance(t: Tread, cfg: FusionConfig) -> float:
    rise = min(t.rise, _MAX_RISE) if math.isfinite(t.rise) else 0.0
    return max(cfg.level_fraction * rise, cfg.min_level_tolerance)


def fuse(
    previous: StairModel | None, new: StairModel, config: FusionConfig | None = None
) -> StairModel:
    """Merge a newly reconstructed model into the running one.

    Args:
        previous: The model fused so far (None for the first scan).
        new: The model from the latest scan.
        config: Tolerances; defaults to :class:`FusionConfig()`.

    Returns:
        Treads sorted by height and re-indexed from 0, the landing last (index = number
        of treads); ``source`` from ``new``; ``extra["scans"]`` counts fused scans.
    """
    cfg = config if config is not None else FusionConfig()
    if previous is None:
        surfaces = list(new.surfaces)
        return _assemble(surfaces, [True] * len(surfaces), new, scans=1, cfg=cfg)
    old = list(previous.surfaces)
    used = [False] * len(old)
    fused: list[Tread] = []
    depths = [t.depth for t in previous.treads]
    regular = cfg.depth_regularity > 0 and len(depths) >= cfg.min_regular_treads
    median = float(np.median(depths)) if regular else math.nan

    fits = _neighbour_fit(previous.treads, cfg) if regular else None

    def plausible(t: Tread) -> bool:
        if t.is_landing or not regular:
            return True
        return abs(t.depth - median) <= cfg.depth_regularity * median and (fits is None or fits(t))

    for t in new.surfaces:
        tol = _level_tolerance(t, cfg)
        best, best_dz = -1, tol
        for i, o in enumerate(old):
            dz = abs(o.height - t.height)
            if not used[i] and dz <= best_dz:
                best, best_dz = i, dz
        if best < 0:
            fused.append(t)
            continue
        o = old[best]
        used[best] = True
        if o.is_landing and any(s.height > o.height + tol for s in new.surfaces):
            # The new scan sees a step or a landing above this one: the old "landing" was
            # the top of a partial view, a tread.
            o = dataclasses.replace(o, is_landing=False)
        same = consistent(o, t, cfg)
        if o.is_landing and not t.is_landing:
            # A partial view of the landing: keep the earlier, complete landing.
            conf = 1.0 - (1.0 - o.confidence) * (1.0 - t.confidence) if same else o.confidence
            fused.append(dataclasses.replace(o, confidence=float(conf)))
            continue
        if plausible(o) != plausible(t):
            # Regular going: the implausible sighting (depth far off the others) loses its
            # geometry; a consistent one still adds evidence.
            base = o if plausible(o) else t
            conf = 1.0 - (1.0 - o.confidence) * (1.0 - t.confidence) if same else base.confidence
            fused.append(dataclasses.replace(base, confidence=float(conf)))
            continue
        if same:
            conf = 1.0 - (1.0 - o.confidence) * (1.0 - t.confidence)
            partial = (
                not t.is_landing
                and (
                    _area(t.polygon[:, :2]) < cfg.partial_area_fraction * _area(o.polygon[:, :2])
                    or t.observed_width < o.observed_width - cfg.size_tolerance
                )
                and containment(t, o) >= cfg.min_containment
            )
            base = o if partial else t  # a smaller view inside the old one confirms it
            if partial and t.confidence > o.confidence:
                # ...unless it found more risers: its edges, the old view's lateral extent.
                base = widen(t, o) or o
        elif not t.is_landing and _area(t.polygon[:, :2]) < cfg.partial_area_fraction * _area(
            o.polygon[:, :2]
        ):
            # Inconsistent and clearly smaller: a fragment at the edge of the view (e.g. a
            # winder seen from the side); the earlier, larger view stays.
            conf, base = o.confidence, o
        else:
            conf, base = t.confidence * cfg.inconsistent_factor, t
        fused.append(dataclasses.replace(base, confidence=float(conf)))
    sighted = [True] * len(fused)  # every entry so far has a sighting in ``new``
    # An earlier "landing" this scan did not see again, with a step seen above it: the top
    # of a partial view, a tread (as for a landing seen again, above).
    unseen = [
        dataclasses.replace(o, is_landing=False)
        if o.is_landing
        and any(s.height > o.height + _level_tolerance(o, cfg) for s in new.surfaces)
        else o
        for o, u in zip(old, used, strict=True)
        if not u
    ]
    fused.extend(unseen)
    sighted.extend([False] * len(unseen))
    scans = int(previous.extra.get("scans", 1)) + 1
    return _assemble(fused, sighted, new, scans=scans, cfg=cfg)


def _neighbour_fit(treads: tuple[Tread, ...], cfg: FusionConfig):
    """A test ``fits(t) -> bool`` of a sighting against the fused treads (ours).

    ``t`` fits when, for each fused tread one median rise below or above it (another
    level than ``t``'s own), the pair passes :func:`perception.tread_pairs.centre_fits`
    with the median going and ``neighbour_tolerance`` [m]: ``t``'s centre within the
    tolerance of where the median going puts it along the pair's mean ascent, and within
    the tolerance plus half the pair's width difference across it (a partial view is
    off-centre by up to half the width it misses; the mission's trust checks use the same
    rule). None when the test cannot be made (tolerance 0, fewer than two consecutive
    pairs to take the going from).
    """
    if cfg.neighbour_tolerance <= 0:
        return None
    medians = _median_going(treads, cfg)
    if medians is None:
        return None
    going, rise = medians
    tol_z = cfg.level_fraction * rise
    tol = cfg.neighbour_tolerance

    def fits(t: Tread) -> bool:
        for o in treads:
            dz = o.height - t.height
            if abs(abs(dz) - rise) > tol_z:
                continue
            lower, upper = (o, t) if dz < 0 else (t, o)
            if not centre_fits(lower, upper, going, tol):
                return False
        return True

    return fits


def _median_going(treads: tuple[Tread, ...], cfg: FusionConfig) -> tuple[float, float] | None:
    """``(going, rise)`` [m]: the median centre-to-centre going (:func:`pair_offsets`)
    of the consecutive pairs one median rise apart (within ``level_fraction`` of it), and
    that rise; None with fewer than 3 treads or 2 such pairs."""
    if len(treads) < 3:
        return None
    rise = float(np.median(np.diff([t.height for t in treads])))
    tol_z = cfg.level_fraction * rise
    goings = [
        pair_offsets(a, b)[0]
        for a, b in zip(treads[:-1], treads[1:], strict=True)
        if abs(b.height - a.height - rise) <= tol_z
    ]
    if len(goings) < 2 or rise <= 0:
        return None
    return float(np.median(goings)), rise


def _assemble(
    surfaces: list[Tread],
    sighted: list[bool],
    new: StairModel,
    *,
    scans: int,
    cfg: FusionConfig,
) -> StairModel:
    """Sort by height, keep one landing (the highest; lower ones become treads) and nothing
    above it, rebuild and mend odd treads the newest scan saw (:mod:`perception.fusion_edges`),
    lower the confidence of sighted treads that fit none of their neighbours
    (:func:`_doubt_misfits`), re-index.

    Args:
        surfaces: Fused surfaces, any order.
        sighted: Per surface, whether the newest scan saw it.
        new: The newest scan's model (its ``source`` and ``extra`` are kept).
        scans: Number of scans fused.
        cfg: Tolerances.
    """
    order = sorted(range(len(surfaces)), key=lambda i: surfaces[i].height)
    surfaces = [surfaces[i] for i in order]
    sighted = [sighted[i] for i in order]
    landings = [t for t in surfaces if t.is_landing]
    landing = landings[-1] if landings else None
    if landing is not None:
        # Steps above the landing cannot exist: they were false detections.
        top = landing.height - _level_tolerance(landing, cfg)
        keep = [t is not landing and t.height < top for t in surfaces]
        sighted = [s for s, k in zip(sighted, keep, strict=True) if k]
        surfaces = [
            dataclasses.replace(t, is_landing=False) if t.is_landing else t
            for t, k in zip(surfaces, keep, strict=True)
            if k
        ]
    completed = complete_narrow(surfaces, cfg, sighted)
    rebuilt = {k for k, (a, b) in enumerate(zip(surfaces, completed, strict=True)) if a is not b}
    surfaces = mend_edges(completed, cfg, sighted, skip=rebuilt)
    surfaces = _doubt_misfits(surfaces, sighted, cfg)
    treads = tuple(dataclasses.replace(t, index=k) for k, t in enumerate(surfaces))
    if landing is not None:
        landing = dataclasses.replace(landing, index=len(treads))
    extra = dict(new.extra)
    extra["scans"] = scans
    return StairModel(treads=treads, landing=landing, source=new.source, extra=extra)


def _doubt_misfits(treads: list[Tread], sighted: list[bool], cfg: FusionConfig) -> list[Tread]:
    """A sighted tread whose centre fits none of its neighbours one rise away
    (:func:`perception.tread_pairs.centre_fits`, the median going of the other pairs and
    ``neighbour_tolerance``, as :func:`sim.trust.distrust` blames a displaced tread) gets
    its confidence times ``misfit_factor`` (ours; 1, off, by default): a tread that
    disagrees with its neighbours is not to be trusted like one that fits them."""
    if cfg.misfit_factor >= 1.0 or cfg.neighbour_tolerance <= 0 or len(treads) < 4:
        return treads
    out = list(treads)
    for k, t in enumerate(treads):
        if not sighted[k]:
            continue
        others = tuple(o for i, o in enumerate(treads) if i != k)
        going = _median_going(others, cfg)
        if going is None:
            continue
        rise, pairs = going[1], []
        for j in (k - 1, k + 1):
            if 0 <= j < len(treads):
                lo, hi = (treads[j], t) if j < k else (t, treads[j])
                if abs(hi.height - lo.height - rise) <= cfg.level_fraction * rise:
                    pairs.append(centre_fits(lo, hi, going[0], cfg.neighbour_tolerance))
        if pairs and not any(pairs):
            out[k] = dataclasses.replace(t, confidence=t.confidence * cfg.misfit_factor)
    return out


__all__ = ["FusionConfig", "consistent", "containment", "fuse"]
