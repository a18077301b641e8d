"""Per tread: its edge lines, the record the stair model is built from, partial fronts.

Stages 3 and 5 of the reconstruction of Oßwald et al. 2011, Sec. VI-B
(:mod:`perception.stairs`): each tread's front and back edge lines (from risers, else
from the outline's straight sides), the edges bounded by the outline
(:func:`perception.stairs_edges.edge_segment`), and the depth between them, on the line
through the middle of both edges' extents (``walking_line="extents"``) or between the
edges' midpoints.

A tread seen only in part (ours): when its front edge comes from the outline, its back
edge from a riser, and it is shallower than ``partial_depth_fraction`` (0.75, ours) of the
median depth of the treads bounded by two risers, its front is out of view (under the
robot, behind the nosing below): the front edge is put that median depth in front of the
back edge, turned by the turn of the nearest such tread (the stairs' regular going). Its
depth is then not measured: :func:`perception.stairs_winders.pool_walking_line` leaves it
out of a run's axis and radii, and puts its front edge at the run's turn about the axis.
With no tread bounded by two risers in view, such a tread shallower than
``partial_min_depth`` (0.15 m, ours: less than a G1 sole) is dropped: its depth is unknown.
With ``StairConfig.partial_back_from_outline`` (on) the same rules apply to a tread whose
back edge comes from its outline but lies on the next tread's front edge (within
``edge_merge_deg`` of parallel and ``shared_edge_max_gap`` apart: the step above bounds it,
its riser unseen); the landing does not count as such a next tread.

Conventions: world z up; edge lines are ``n . q = c`` in xy, unit ``n`` along the ascent [m].
"""

from __future__ import annotations

import math
import statistics

from perception.stairs_config import StairConfig
from perception.stairs_edge_kernels import support_offset
from perception.stairs_edges import edge_segment, hull_line, riser_line
from perception.stairs_outline import Level


def edge_lines(
    chain: list[Level], front: list, viewpoint, cfg: StairConfig, *, top_back=None
) -> list:
    """Stage 3: per tread its front and back edge lines (normals along the ascent) and
    where each comes from, ``[line_f, "riser" | "outline", line_b, "riser" | "outline",
    front_seg]`` (``front_seg``: the front edge's :func:`edge_segment` when it was needed
    here, else None), or None when no front edge is found.

    The expected ascent comes from the tread's own riser, its neighbours' risers, the
    neighbours' positions or the viewpoint; without a riser, the outline's side facing
    against it is the front edge, the side facing the front edge's normal the back edge
    (when at least ``min_back_fraction`` of the front edge long, else the back edge
    continues the last turn seen). ``top_back``: the top tread's back riser
    (:func:`perception.stairs_risers.top_back_riser`), if any.
    """
    n_lv = len(chain)
    cents = [lv.cxy for lv in chain]
    vert = cfg.vertical_risers

    def toward_tread(k: int) -> tuple[float, float]:
        r = front[k]
        s = (cents[k][0] * r.n_xy[0] + cents[k][1] * r.n_xy[1]) - r.c_xy
        return (r.n_xy[0], r.n_xy[1]) if s > 0 else (-r.n_xy[0], -r.n_xy[1])

    out: list = []
    last_turn = 0.0  # signed turn from front to back edge of the last tread [rad]
    for k, lv in enumerate(chain):
        a0 = None
        for j in (k, k + 1, k - 1):
            if 0 <= j < n_lv and front[j] is not None:
                a0 = toward_tread(j)
                break
        if a0 is None:
            if k + 1 < n_lv:
                a0 = (cents[k + 1][0] - cents[k][0], cents[k + 1][1] - cents[k][1])
            elif k > 0:
                a0 = (cents[k][0] - cents[k - 1][0], cents[k][1] - cents[k - 1][1])
            elif viewpoint is not None:
                a0 = (cents[k][0] - float(viewpoint[0]), cents[k][1] - float(viewpoint[1]))
            else:
                a0 = (1.0, 0.0)
        a0 = _unit(*a0)
        if front[k] is not None:
            line_f, src_f = riser_line(lv, front[k], toward_tread(k), vertical=vert), "riser"
        else:
            hull = hull_line(lv, (-a0[0], -a0[1]), cfg, cfg.edge_search_deg)
            if hull is None:
                out.append(None)
                continue
            line_f, src_f = (-hull[0], -hull[1], -hull[2]), "outline"
        back_riser = front[k + 1] if k + 1 < n_lv else top_back
        reliable, seg = True, None
        if back_riser is not None:
            line_b, src_b = riser_line(lv, back_riser, line_f, vertical=vert), "riser"
        else:
            src_b = "outline"
            hull = hull_line(lv, line_f[:2], cfg, cfg.max_turn_deg)
            seg = edge_segment(lv, line_f, front[k], cfg.edge_band, front=True)
            if hull is not None and hull[3] >= cfg.min_back_fraction * math.dist(seg[0], seg[1]):
                line_b = hull[:3]
            else:
                # No trustworthy back side (a partial view): continue the last turn seen.
                reliable = False
                c, s_ = math.cos(last_turn), math.sin(last_turn)
                bx, by = c * line_f[0] - s_ * line_f[1], s_ * line_f[0] + c * line_f[1]
                line_b = (bx, by, support_offset(lv.poly, bx, by))
        if reliable:
            last_turn = math.atan2(
                line_f[0] * line_b[1] - line_f[1] * line_b[0],
                line_f[0] * line_b[0] + line_f[1] * line_b[1],
            )
        out.append([line_f, src_f, line_b, src_b, seg])
    return out


