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
ours) a tread clearly narrower than both its neighbours (a partial view), clearly wider
than both (a merged outline) or of irregular depth between two regular ones is rebuilt
between the lower neighbour's back edge and the upper neighbour's front edge; and where two
consecutive treads disagree on their shared edge (midpoints more than ``edge_tolerance``
apart), the one whose width is farther off the median takes the other's edge.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from models.errors import ConfigError
from models.geometry import StairModel, Tread
from perception.tread_pairs import centre_fits, containment, pair_offsets, wrap_angle
from perception.tread_pairs import polygon_area as _area


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """Tolerances of :func:`fuse` (ours; the paper names only "the same height")."""

    level_fraction: float = 1.0 / 3.0
    """Two steps are at the same level when their heights differ by less than this times
    the new step's rise."""
    min_level_tolerance: float = 0.02
    """...but at least this [m] (guards a badly estimated rise)."""
    position_tolerance: float = 0.10
    """A re-sighting is consistent when the centres are this close in xy [m]..."""
    yaw_tolerance_deg: float = 10.0
    """...the yaws this close [deg]..."""
    size_tolerance: float = 0.06
    """...and depth and width this close [m] (treads only, not the landing);"""
    min_containment: float = 0.8
    """...or (a partial view of the same surface) at least this fraction of the smaller
    outline's area lies inside the other outline."""
    partial_area_fraction: float = 0.8
    """A consistent re-sighting whose outline lies inside the earlier one and covers less
    than this fraction of its area is a partial view: it confirms the step (confidence)
    but keeps the earlier, more complete geometry."""
    inconsistent_factor: float = 0.5
    """An inconsistent re-sighting gets the new confidence times this."""
    depth_regularity: float = 0.15
    """Regular going (ours): once the fused model has ``min_regular_treads`` treads, a
    sighting whose depth is off their median depth by more than this fraction of it is
    implausible; between an implausible and a plausible sighting of one step the
    plausible one is kept. 0 disables."""
    min_regular_treads: int = 3
    """Treads needed for the median depth of ``depth_regularity``."""
    complete_narrow: bool = True
    """Rebuild a tread narrower (or wider) than both neighbours by more than
    ``size_tolerance``, or whose depth is irregular (``depth_regularity``), from their
    shared edges (ours; see :func:`_complete_narrow`)."""
    neighbour_tolerance: float = 0.08
    """Position consistency (ours): once the fused model has ``min_regular_treads``
    treads, a sighting whose centre is farther than this [m] (along the ascent; across
    it, this plus half the width difference: :func:`perception.tread_pairs.centre_fits`)
    from where the fused neighbours one rise below and above put it (their centres plus
    or minus the median centre-to-centre going) is implausible, like an irregular depth:
    between an implausible and a plausible sighting of one step the plausible one is kept
    (so one outlier-corrupted scan cannot replace a good tread). 0 disables."""
    edge_tolerance: float = 0.05
    """Shared edges (ours): when a tread's back edge and the next tread's front edge, the
    same riser, have midpoints farther apart than this [m] (xy), the tread with the shorter
    version of that edge takes the other's (see :func:`_mend_edges`), when
    the result's depth is regular. 0 disables."""
    mend_width_margin: float = 0.02
    """...and only when the two versions of the shared edge differ in length by more than
    this [m] (a clear culprit: the shorter, cut one)."""

    def __post_init__(self):
        if not 0.0 < self.level_fraction < 0.5:
            raise ConfigError("fusion.level_fraction", self.level_fraction, "in (0, 0.5)")
        for name in ("min_level_tolerance", "position_tolerance", "size_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"fusion.{name}", v, "a finite number > 0 [m]")
        if not 0.0 < self.yaw_tolerance_deg < 180.0:
            raise ConfigError("fusion.yaw_tolerance_deg", self.yaw_tolerance_deg, "in (0, 180)")
        if not 0.0 < self.partial_area_fraction <= 1.0:
            raise ConfigError(
                "fusion.partial_area_fraction", self.partial_area_fraction, "in (0, 1]"
            )
        if not 0.0 < self.min_containment <= 1.0:
            raise ConfigError("fusion.min_containment", self.min_containment, "in (0, 1]")
        if not 0.0 <= self.depth_regularity < 1.0:
            raise ConfigError("fusion.depth_regularity", self.depth_regularity, "in [0, 1)")
        if isinstance(self.min_regular_treads, bool) or not (
            isinstance(self.min_regular_treads, int) and self.min_regular_treads >= 1
        ):
            raise ConfigError("fusion.min_regular_treads", self.min_regular_treads, "an int >= 1")
        m = self.mend_width_margin
        if not (isinstance(m, (int, float)) and math.isfinite(m) and m >= 0):
            raise ConfigError("fusion.mend_width_margin", m, "a finite number >= 0 [m]")
        for name in ("edge_tolerance", "neighbour_tolerance"):
            e = getattr(self, name)
            if not (isinstance(e, (int, float)) and math.isfinite(e) and e >= 0):
                raise ConfigError(f"fusion.{name}", e, "a finite number >= 0 [m]")
        if not 0.0 <= self.inconsistent_factor <= 1.0:
            raise ConfigError("fusion.inconsistent_factor", self.inconsistent_factor, "in [0, 1]")
        if not isinstance(self.complete_narrow, bool):
            raise ConfigError("fusion.complete_narrow", self.complete_narrow, "true or false")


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
            and abs(new.width - old.width) <= cfg.size_tolerance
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
        return _assemble(list(new.surfaces), new, scans=1, cfg=cfg)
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
                    or t.width < o.width - cfg.size_tolerance
                )
                and containment(t, o) >= cfg.min_containment
            )
            base = o if partial else t  # a smaller view inside the old one confirms it
            if partial and t.confidence > o.confidence:
                # ...unless it found more risers: its edges, the old view's lateral extent.
                base = _widen(t, o) or o
        elif not t.is_landing and _area(t.polygon[:, :2]) < cfg.partial_area_fraction * _area(
            o.polygon[:, :2]
        ):
            # Inconsistent and clearly smaller: a fragment at the edge of the view (e.g. a
            # winder seen from the side); the earlier, larger view stays.
            conf, base = o.confidence, o
        else:
            conf, base = t.confidence * cfg.inconsistent_factor, t
        fused.append(dataclasses.replace(base, confidence=float(conf)))
    fused.extend(o for o, u in zip(old, used, strict=True) if not u)
    scans = int(previous.extra.get("scans", 1)) + 1
    return _assemble(fused, new, scans=scans, cfg=cfg)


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
    if cfg.neighbour_tolerance <= 0 or len(treads) < 3:
        return None
    heights = np.array([t.height for t in treads])
    rise = float(np.median(np.diff(heights)))
    tol_z = cfg.level_fraction * rise
    goings = [
        pair_offsets(a, b)[0]
        for a, b in zip(treads[:-1], treads[1:], strict=True)
        if abs(b.height - a.height - rise) <= tol_z
    ]
    if len(goings) < 2 or rise <= 0:
        return None
    going = float(np.median(goings))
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


