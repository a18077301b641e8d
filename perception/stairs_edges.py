"""Edges of a tread: risers, riser-tread intersection lines, outline sides, bounded edges.

Stages 3 and 4 of the reconstruction of Oßwald et al. 2011, Sec. VI-B
(:mod:`perception.stairs`): a vertical plane is a riser when short (at most
``max_riser_height``, 40 cm) and wide enough (``min_riser_width``, 10 cm) and its top lies
at a tread's height (``riser_top_tolerance``, 5 cm); the tread's front edge is the line
where its plane meets its riser's plane; without a riser, the straight side of the
outline facing the expected direction (``edge_search_deg``, 50 deg; sides within
``edge_merge_deg``, 8 deg, form one side); each edge line is bounded by the outline
vertices within ``edge_band`` (5 cm) of it and by the riser's ends. Thresholds are ours.

Conventions: edge lines are ``n . q = c`` in xy with unit ``n`` [m].
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from perception.planes.base import Plane
from perception.stairs_config import StairConfig
from perception.stairs_edge_kernels import (
    bounded_edge,
    line_offsets,
    riser_extents,
    riser_heights,
    straight_side,
    support_offset,
)
from perception.stairs_outline import Level
from perception.stairs_risers import crease_angle


class Riser:
    """A vertical plane that may be a riser: its xy line ``n_xy . q = c_xy``, its heights,
    and the extents along the line of its outline's top and bottom vertices."""

    __slots__ = (
        "normal",
        "offset",
        "centroid",
        "n_xy",
        "c_xy",
        "zmin",
        "zmax",
        "width",
        "top",
        "bottom",
        "polygon",
        "d_xy",
    )

    def __init__(self, plane: Plane, normal: list, n_xy: tuple, z: list, t: tuple, top, bottom):
        """``normal``: ``plane.normal.tolist()``; ``n_xy``: its xy part over Python's
        ``math.hypot`` of it; ``z``: the polygon's lowest and highest vertex height [m];
        ``t``, ``top``, ``bottom``: extents along the line (see the class) [m]."""
        self.normal = tuple(normal)
        self.offset = float(plane.offset)
        self.n_xy = n_xy
        cx, cy, cz = self.centroid = tuple(plane.centroid.tolist())
        self.c_xy = n_xy[0] * cx + n_xy[1] * cy
        self.zmin, self.zmax = z
        self.width = t[1] - t[0]
        self.top, self.bottom = top, bottom
        self.polygon = plane.polygon
        self.d_xy = (-n_xy[1], n_xy[0])

    def reaches_below(self, z: float, min_width: float) -> bool:
        """Whether the riser's outline reaches below height ``z`` [m] over at least
        ``min_width`` [m] along its line: the test of its bottom against the level under its
        tread. Ours (issue #5): the outline is the hull of the inliers, so one stray return
        (an outlier, a mixed pixel) sets ``zmin``; a single outline vertex, or several within
        less than ``min_width`` (``min_riser_width``, 10 cm) along the line, below ``z`` are
        such returns, not a plane reaching down (a wall or post behind the tread, whose
        outline's bottom spans its width). Lidar two-point, seed 5, ``seed0_tread3``: the
        riser at 1.08 m (846 of its 1162 points) had one return at 0.86 m, 9 cm under the
        tread below, and was refused; the next tread took an 8-pieces-worth narrower plane
        9.5 deg off, depth errors -5.4 / +5.7 cm."""
        if self.zmin >= z:
            return False
        dx, dy = self.d_xy
        along = [dx * v[0] + dy * v[1] for v in self.polygon.tolist() if v[2] < z]
        return max(along) - min(along) >= min_width


def make_risers(vertical: list[Plane], heights: list[float], cfg: StairConfig) -> list[Riser]:
    """Vertical planes short and wide enough to be risers, whose top is at one of the
    tread ``heights`` [m] (heights and extents in two compiled batches,
    :func:`perception.stairs_kernels.riser_heights` and ``riser_extents``)."""
    if not vertical or not heights:
        return []
    polys = [p.polygon for p in vertical]
    sizes = [len(p) for p in polys]
    counts = np.array(sizes, dtype=np.intp)
    starts = np.array([0, *itertools.accumulate(sizes[:-1])], dtype=np.intp)
    P = np.concatenate(polys)
    z, keep = riser_heights(
        P,
        starts,
        counts,
        np.array(heights, dtype=float),
        cfg.max_riser_height,
        cfg.riser_top_tolerance,
    )
    if not len(keep):
        return []
    kept = keep.tolist()
    # The line direction perpendicular to the normal in xy, by Python's math.hypot (the
    # compiled hypot is the C library's, which may differ in the last bit).
    normals = [vertical[k].normal.tolist() for k in kept]
    px, py = [], []
    for nx, ny, _ in normals:
        h = math.hypot(nx, ny)
        px.append(-ny / h)
        py.append(nx / h)
    ext = riser_extents(
        P, starts, counts, keep, np.array(px), np.array(py), z, cfg.edge_band
    ).tolist()
    zs = z.tolist()
    out = []
    for k, normal, x, y, (t0, t1, a0, a1, b0, b1) in zip(kept, normals, px, py, ext, strict=True):
        if t1 - t0 < cfg.min_riser_width:
            continue
        # n_xy = (nx / h, ny / h) = (py, -px): the negation is exact
        out.append(Riser(vertical[k], normal, (y, -x), zs[k], (t0, t1), (a0, a1), (b0, b1)))
    return out