def _walking_line(line_f, line_b, front, back, u):
    """Where the walking line crosses the front and back edge lines [m].

    The tread spans the union of its two edges' observed extents across the ascent (each
    edge may be cut short by the view, on either end); the walking line runs through the
    middle of that union (for winders, whose radial edges are mirror images about the
    bisector, the points of equal coordinate across the ascent are at equal radius: the
    chord of the walking line of :func:`models.staircase.ground_truth`).

    Args:
        line_f, line_b: Front and back edge lines ``(nx, ny, c)``, normals along the ascent.
        front, back: The edges' end points ``((x0, y0), (x1, y1))`` [m].
        u: The ascent, ``_unit`` of the sum of the two normals.

    Returns:
        ``(p_f, p_b)``: the walking line's points on the front and back line [m]: the
        point q of a line ``n . q = c`` with ``d . q = mid``.
    """
    (fx, fy, cf), (bx, by, cb) = line_f[:3], line_b[:3]
    ux, uy = u
    dx, dy = -uy, ux
    (f0, f1), (b0, b1) = front, back
    # The four ends' coordinates across the ascent, in this order (min / max as of a list).
    t0, t1 = dx * f0[0] + dy * f0[1], dx * f1[0] + dy * f1[1]
    t2, t3 = dx * b0[0] + dy * b0[1], dx * b1[0] + dy * b1[1]
    mid = 0.5 * (min(t0, t1, t2, t3) + max(t0, t1, t2, t3))
    det_f, det_b = fx * dy - fy * dx, bx * dy - by * dx
    return (
        ((cf * dy - mid * fy) / det_f, (mid * fx - cf * dx) / det_f),
        ((cb * dy - mid * by) / det_b, (mid * bx - cb * dx) / det_b),
    )


def _unit(x: float, y: float) -> tuple[float, float]:
    n = math.hypot(x, y) or 1.0
    return x / n, y / n


def tread_record(
    k: int,
    chain: list[Level],
    front: list,
    line_f,
    line_b,
    cfg: StairConfig,
    front_seg=None,
    back_seg=None,
    top_back=None,
) -> dict:
    """The record of tread ``k``: its edges bounded by the outline, depth, ascent, width.

    Args:
        k: Position in ``chain``.
        chain: Treads bottom to top.
        front: Front riser per tread (or None).
        line_f, line_b: Front and back edge lines ``(nx, ny, c)``, normals along the ascent.
        cfg: Thresholds.
        front_seg: :func:`perception.stairs_edges.edge_segment` of ``line_f``, if known.
        back_seg: The same of ``line_b`` (with the back riser), if known.
        top_back: The top tread's back riser (:func:`edge_lines`), if any.
    """
    lv = chain[k]
    back_riser = front[k + 1] if k + 1 < len(chain) else top_back
    if front_seg is None:
        front_seg = edge_segment(lv, line_f, front[k], cfg.edge_band, front=True)
    f0, f1, far = front_seg
    if back_seg is None:
        # The top tread's back riser sets its back line, not the line's extent: that riser
        # is the next step's, whose tread is out of the chain, and its ends can run past
        # this tread's (module docstring of perception.stairs_risers).
        ends = back_riser if k + 1 < len(chain) else None
        back_seg = edge_segment(lv, line_b, ends, cfg.edge_band, front=False)
    b0, b1 = back_seg[:2]
    m_f = ((f0[0] + f1[0]) / 2, (f0[1] + f1[1]) / 2)
    ux, uy = _unit(line_f[0] + line_b[0], line_f[1] + line_b[1])
    if cfg.walking_line == "extents":
        # Depth between the edge lines along the walking line (through the middle of both
        # edges' extents: either edge may be cut short by the view).
        p_f, p_b = _walking_line(line_f, line_b, (f0, f1), (b0, b1), (ux, uy))
    else:
        p_f, p_b = m_f, ((b0[0] + b1[0]) / 2, (b0[1] + b1[1]) / 2)
    front_width = math.dist(f0, f1)
    return {  # a literal: cheaper than dict(...) keywords
        "k": k,
        "level": lv,
        "line_f": line_f,
        "line_b": line_b,
        "f": (f0, f1),
        "b": (b0, b1),
        "m_f": m_f,
        "p_f": p_f,
        "u": (ux, uy),
        "n_f": line_f[:2],
        "depth": (p_b[0] - p_f[0]) * ux + (p_b[1] - p_f[1]) * uy,
        "far": far,
        "width": max(front_width, math.dist(b0, b1)),
        "front_width": front_width,
        "risers": int(front[k] is not None) + int(back_riser is not None),
        "riser": front[k],
        "back_riser": back_riser,
    }