def _assemble(
    surfaces: list[Tread], new: StairModel, *, scans: int, cfg: FusionConfig
) -> StairModel:
    """Sort by height, keep one landing (the highest; lower ones become treads) and nothing
    above it, re-index."""
    surfaces = sorted(surfaces, key=lambda t: t.height)
    landings = [t for t in surfaces if t.is_landing]
    landing = landings[-1] if landings else None
    if landing is not None:
        # Steps above the landing cannot exist: they were false detections.
        top = landing.height - _level_tolerance(landing, cfg)
        surfaces = [
            dataclasses.replace(t, is_landing=False) if t.is_landing else t
            for t in surfaces
            if t is not landing and t.height < top
        ]
    completed = _complete_narrow(surfaces, cfg)
    rebuilt = {k for k, (a, b) in enumerate(zip(surfaces, completed, strict=True)) if a is not b}
    surfaces = _mend_edges(completed, cfg, skip=rebuilt)
    treads = tuple(dataclasses.replace(t, index=k) for k, t in enumerate(surfaces))
    if landing is not None:
        landing = dataclasses.replace(landing, index=len(treads))
    extra = dict(new.extra)
    extra["scans"] = scans
    return StairModel(treads=treads, landing=landing, source=new.source, extra=extra)


def _complete_narrow(treads: list[Tread], cfg: FusionConfig) -> list[Tread]:
    """Shared edges (ours): a tread clearly narrower than both neighbours (a partial view,
    e.g. a winder seen from the side), clearly wider than both (an outline merged with a
    neighbouring surface's points) or, between two regular neighbours one rise away, of
    irregular depth (``depth_regularity``: merged with the next tread's points, or cut)
    takes its front edge from the lower neighbour's back
    edge and its back edge from the upper neighbour's front edge, when the result's depth
    is regular.

    Tread outlines from :func:`perception.stairs.reconstruct` are ``[f0, b0, b1, f1]``
    (front and back edge ends, the same side first), so consecutive steps share
    ``prev[b0, b1] = cur[f0, f1]`` and ``cur[b0, b1] = next[f0, f1]``.
    """
    if not cfg.complete_narrow or len(treads) < 3:
        return treads
    depths = [t.depth for t in treads]
    median = float(np.median(depths))
    rise = float(np.median(np.diff([t.height for t in treads])))
    out = list(treads)
    for k in range(1, len(treads) - 1):
        prev, cur, nxt = treads[k - 1], treads[k], treads[k + 1]
        # The rebuilt outline comes from the neighbours' edges only: ``cur`` may have any
        # outline (e.g. a demoted landing's hull), but the rules by width need 4 vertices.
        if any(len(t.polygon) != 4 or t.is_landing for t in (prev, nxt)) or cur.is_landing:
            continue
        four = len(cur.polygon) == 4
        narrow = four and cur.width < min(prev.width, nxt.width) - cfg.size_tolerance
        wide = four and cur.width > max(prev.width, nxt.width) + cfg.size_tolerance
        # Irregular depth (a merged or cut outline) between two regular neighbours, each
        # one rise away (no step missing in between).
        irregular = (
            cfg.depth_regularity > 0
            and abs(cur.depth - median) > cfg.depth_regularity * median
            and all(abs(t.depth - median) <= cfg.depth_regularity * median for t in (prev, nxt))
            and all(
                abs(b.height - a.height - rise) <= cfg.level_fraction * rise
                for a, b in ((prev, cur), (cur, nxt))
            )
        )
        pp, pn = np.asarray(prev.polygon, float), np.asarray(nxt.polygon, float)
        if not (narrow or wide or irregular):
            continue
        rebuilt = _from_edges(cur, pp[1], pp[2], pn[0], pn[3])
        if abs(rebuilt.depth - median) <= cfg.depth_regularity * median:
            out[k] = rebuilt
    return out


