"""Planes -> stair model: treads from horizontal planes, edges from their risers.

Follows the stairs reconstruction of Oßwald, Gutmann, Hornung and Bennewitz, "From 3D
Point Clouds to Climbing Stairs: A Comparison of Plane Segmentation Approaches for
Humanoids", Humanoids 2011, Sec. VI-B:

1. classify planes as horizontal (treads) and vertical (risers);
2. group horizontal planes by height level (pieces of one tread merge);
3. intersect each tread plane with the riser whose top edge lies at the tread's height
   (its front edge) and with the next step's riser (its back edge) into edge lines;
4. bound each edge line by the convex hulls of its planes' points;
5. connect the edges into steps: height, rise, depth, width, centre and yaw.

We found no numeric thresholds for this stage in the paper; the defaults of
:class:`StairConfig` are ours and listed there. Extensions over the paper, for spirals,
partial views and clutter:

- a missing riser is replaced by the straight side of the tread's outline that faces the
  neighbouring step (the expected ascent comes from a neighbour's riser, the neighbours'
  positions or the viewpoint);
- for winders the yaw is the bisector of the front and back edge normals and the centre
  the midpoint of the two edges' midpoints (the chord midpoint of the walking line, as in
  :func:`models.staircase.ground_truth`); depth is measured along that yaw; with
  ``walking_line="extents"`` the walking line runs instead through the middle of the
  union of both edges' extents across the ascent (either edge may be cut short by the
  view), depth is the distance between the edge lines along it and the centre its
  midpoint; the width is the longer edge's length;
- a back side taken from the outline must turn at most ``max_turn_deg`` from the front
  edge and be at least ``min_back_fraction`` of its length; else (a partial view with a
  ragged far boundary) the back edge continues the previous tread's turn; consecutive
  steps' yaws may differ by at most ``max_turn_deg`` too (the longest such run is kept);
- treads are chained by a longest path over levels whose rise is in range and whose
  outlines touch without lying over each other (ties: more inlier points), then cut to
  the longest run of regular rises; this drops walls, handrails, tables, stacked
  segmentation artefacts and isolated planes;
- a riser must have its top at its tread's height, its bottom not below the level under
  it, and the tread below (for the first tread, the viewpoint) in front of it, so posts
  and walls behind a tread are not taken for its riser; an outline reaching below that
  level over less than ``min_riser_width`` along the riser's line is a stray return, not
  a plane reaching down (:meth:`perception.stairs_edges.Riser.reaches_below`);
- behind ``top_back_riser`` (off by default: a mission fell through fusion with it on,
  see :class:`StairConfig`), the top tread of the chain takes as its back edge the riser one
  median rise above it (the next step's riser, its tread unseen:
  :func:`perception.stairs_risers.top_back_riser`) rather than its outline's far side,
  where the scan stopped;
- of several such risers, those within ``riser_crease_deg`` (3 deg) of the best fit to
  the tread pair's crease in xy, the widest wins (:mod:`perception.stairs_risers`);
- planes fitting their points badly (rms above ``max_plane_rms``) are not used;
- model priors, each behind a config switch: risers perpendicular to their treads
  (``vertical_risers``, off by default); a winder's ragged back side turned by its run's
  turn (``winder_ragged_back``); a tread seen only over its back part, bounded by a riser or by
  the tread above (``partial_back_from_outline``), takes the going of the treads bounded
  by two risers; a tread narrower than the flight's median width has an end out of view
  and takes that width (``flight_width_prior``), keeping what it showed in
  :attr:`models.geometry.Tread.width_seen`.

Modules: :mod:`perception.stairs_config` (thresholds), :mod:`perception.stairs_outline`
(levels, outlines, gaps and extents), :mod:`perception.stairs_levels` (stage 2 and the
chain of stage 5), :mod:`perception.stairs_edges` (stages 3 and 4),
:mod:`perception.stairs_treads` and :mod:`perception.stairs_winders` (per-tread records,
walking line); their inner loops are compiled in :mod:`perception.stairs_kernels`,
:mod:`perception.stairs_level_kernels` and :mod:`perception.stairs_edge_kernels` (numba,
bit-identical to the numpy / Python code they replaced: issue #5, <= 1 ms per scan); a
merged level's weighted mean is summed in Python floats,
:func:`perception.stairs_outline._weighted_mean`). This module drives them and builds
the treads (stage 5). The first call in a process loads
the compiled kernels from numba's cache (about 60 ms CPU when numba is already
initialized, e.g. by the scan-line segmenter).

Conventions: world z up; edge lines are ``n . q = c`` in xy with unit ``n`` pointing in
the direction of ascent. Polygons are convex, counter-clockwise seen from above, with
vertex heights on the tread's fitted plane (so a tilted tread keeps its tilt).
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from models.errors import PerceptionError
from models.geometry import StairModel, Tread
from perception.planes.base import Plane
from perception.stairs_config import StairConfig
from perception.stairs_edges import (
    attach_risers,
    make_risers,
    share_outline_edges,
)
from perception.stairs_levels import (
    chain_levels,
    floor_and_levels,
    longest_consistent_run,
)
from perception.stairs_outline import (
    Level,
    convex_hull_xy,
    extents_each,
    gaps_and_extents,
    prepare_outlines,
)
from perception.stairs_risers import top_back_riser
from perception.stairs_treads import (
    complete_partial_fronts,
    edge_lines,
    flight_width,
    tread_record,
)
from perception.stairs_winders import pool_walking_line

_DEFAULT_CONFIG = StairConfig()

_MAX_BATCH_VERTICES = 400
"""Above this many outline vertices in total, extents are computed level by level and
gaps only between candidate treads (the batched all-pairs product grows quadratically)."""


# ---------------------------------------------------------------- entry point


def reconstruct(
    planes: list[Plane],
    config: StairConfig | None = None,
    *,
    viewpoint: np.ndarray | None = None,
    source: str = "perception",
) -> StairModel:
    """Build a stair model from segmented planes (Oßwald et al. 2011, Sec. VI-B).

    Args:
        planes: Planes in the world frame (z up), e.g. ``Segmentation.planes``.
        config: Thresholds; defaults to :class:`StairConfig()`.
        viewpoint: Sensor position in the world [m], optional: the first tread's riser
            must face it, and it orients the ascent of a lone tread without a riser.
        source: Stored in :attr:`StairModel.source` (e.g. ``"lidar/scanline"``).

    Returns:
        Treads sorted by height (indices from 0), the landing when the top tread is deep
        enough; ``extra["runtime_s"]`` holds the wall-clock time [s].

    Raises:
        PerceptionError: No horizontal plane forms a tread.
    """
    t_start = time.perf_counter()
    cfg = config if config is not None else _DEFAULT_CONFIG
    cos_h = math.cos(math.radians(cfg.horizontal_max_tilt_deg))
    sin_v = math.sin(math.radians(cfg.vertical_max_tilt_deg))
    horizontal, vertical = [], []
    max_rms = cfg.max_plane_rms
    for p in planes:  # the tilt first: most planes are neither (each test is pure)
        nz = abs(p.normal.item(2))
        if nz >= cos_h:
            kind = horizontal
        elif nz <= sin_v:
            kind = vertical
        else:
            continue
        if len(p.polygon) < 3 or p.rms > max_rms:
            continue
        kind.append(p)

    if not horizontal:
        raise PerceptionError(f"no horizontal plane among {len(planes)} planes")
    # Only the levels above the floor can be treads: the floor's outline (often the hull
    # of many pieces) is never built.
    floor, levels, gaps, narrow, longest = floor_and_levels(horizontal, cfg, _MAX_BATCH_VERTICES)
    if gaps is None:  # many vertices: extents level by level, gaps between candidates
        prepare_outlines(levels)
        narrow, longest = extents_each(levels)
    cand = [
        i
        for i in range(len(levels))
        if longest[i] >= cfg.min_tread_width and narrow[i] >= cfg.min_tread_depth
    ]
    if gaps is None:
        gaps = np.full((len(levels), len(levels)), np.inf)
        if cand:
            gaps[np.ix_(cand, cand)] = gaps_and_extents([levels[i] for i in cand])[0]
    chain = [levels[i] for i in chain_levels(levels, cand, gaps, cfg)]
    if not chain:
        raise PerceptionError(
            f"no tread among {len(planes)} planes ({len(horizontal)} horizontal, "
            f"{len(levels)} levels above the floor)"
        )
    vp_xy = None if viewpoint is None else (float(viewpoint[0]), float(viewpoint[1]))
    # (height, ref) of the next step's riser top
    above = _above_top(chain, floor, vp_xy) if cfg.top_back_riser else None
    heights = [lv.z for lv in chain]
    # One batch for the chain's risers and those one rise above the top tread: a riser
    # passing for a tread height here passes the same test in attach_risers (the others
    # are skipped there).
    risers = make_risers(vertical, heights if above is None else [*heights, above[0]], cfg)
    front = attach_risers(chain, risers, floor, vp_xy, cfg)
    top_back = None
    if above is not None:
        tol = cfg.riser_top_tolerance
        over = [r for r in risers if abs(r.zmax - above[0]) <= tol]
        top_back = top_back_riser(chain[-1], above[1], over, cfg)

    lines = edge_lines(chain, front, viewpoint, cfg, top_back=top_back)
    share_outline_edges(
        chain,
        lines,
        cfg.shared_edge_max_gap,
        cfg.edge_merge_deg,
        both=cfg.shared_edge_sides == "both",
    )
    results = [
        tread_record(k, chain, front, e[0], e[2], cfg, front_seg=e[4], top_back=top_back)
        for k, e in enumerate(lines)
        if e is not None
    ]
    if not results:
        raise PerceptionError("no tread edge could be found")
    results = _consistent_turns(results, math.radians(cfg.max_turn_deg))

    depths = [r["depth"] for r in results[:-1]]
    if depths:
        is_landing = results[-1]["far"] >= cfg.landing_depth_factor * statistics.median(depths)
    else:
        is_landing = results[-1]["far"] >= cfg.landing_min_depth
    steps = results[:-1] if is_landing else results
    drop = complete_partial_fronts(steps, chain, front, cfg, top_back=top_back)
    if drop:
        results = [r for r in results if all(r is not d for d in drop)]
        steps = results[:-1] if is_landing else results
        if not results:
            raise PerceptionError("no tread edge could be found")
    if cfg.walking_line == "extents":
        pool_walking_line(steps, cfg)
    flight_width(steps, cfg)

    _rises(results, floor, cfg)
    treads = []
    for k, r in enumerate(results):
        lv, (ux, uy), m_f = r["level"], r["u"], r["m_f"]
        landing = is_landing and k == len(results) - 1
        if landing:
            depth, width, (ux, uy) = r["far"], r["front_width"], r["n_f"]
            rel = (lv.poly - m_f) @ np.array([ux, uy])
            outline = convex_hull_xy(
                np.concatenate([r["f"], lv.poly[rel > cfg.edge_band]])
            ).tolist()
        else:
            depth, width = r["depth"], r["width"]
            (f0, f1), (b0, b1) = r["f"], r["b"]
            outline = [f0, b0, b1, f1]  # right-front, right-back, left-back, left-front
        p_f = m_f if landing else r["p_f"]  # where the walking line crosses the front edge
        c_xy = (p_f[0] + ux * depth / 2, p_f[1] + uy * depth / 2)
        conf = cfg.confidence_no_riser + cfg.confidence_per_riser * (r["risers"] + landing)
        if r.get("partial"):
            # A partly seen tread's plane is fitted to a strip: its tilt is not extrapolated
            # over the completed outline (its points' mean height is kept, flat).
            z = lv.z
            center = np.array([c_xy[0], c_xy[1], z])
            polygon = np.array([(x, y, z) for x, y in outline])
        else:  # heights on the level's plane, as Level.z_xy (inlined: the same operations)
            (n0, n1, n2), off = lv.normal, lv.offset
            center = np.array([c_xy[0], c_xy[1], (off - n0 * c_xy[0] - n1 * c_xy[1]) / n2])
            polygon = np.array([(x, y, (off - n0 * x - n1 * y) / n2) for x, y in outline])
        treads.append(
            Tread(
                index=k,
                center=center,
                yaw=math.atan2(uy, ux),
                rise=float(r["rise"]),
                depth=float(depth),
                width=float(width),
                polygon=polygon,
                is_landing=landing,
                confidence=float(min(conf, 1.0)),
                width_seen=None if landing else r.get("width_seen"),
            )
        )
    landing_tread = treads.pop() if is_landing else None
    return StairModel(
        treads=tuple(treads),
        landing=landing_tread,
        source=source,
        extra={
            "runtime_s": time.perf_counter() - t_start,
            "num_planes": len(planes),
            "floor_seen": floor is not None,
        },
    )


def _above_top(chain: list[Level], floor: Level | None, vp_xy):
    """Where the top tread's back riser (:func:`perception.stairs_risers.top_back_riser`)
    is sought: ``(height of its top [m], point in front of the step)``, its top one median
    rise (of the chain, else the top tread's height above the floor) over the top tread;
    None for a lone tread without the floor in view."""
    top = chain[-1]
    if len(chain) > 1:
        rise = statistics.median(b.z - a.z for a, b in zip(chain[:-1], chain[1:], strict=True))
        return top.z + rise, chain[-2].cxy
    if floor is not None:
        return top.z + (top.z - floor.z), vp_xy
    return None


def _consistent_turns(results: list[dict], max_turn: float) -> list[dict]:
    """The longest run of steps whose ascent turns by at most ``max_turn`` [rad] from one
    step to the next (a wrongly oriented step ends a run)."""
    yaws = [math.atan2(r["u"][1], r["u"][0]) for r in results]
    ok = [
        abs((b - a + math.pi) % (2 * math.pi) - math.pi) <= max_turn
        for a, b in zip(yaws[:-1], yaws[1:], strict=True)
    ]
    return results[longest_consistent_run(ok)]


def _rises(results: list[dict], floor: Level | None, cfg: StairConfig) -> None:
    """Rise of each step: height above the level below at the front edge's midpoint; for the
    lowest step without the floor in view, its riser's height, else the median rise."""
    known = []
    for k, r in enumerate(results):
        below = results[k - 1]["level"] if k > 0 else None
        if below is None and floor is not None:
            dz = r["level"].z_xy(r["m_f"]) - floor.z_xy(r["m_f"])
            below = floor if cfg.min_rise <= dz <= cfg.max_rise else None
        if below is not None:
            r["rise"] = r["level"].z_xy(r["m_f"]) - below.z_xy(r["m_f"])
            known.append(r["rise"])
    for r in results:
        if "rise" in r:
            continue
        if r["riser"] is not None:
            r["rise"] = r["riser"].zmax - r["riser"].zmin
        elif known:
            r["rise"] = statistics.median(known)
        elif cfg.floor_height is not None:
            r["rise"] = float(r["level"].z) - cfg.floor_height
        else:
            r["rise"] = float("nan")


__all__ = ["StairConfig", "reconstruct"]
