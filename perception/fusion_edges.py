"""Shared edges of a fused stair model: rebuilding odd treads from their neighbours (ours).

Oßwald et al. 2011, Sec. VI-B fuse steps by height only; the rules here are ours. Tread
outlines from :func:`perception.stairs.reconstruct` are ``[f0, b0, b1, f1]`` (front and
back edge ends, the same side first), so consecutive steps share ``prev[b0, b1] =
cur[f0, f1]`` and ``cur[b0, b1] = next[f0, f1]``.

- :func:`complete_narrow`: a tread clearly narrower than both neighbours (a partial view,
  e.g. a winder seen from the side), clearly wider than both (an outline merged with a
  neighbouring surface's points) or of irregular depth between two regular neighbours
  takes its front edge from the lower neighbour's back edge and its back edge from the
  upper neighbour's front edge.
- :func:`mend_edges`: where two consecutive treads disagree on their shared edge, the one
  whose version of it is shorter (a cut outline) takes the other's.

Evidence rules (ours, issue #5: a fused tread rebuilt between its neighbours without a new
sighting put the robot's foot 9 cm off and it fell): only a tread *sighted in the newest
scan* may be re-shaped (a tread kept from earlier scans keeps its geometry whatever its
neighbours do, so one re-shaped tread cannot re-shape the next at the following scan);
and a re-shaped tread is never more confident than the least confident of the sightings it
is built from (its own and the neighbours' whose edges it takes).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from models.geometry import Tread
from perception.fusion_config import FusionConfig


def _plausible(rebuilt: Tread, own: Tread, median: float, cfg: FusionConfig) -> bool:
    """Whether a tread rebuilt from its neighbours' edges may replace ``own``: its depth is
    regular (``depth_regularity`` of the ``median`` depth [m]) and no further from the
    median than ``own``'s, or than ``rebuild_depth_slack``."""
    off = abs(rebuilt.depth - median)
    return off <= cfg.depth_regularity * median and off <= max(
        abs(own.depth - median), cfg.rebuild_depth_slack
    )


def complete_narrow(treads: list[Tread], cfg: FusionConfig, sighted: Sequence[bool]) -> list[Tread]:
    """Rebuild odd treads sighted in the newest scan from their neighbours' edges.

    A tread ``cur`` between ``prev`` and ``nxt`` that is narrower than both by more than
    ``size_tolerance`` [m] (0.06), wider than both by more than it, or (between two
    regular neighbours one rise away) of depth off the median by more than
    ``depth_regularity`` (0.15 of it) takes ``prev``'s back edge as its front edge and
    ``nxt``'s front edge as its back edge, when the result's depth is regular and no
    further from the median than its own (``rebuild_depth_slack``).

    Args:
        treads: Fused treads sorted by height (no landing among them).
        cfg: ``complete_narrow``, ``size_tolerance``, ``depth_regularity``,
            ``rebuild_depth_slack``, ``level_fraction``.
        sighted: Per tread, whether the newest scan saw it; only those are rebuilt.

    Returns:
        The treads, the rebuilt ones replaced (same objects elsewhere), each rebuilt one
        with confidence at most that of ``cur``, ``prev`` and ``nxt``.
    """
    if not cfg.complete_narrow or len(treads) < 3:
        return treads
    median = float(np.median([t.depth for t in treads]))
    rise = float(np.median(np.diff([t.height for t in treads])))
    out = list(treads)
    for k in range(1, len(treads) - 1):
        prev, cur, nxt = treads[k - 1], treads[k], treads[k + 1]
        if not sighted[k]:
            continue
        # The rebuilt outline comes from the neighbours' edges only: ``cur`` may have any
        # outline (e.g. a demoted landing's hull), but the rules by width need 4 vertices.
        if any(len(t.polygon) != 4 or t.is_landing for t in (prev, nxt)) or cur.is_landing:
            continue
        four = len(cur.polygon) == 4
        narrow = (
            four
            and cur.observed_width
            < min(prev.observed_width, nxt.observed_width) - cfg.size_tolerance
        )
        wide = (
            four
            and cur.observed_width
            > max(prev.observed_width, nxt.observed_width) + cfg.size_tolerance
        )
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
        if not (narrow or wide or irregular):
            continue
        pp, pn = np.asarray(prev.polygon, float), np.asarray(nxt.polygon, float)
        rebuilt = from_edges(cur, pp[1], pp[2], pn[0], pn[3])
        if rebuilt is not None and _plausible(rebuilt, cur, median, cfg):
            conf = min(cur.confidence, prev.confidence, nxt.confidence)
            out[k] = dataclasses.replace(rebuilt, confidence=float(conf))
    return out