def _mend_edges(treads: list[Tread], cfg: FusionConfig, *, skip=frozenset()) -> list[Tread]:
    """Shared edges (ours): consecutive treads ``a``, ``b`` (heights one median rise apart)
    whose shared edge disagrees (``a``'s back and ``b``'s front edge midpoints more than
    ``edge_tolerance`` apart in xy) are reconciled: the one whose version of the shared
    edge is shorter, by more than ``mend_width_margin`` (a cut outline), takes the other's
    version, keeping its own other edge, when the resulting depth
    is regular (``depth_regularity``). Pairs with a tread in ``skip`` (indices already
    rebuilt from both neighbours' edges by :func:`_complete_narrow`) are left alone."""
    if cfg.edge_tolerance <= 0 or len(treads) < 3:
        return treads
    depth = float(np.median([t.depth for t in treads]))
    rise = float(np.median(np.diff([t.height for t in treads])))
    out = list(treads)
    for k in range(len(out) - 1):
        a, b = out[k], out[k + 1]
        if k in skip or k + 1 in skip:
            continue
        if any(len(t.polygon) != 4 or t.is_landing for t in (a, b)):
            continue
        if b.height - a.height > 1.5 * rise:  # a step between them is missing
            continue
        pa, pb = np.asarray(a.polygon, float), np.asarray(b.polygon, float)
        if np.linalg.norm((pa[1] + pa[2] - pb[0] - pb[3])[:2]) / 2 <= cfg.edge_tolerance:
            continue
        # The shorter version of the shared edge is the cut one (its tread's outline).
        len_a = float(np.linalg.norm((pa[2] - pa[1])[:2]))
        len_b = float(np.linalg.norm((pb[3] - pb[0])[:2]))
        if abs(len_a - len_b) <= cfg.mend_width_margin:  # no clear culprit
            continue
        if len_b < len_a:
            j, rebuilt = k + 1, _from_edges(b, pa[1], pa[2], pb[1], pb[2])
        else:
            j, rebuilt = k, _from_edges(a, pa[0], pa[3], pb[0], pb[3])
        if abs(rebuilt.depth - depth) <= cfg.depth_regularity * depth:
            out[j] = rebuilt
    return out