def attach_risers(
    chain: list[Level],
    risers: list[Riser],
    floor: Level | None,
    viewpoint: tuple[float, float] | None,
    cfg: StairConfig,
) -> list:
    """Front riser per tread: its top at the tread's height, its bottom not below the
    level under it, its line along the outline, the tread behind it and the tread below
    (for the first tread: the viewpoint, when given) in front of it; of several such
    risers, those within ``riser_crease_deg`` of the best fit to the crease
    (:func:`perception.stairs_risers.crease_angle`), the widest wins."""
    out: list[Riser | None] = [None] * len(chain)
    for k, lv in enumerate(chain):
        below = chain[k - 1] if k > 0 else floor
        # In front of the riser: the tread below, or for the first one the sensor (the
        # floor's centroid may lie anywhere, even under the flight).
        ref = chain[k - 1].cxy if k > 0 else viewpoint
        passed = []  # (riser, mean offset of the tread's outline from its line)
        for r in risers:
            if abs(r.zmax - lv.z) > cfg.riser_top_tolerance:
                continue
            if below is not None and r.reaches_below(
                below.z - cfg.riser_top_tolerance, cfg.min_riser_width
            ):
                continue
            (nx, ny), c = r.n_xy, r.c_xy
            near, side = line_offsets(lv.poly, nx, ny, c)  # nearest and mean offset [m]
            if near > cfg.riser_max_distance or abs(side) < cfg.edge_band:
                continue
            if ref is not None and (nx * ref[0] + ny * ref[1] - c) * side > 0:
                continue  # the tread and what lies below it are on the same side
            passed.append((r, side))
        if len(passed) > 1 and cfg.riser_crease_deg is not None:
            passed = _near_crease(passed, lv, chain[k - 1] if k > 0 else None, cfg)
        best_w = 0.0
        for r, _ in passed:  # the widest, the first of equal widths
            if r.width > best_w:
                out[k], best_w = r, r.width
    return out


def _near_crease(passed: list, lv: Level, lower: Level | None, cfg: StairConfig) -> list:
    """The risers of ``passed`` within ``riser_crease_deg`` of the one nearest the crease
    between ``lv`` and the tread ``lower`` below it (all of them when the tread has no
    straight side facing the widest riser). The facing sides are searched once, about
    the widest riser's normal (within ``edge_search_deg``, 50 deg: the risers passing the
    tests face the same side)."""
    ref, side = max(passed, key=lambda rs: rs[0].width)  # the first of equal widths
    nx, ny = ref.n_xy
    # Lines within half the tolerance of the widest one are within the tolerance of each
    # other, and then of each other's angle to any crease (angles between lines obey the
    # triangle inequality): none would be dropped, the sides need not be searched.
    cos_half = math.cos(0.5 * math.radians(cfg.riser_crease_deg))
    if all(abs(r.n_xy[0] * nx + r.n_xy[1] * ny) >= cos_half for r, _ in passed):
        return passed
    s = -1.0 if side > 0 else 1.0  # from the tread towards the riser
    sides = [hull_line(lv, (s * nx, s * ny), cfg, cfg.edge_search_deg)]
    if lower is not None:
        sides.append(hull_line(lower, (-s * nx, -s * ny), cfg, cfg.edge_search_deg))
    sides = [None if h is None else h[:2] for h in sides]
    angles = [crease_angle(r.n_xy, sides) for r, _ in passed]
    if angles[0] is None:
        return passed
    limit = min(angles) + math.radians(cfg.riser_crease_deg)
    return [rs for rs, a in zip(passed, angles, strict=True) if a <= limit]


def riser_line(
    lv: Level, r: Riser, toward, *, vertical: bool = False
) -> tuple[float, float, float]:
    """xy line ``(nx, ny, c)`` where a tread plane meets a riser plane, ``n`` towards ``toward``.

    Substituting the tread's height ``z(x, y)`` into the riser's plane equation gives it.
    With ``vertical`` (``StairConfig.vertical_risers``) the riser is first made
    perpendicular to the tread (vertical when the tread is horizontal): its normal loses
    its part along the tread's normal, and the plane passes through the riser's centroid.
    """
    nt = lv.normal
    if vertical:
        nr0 = r.normal
        d = nr0[0] * nt[0] + nr0[1] * nt[1] + nr0[2] * nt[2]
        nr = (nr0[0] - d * nt[0], nr0[1] - d * nt[1], nr0[2] - d * nt[2])
        cx, cy, cz = r.centroid
        offset = nr[0] * cx + nr[1] * cy + nr[2] * cz
    else:
        nr, offset = r.normal, r.offset
    k = nr[2] / nt[2]
    ax, ay, b = nr[0] - k * nt[0], nr[1] - k * nt[1], offset - k * lv.offset
    s = math.hypot(ax, ay)
    if ax * toward[0] + ay * toward[1] < 0:
        s = -s
    return ax / s, ay / s, b / s