def mend_edges(
    treads: list[Tread], cfg: FusionConfig, sighted: Sequence[bool], *, skip=frozenset()
) -> list[Tread]:
    """Reconcile consecutive treads that disagree on their shared edge.

    Treads ``a``, ``b`` one median rise apart (within ``level_fraction`` of it, as in
    :func:`complete_narrow`) whose shared edge disagrees (``a``'s back
    and ``b``'s front edge midpoints more than ``edge_tolerance`` (0.05 m) apart in xy):
    the one whose version is shorter by more than ``mend_width_margin`` (0.02 m; a cut
    outline) takes the other's version, keeping its own other edge, when it was sighted
    in the newest scan and the resulting depth is regular (``depth_regularity``) and no
    further from the median depth than its own (``rebuild_depth_slack``; ours, issue #5:
    on a winder a mend can move the depth measured between edge midpoints).

    Args:
        treads: Fused treads sorted by height.
        cfg: ``edge_tolerance``, ``mend_width_margin``, ``depth_regularity``,
            ``rebuild_depth_slack``, ``level_fraction``.
        sighted: Per tread, whether the newest scan saw it; only those are mended.
        skip: Indices already rebuilt by :func:`complete_narrow` (their pairs are left).

    Returns:
        The treads, mended ones replaced; a mended tread's confidence is at most its own
        and the other tread's.
    """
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
        if abs(b.height - a.height - rise) > cfg.level_fraction * rise:  # not one rise apart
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
            j, rebuilt = k + 1, from_edges(b, pa[1], pa[2], pb[1], pb[2])
        else:
            j, rebuilt = k, from_edges(a, pa[0], pa[3], pb[0], pb[3])
        if not sighted[j] or rebuilt is None:
            continue
        if _plausible(rebuilt, out[j], depth, cfg):
            conf = min(a.confidence, b.confidence)
            out[j] = dataclasses.replace(rebuilt, confidence=float(conf))
    return out


def from_edges(t: Tread, f0, f1, b0, b1) -> Tread | None:
    """``t`` with the outline ``[f0, b0, b1, f1]`` (xy [m]) and the centre, yaw, depth and
    width it implies (as :func:`perception.stairs.reconstruct` derives them): the ascent
    ``u`` is the bisector of the two edges' normals, the depth the edges' midpoints'
    distance along it, the centre half of it from the front edge's midpoint, the width
    the longer edge. None when an edge is degenerate or more than 60 deg off the
    ascent's normal."""
    f0, f1, b0, b1 = (np.asarray(q, float)[:2] for q in (f0, f1, b0, b1))
    m_f, m_b = (f0 + f1) / 2, (b0 + b1) / 2
    nf = np.array([f1[1] - f0[1], f0[0] - f1[0]])
    nb = np.array([b1[1] - b0[1], b0[0] - b1[0]])
    if min(np.linalg.norm(nf), np.linalg.norm(nb)) < 1e-9:
        return None
    nf *= np.sign(nf @ (m_b - m_f)) / np.linalg.norm(nf)
    nb *= np.sign(nb @ (m_b - m_f)) / np.linalg.norm(nb)
    u = nf + nb
    if np.linalg.norm(u) < 1e-9:
        return None
    u /= np.linalg.norm(u)
    if min(u @ nf, u @ nb) < 0.5:  # an edge more than 60 deg off the ascent's normal
        return None
    depth = float((m_b - m_f) @ u)
    c = m_f + u * depth / 2
    if depth <= 0:
        return None
    z = t.height
    return dataclasses.replace(
        t,
        center=np.array([c[0], c[1], z]),
        yaw=math.atan2(u[1], u[0]),
        depth=depth,
        width=float(max(np.linalg.norm(f1 - f0), np.linalg.norm(b1 - b0))),
        width_seen=None,  # measured from the two edges, not a prior
        polygon=np.array([[*q, z] for q in (f0, b0, b1, f1)]),
    )


def widen(t: Tread, o: Tread) -> Tread | None:
    """``t``'s front and back edge lines, bounded along themselves by ``o``'s outline
    (a partial view with better edges, given the lateral extent of an earlier, wider
    view, which contains it); None when either is not a 4-vertex tread outline."""
    if len(t.polygon) != 4 or len(o.polygon) != 4 or t.is_landing or o.is_landing:
        return None
    p, q = np.asarray(t.polygon, float)[:, :2], np.asarray(o.polygon, float)[:, :2]
    ends = []
    for a, b in ((p[0], p[3]), (p[1], p[2])):  # front edge f0-f1, back edge b0-b1
        d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
        s = (q - a) @ d
        ends.append((a + d * s.min(), a + d * s.max()))
    (f0, f1), (b0, b1) = ends
    return from_edges(t, f0, f1, b0, b1)


__all__ = ["complete_narrow", "from_edges", "mend_edges", "widen"]