def _from_edges(t: Tread, f0, f1, b0, b1) -> Tread:
    """``t`` with the outline ``[f0, b0, b1, f1]`` (xy [m]) and the centre, yaw, depth and
    width it implies (as :func:`perception.stairs.reconstruct` derives them)."""
    f0, f1, b0, b1 = (np.asarray(q, float)[:2] for q in (f0, f1, b0, b1))
    m_f, m_b = (f0 + f1) / 2, (b0 + b1) / 2
    nf = np.array([f1[1] - f0[1], f0[0] - f1[0]])
    nb = np.array([b1[1] - b0[1], b0[0] - b1[0]])
    nf *= np.sign(nf @ (m_b - m_f)) / max(np.linalg.norm(nf), 1e-12)
    nb *= np.sign(nb @ (m_b - m_f)) / max(np.linalg.norm(nb), 1e-12)
    u = nf + nb
    u /= np.linalg.norm(u)
    depth = float((m_b - m_f) @ u)
    c = m_f + u * depth / 2
    z = t.height
    return dataclasses.replace(
        t,
        center=np.array([c[0], c[1], z]),
        yaw=math.atan2(u[1], u[0]),
        depth=depth,
        width=float(max(np.linalg.norm(f1 - f0), np.linalg.norm(b1 - b0))),
        polygon=np.array([[*q, z] for q in (f0, b0, b1, f1)]),
    )


def _widen(t: Tread, o: Tread) -> Tread | None:
    """``t``'s front and back edge lines, bounded along themselves by ``o``'s outline
    (a partial view with better edges, given the lateral extent of an earlier, wider
    view, which contains it); None
    when either is not a 4-vertex tread outline."""
    if len(t.polygon) != 4 or len(o.polygon) != 4 or t.is_landing or o.is_landing:
        return None
    p, q = np.asarray(t.polygon, float)[:, :2], np.asarray(o.polygon, float)[:, :2]
    ends = []
    for a, b in ((p[0], p[3]), (p[1], p[2])):  # front edge f0-f1, back edge b0-b1
        d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
        s = (q - a) @ d
        ends.append((a + d * s.min(), a + d * s.max()))
    (f0, f1), (b0, b1) = ends
    return _from_edges(t, f0, f1, b0, b1)


__all__ = ["FusionConfig", "consistent", "containment", "fuse"]