def complete_partial_fronts(
    results: list[dict], chain: list[Level], front: list, cfg: StairConfig, *, top_back=None
) -> list[dict]:
    """Complete, in place, the records of treads seen in part (module docstring).

    Returns:
        The records to drop: with no tread bounded by two risers to take the going from,
        those with the front from the outline, the back from a riser and shallower than
        ``partial_min_depth`` (front out of view, depth unknown).
    """
    full = [r for r in results if r["risers"] == 2]
    depth = statistics.median(r["depth"] for r in full) if full else None
    drop = []
    by_k = {r["k"]: r for r in results}
    for r in results:
        if r["riser"] is not None:
            continue
        if r["back_riser"] is None and not (
            cfg.partial_back_from_outline and _bounded_above(r, by_k.get(r["k"] + 1), cfg)
        ):
            continue
        if depth is None:
            if r["depth"] < cfg.partial_min_depth:
                drop.append(r)
            continue
        if r["depth"] >= cfg.partial_depth_fraction * depth:
            continue
        # The turn of the nearest tread with both risers (the one above on a tie).
        near = min(full, key=lambda q: (abs(q["k"] - r["k"]), -q["k"]))
        turn = _turn(near["line_f"], near["line_b"])
        nx, ny, c = r["line_b"]
        # The front normal is the back one turned back by the turn; the lines are ``depth``
        # apart along their bisector, at the back edge's midpoint.
        cs, sn = math.cos(-turn), math.sin(-turn)
        fx, fy = cs * nx - sn * ny, sn * nx + cs * ny
        ux, uy = _unit(fx + nx, fy + ny)
        (b0, b1) = r["b"]
        px, py = (b0[0] + b1[0]) / 2 - depth * ux, (b0[1] + b1[1]) / 2 - depth * uy
        line_f = (fx, fy, fx * px + fy * py)
        # Same back line and riser: the back edge segment is the record's own.
        back_seg = r["b"]
        r.update(
            tread_record(
                r["k"], chain, front, line_f, r["line_b"], cfg, back_seg=back_seg, top_back=top_back
            ),
            partial=True,
        )
    return drop


def _bounded_above(r: dict, above: dict | None, cfg: StairConfig) -> bool:
    """Whether the back edge of record ``r`` lies on the front edge of the tread ``above``
    (the next one in the chain): within ``edge_merge_deg`` of parallel and
    ``shared_edge_max_gap`` [m] apart at the back edge's midpoint."""
    if above is None:
        return False
    (ax, ay), (bx, by, bc) = r["line_b"][:2], above["line_f"][:3]
    if ax * bx + ay * by < math.cos(math.radians(cfg.edge_merge_deg)):
        return False
    (b0, b1) = r["b"]
    mx, my = (b0[0] + b1[0]) / 2, (b0[1] + b1[1]) / 2
    return abs(bx * mx + by * my - bc) <= cfg.shared_edge_max_gap


def flight_width(steps: list[dict], cfg: StairConfig) -> None:
    """The flight-width prior (``StairConfig.flight_width_prior``, ours), in place.

    A flight has one width: the median width of its treads not completed from a partial
    view (:func:`complete_partial_fronts`), when there are at least
    ``flight_width_min_treads`` (2) of them (most treads of a scan show both ends; a cut
    tread is narrower, but an outline merged with other points can be wider, hence the
    median; with two treads it is their mean, so one cut tread of two pulls it down). A
    tread narrower than that by more than
    ``flight_width_tolerance`` (3 cm) has an end out of view: its width becomes the
    flight's and ``width_seen`` keeps what it showed. Nothing else moves (the outline and
    the walking line stay the observed ones). Bench frames of seed 0, single scans, width
    over all matched treads (lidar scan-line / two-point, stereo scan-line / two-point):
    3.64 / 9.59 / 3.17 / 6.42 cm on 84e8867 (no prior), 1.54 / 2.32 / 2.27 / 1.56 cm with
    it. The median of the upper half of the widths gave 1.17 / 1.76 / 1.66 / 1.52 cm, but
    with 2 % lidar outliers it took over-wide treads (0.995 m) and the mission fell.
    """
    if not cfg.flight_width_prior:
        return
    tol = cfg.flight_width_tolerance
    seen = [r["width"] for r in steps if not r.get("partial")]
    if len(seen) < cfg.flight_width_min_treads:
        return
    width = statistics.median(seen)
    for r in steps:
        if r["width"] < width - tol:
            r["width_seen"], r["width"] = r["width"], width


def _turn(line_f, line_b) -> float:
    """Signed angle from the front edge's normal to the back edge's [rad]."""
    return math.atan2(
        line_f[0] * line_b[1] - line_f[1] * line_b[0],
        line_f[0] * line_b[0] + line_f[1] * line_b[1],
    )


__all__ = ["complete_partial_fronts", "edge_lines", "flight_width", "tread_record"]