def hull_line(
    lv: Level, outward, cfg: StairConfig, window_deg: float
) -> tuple[float, float, float, float] | None:
    """The straight side of a tread's outline, among those whose outward normal is within
    ``window_deg`` of ``outward``, with the most length.

    Returns ``(nx, ny, c, length)``: the supporting line ``n . q = c`` with ``n`` the side's
    outward normal, and the side's length [m]; None when the outline has fewer than 3
    edges or no edge within the window.
    """
    if len(lv.normals) < 3:
        return None
    window = math.cos(math.radians(window_deg))
    merge = math.cos(math.radians(cfg.edge_merge_deg))
    found, nx, ny, total = straight_side(
        lv.normals, lv.lengths, outward[0], outward[1], window, merge
    )
    if not found:
        return None
    h = math.hypot(nx, ny)  # Python's hypot (the compiled one is the C library's)
    nx, ny = nx / h, ny / h
    c = support_offset(lv.poly, nx, ny)  # the farthest vertex along n (compiled)
    return nx, ny, c, total


def edge_segment(lv: Level, line, riser: Riser | None, band: float, *, front: bool):
    """Stage 4: the edge line bounded by the outline vertices near it and the riser's ends.

    Returns ((x0, y0), (x1, y1), far): endpoints ordered along ``d = perp(n)`` and the
    outline's largest distance beyond the line along ``n`` [m]. Compiled in one pass
    (:func:`perception.stairs_edge_kernels.bounded_edge`: the vertices within ``band``,
    the ends of the riser's top or bottom edge projected on ``d``, the first of equal
    values kept).
    """
    nx, ny, c = line
    if riser is None:
        x0, y0, x1, y1, far = bounded_edge(lv.poly, nx, ny, c, band, False, 0.0, 0.0, 0.0, 0.0, 0.0)
    else:
        (rnx, rny), rc = riser.n_xy, riser.c_xy
        r0, r1 = riser.top if front else riser.bottom
        x0, y0, x1, y1, far = bounded_edge(lv.poly, nx, ny, c, band, True, rnx, rny, rc, r0, r1)
    return (x0, y0), (x1, y1), far


def share_outline_edges(
    chain: list[Level], lines: list, max_gap: float, max_deg: float, *, both: bool = True
) -> None:
    """One edge between two treads whose facing sides both come from their outlines.

    A tread's back side and the next tread's front side are the same line in the world
    (the riser between them, unseen). Each outline is pushed out by the range noise along
    the beams: the lower tread's beyond the riser (the riser's lowest returns fall within
    the tread plane's tolerance), the upper tread's in front of its nosing. When the two
    lines are within ``max_deg`` [deg] of parallel and ``max_gap`` [m] of each other,
    both (``both``; else only the upper tread's front side) are replaced, in place, by the
    line midway (the bisector of the two).

    Args:
        chain: Treads bottom to top.
        lines: Per tread ``[line_f, src_f, line_b, src_b, front_seg]`` or None (see
            :func:`perception.stairs_treads.edge_lines`); normals along the ascent.
        max_gap: Largest distance between the two lines [m].
        max_deg: Largest angle between them [deg].
    """
    cos_max = math.cos(math.radians(max_deg))
    for k in range(len(lines) - 1):
        lo, hi = lines[k], lines[k + 1]
        if lo is None or hi is None or lo[3] != "outline" or hi[1] != "outline":
            continue
        (ax, ay, ac), (bx, by, bc) = lo[2], hi[0]
        if ax * bx + ay * by < cos_max:
            continue
        # Distance between the lines at the point of the back line nearest the midpoint
        # of the two treads' centroids.
        mx = 0.5 * (chain[k].cxy[0] + chain[k + 1].cxy[0])
        my = 0.5 * (chain[k].cxy[1] + chain[k + 1].cxy[1])
        h = ac - (ax * mx + ay * my)
        qx, qy = mx + h * ax, my + h * ay
        if abs(bx * qx + by * qy - bc) > max_gap:
            continue
        nx, ny = ax + bx, ay + by
        s = math.hypot(nx, ny)
        mid = (nx / s, ny / s, (ac + bc) / s)
        hi[0] = mid
        if both:
            lo[2] = mid
        if len(hi) > 4:
            hi[4] = None  # a front edge segment computed for the old line


__all__ = [
    "Riser",
    "attach_risers",
    "edge_segment",
    "hull_line",
    "make_risers",
    "riser_line",
    "share_outline_edges",
]
