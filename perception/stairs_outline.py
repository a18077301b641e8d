"""Tread outlines for the stair reconstruction: convex hulls, levels and their extents.

Helpers of :mod:`perception.stairs` (Oßwald et al. 2011, Sec. VI-B, stages 2 and 4: the
horizontal planes of one height level and the convex hulls that bound their edges). A
:class:`Level` is one candidate tread; :func:`prepare_outlines` stores its outline's
edges, and :func:`gaps_and_extents` measures, batched over all levels, how far outlines
are apart (separating axes) and how deep and wide each one is.

Conventions: world z up; outlines are convex, counter-clockwise seen from above, in xy [m].
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from perception.planes.base import Plane
from perception.stairs_kernels import (
    NOT_HULLED,
    PREPARED,
    REPEATED,
    monotone_chain,
    prepare_batch,
    projection_extents,
    support_gaps,
)

# ---------------------------------------------------------------- 2D polygon helpers


def convex_hull_xy(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of (N, 2) finite points [m] (Andrew's monotone chain,
    :func:`perception.stairs_kernels.monotone_chain`, O(N^2) insertion sort: fine for
    outlines of a few hundred vertices, not for raw inliers). Fewer than 3 points come
    back as given; collinear points give the two end points."""
    pts = np.asarray(pts, float)
    if len(pts) < 3:
        return pts
    return pts[monotone_chain(pts)]


# ---------------------------------------------------------------- intermediate records


class Level:
    """One candidate tread: same-height, touching horizontal planes merged.

    The edge arrays (``lengths``, ``normals``) are filled, for all levels at
    once, by :func:`prepare_outlines`. The outline of merged planes (their convex hull)
    is computed on first use: the floor and levels below it never need one.
    """

    __slots__ = (
        "z",
        "cxy",
        "_poly",
        "_planes",
        "normal",
        "offset",
        "weight",
        "lengths",
        "normals",
    )

    def __init__(self, planes: list[Plane]):
        if len(planes) == 1:
            p = planes[0]
            nx, ny, nz = p.normal.tolist()
            px, py, pz = p.centroid.tolist()
            self._poly, self._planes = p.polygon[:, :2], None
            self.weight = len(p.inliers)
        else:
            (nx, ny, nz), (px, py, pz), self.weight = _weighted_mean(planes)
            self._poly, self._planes = None, planes
        if nz < 0:
            nx, ny, nz = -nx, -ny, -nz
        self.normal = [nx, ny, nz]
        self.offset = nx * px + ny * py + nz * pz
        self.z = pz
        self.cxy = (px, py)
        self.normals = self.lengths = None

    @property
    def poly(self) -> np.ndarray:
        """The outline (V, 2) in xy [m]: the plane's polygon, or the convex hull of the
        merged planes' polygons."""
        if self._poly is None:
            pts = np.concatenate([np.asarray(p.polygon)[:, :2] for p in self._planes])
            self._poly = convex_hull_xy(pts)
        return self._poly

    @poly.setter
    def poly(self, value: np.ndarray) -> None:
        self._poly = value
        self.normals = self.lengths = None

    def z_at(self, q):
        """Height of the level's plane above xy points (..., 2) [m]."""
        n = self.normal
        q = np.asarray(q, float)
        return (self.offset - n[0] * q[..., 0] - n[1] * q[..., 1]) / n[2]

    def z_xy(self, q) -> float:
        """Height of the level's plane above one xy point [m]."""
        n = self.normal
        return (self.offset - n[0] * q[0] - n[1] * q[1]) / n[2]


def _weighted_mean(planes: list[Plane]) -> tuple:
    """The inlier-weighted unit normal, point [m] and weight (int) of :class:`Level`'s
    merge, summed in Python floats (numpy's per-call overhead made a merge of two planes
    cost about 24 us; these are 8 us). A plane without inliers weighs 1. NaN normal when
    the normals cancel."""
    sx = sy = sz = cx = cy = cz = 0.0
    weight = 0
    for p in planes:
        count = len(p.inliers) or 1
        w = float(count)
        a, b, d = p.normal.tolist()
        e, f, g = p.centroid.tolist()
        sx, sy, sz = sx + a * w, sy + b * w, sz + d * w
        cx, cy, cz = cx + e * w, cy + f * w, cz + g * w
        weight += count
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    if norm == 0.0:
        normal = (math.nan, math.nan, math.nan)
    else:
        normal = (sx / norm, sy / norm, sz / norm)
    return normal, (cx / weight, cy / weight, cz / weight), weight


def prepare_outlines(levels: list[Level]) -> tuple | None:
    """Orient every outline counter-clockwise, drop repeated vertices, replace dented
    outlines by their convex hulls, and store each level's edge lengths and unit
    outward normals (batched over all levels; levels already prepared are skipped).

    Returns:
        When every level was prepared by one compiled batch, ``(V, N, start, count)``: the
        outlines and their edge normals concatenated (what :func:`gaps_and_extents` takes
        as ``batch``); else None.
    """
    everyone = len(levels)
    levels = [lv for lv in levels if lv.normals is None]
    if not levels:
        return None
    L = len(levels)
    polys = [lv.poly for lv in levels]
    counts = [len(p) for p in polys]
    start = np.array([0, *itertools.accumulate(counts[:-1])], dtype=np.intp)
    # Both passes in one compiled call (perception.stairs_kernels.prepare_batch):
    # clockwise outlines are taken in reverse order (same vertices, so no new repeats);
    # outlines with reflex vertices (an outline projected onto a tilted plane may dent by a
    # fraction of a millimetre) become their convex hulls, as the gaps need.
    V = np.concatenate(polys)
    status, ints, geom = prepare_batch(V, start, np.array(counts, dtype=np.intp), len(V))
    rows = ints.tolist()  # per outline: flip, dented, fixed, start2, count2
    O, N, length = geom[:, 0:2], geom[:, 2:4], geom[:, 4]
    if status == PREPARED:  # the common case, in one pass (a fixed outline's are O's)
        for lv, poly, (flip, _, fixed, lo, c) in zip(levels, polys, rows, strict=True):
            if fixed:
                lv._poly = O[lo : lo + c]
            elif flip:
                lv._poly = poly[::-1]
            lv.lengths, lv.normals = length[lo : lo + c], N[lo : lo + c]
        return (O, N, ints[:, 3], ints[:, 4]) if L == everyone else None
    for k, row in enumerate(rows):
        if row[0]:
            levels[k]._poly = polys[k][::-1]
    if status in (REPEATED, NOT_HULLED):  # repeated vertices (rare); NOT_HULLED: none here,
        # as every outline is within the kernel's hull_max
        return _prepare_each(levels)
    for k, (_, _, fixed, lo, c) in enumerate(rows):  # STILL_DENTED: the rest, one by one
        if fixed:
            levels[k]._poly = O[lo : lo + c]
    return _prepare_each(levels)


def _prepare_each(levels: list[Level]) -> None:
    """:func:`prepare_outlines` one level at a time, dropping every repeated vertex."""
    for lv in levels:
        poly = lv.poly
        while len(poly) > 3:
            e = np.roll(poly, -1, 0) - poly
            keep = np.hypot(e[:, 0], e[:, 1]) >= 1e-9
            if keep.all() or keep.sum() < 3:
                break
            poly = poly[keep]
        lv.poly = poly
        e = np.roll(poly, -1, 0) - poly
        length = np.hypot(e[:, 0], e[:, 1])
        lv.lengths = length
        lv.normals = e[:, ::-1] * np.array([1.0, -1.0]) / np.maximum(length, 1e-12)[:, None]


def gaps_and_extents(
    levels: list[Level], batch: tuple | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairwise signed xy gaps (L, L) and per-level (narrowest, longest) extents [m] of
    :func:`prepare_outlines`-d levels, batched (``batch``: what :func:`prepare_outlines`
    returned for these levels, their outlines and normals already concatenated).

    Gaps by separating axes: the largest separation along the outward edge normals of
    either convex outline, a lower bound of the Euclidean distance that is exact unless the
    closest features are two corners; negative when the outlines overlap (minus the
    smallest penetration depth along those normals). Extents are the widths
    across each level's own edge normals (for a rectangle: its depth and its width).

    Each separation needs the vertex of the other outline farthest against the edge
    normal: on a counter-clockwise convex outline the outward edge normals turn
    monotonically, and the vertex after edge ``k`` is the farthest for every direction
    between normals ``k`` and ``k + 1``, so one sorted search over all levels' normal
    angles finds it (E x L look-ups instead of the E x V product of
    :func:`gaps_and_extents_dense`; the same values), compiled in
    :func:`perception.stairs_kernels.support_gaps`.
    """
    if batch is not None:
        V, N, start, count = batch
    else:
        sizes = [len(lv.poly) for lv in levels]
        count = np.array(sizes, dtype=np.intp)
        start = np.array([0, *itertools.accumulate(sizes[:-1])], dtype=np.intp)
        V = np.concatenate([lv.poly for lv in levels])
        N = np.concatenate([lv.normals for lv in levels])
    # The searches, separations and reductions in one compiled loop
    # (perception.stairs_kernels), on numpy's arctan2 of the normals.
    out = support_gaps(V, N, np.arctan2(N[:, 1], N[:, 0]), start, count)
    L = len(out) - 2
    return out[:L], out[L], out[L + 1]


def gaps_and_extents_dense(levels: list[Level]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`gaps_and_extents` by the dense (edges x vertices) product: the reference
    the support-vertex search is tested against."""
    L = len(levels)
    count = np.array([len(lv.poly) for lv in levels])
    start = np.zeros(L, dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    V = np.concatenate([lv.poly for lv in levels])
    N = np.concatenate([lv.normals for lv in levels])
    sup = np.einsum("ij,ij->i", V, N)
    # Edge-major (E, V) so that both reductions run along contiguous memory.
    D = N @ V.T
    D -= sup[:, None]
    MT = np.minimum.reduceat(D, start, axis=1)  # (E, L): min outside distance
    GT = np.maximum.reduceat(MT, start, axis=0)  # GT[a, b]: separation of b from a's edges
    own = -MT[np.arange(len(V)), np.repeat(np.arange(L), count)]  # widths across own edges
    narrow, longest = np.minimum.reduceat(own, start), np.maximum.reduceat(own, start)
    return np.maximum(GT, GT.T), narrow, longest


def extents_padded(levels: list[Level]) -> tuple[np.ndarray, np.ndarray]:
    """(narrowest, longest) extents of :func:`prepare_outlines`-d levels, batched: outlines
    and edge normals padded to the largest outline by repeating their first entry (which
    changes no extent)."""
    L = len(levels)
    if L == 0:
        return np.empty(0), np.empty(0)
    count = np.array([len(lv.poly) for lv in levels])
    start = np.zeros(L, dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    m = int(count.max())
    col = np.arange(m)
    idx = start[:, None] + np.where(col < count[:, None], col, 0)  # (L, m)
    V = np.concatenate([lv.poly for lv in levels])[idx]  # (L, m, 2)
    N = np.concatenate([lv.normals for lv in levels])[idx]
    proj = np.einsum("lvk,lek->lve", V, N)
    width = proj.max(axis=1) - proj.min(axis=1)  # (L, m): across each edge normal
    return width.min(axis=1), width.max(axis=1)


def extents_each(levels: list[Level]) -> tuple[np.ndarray, np.ndarray]:
    """(narrowest, longest) extents of :func:`prepare_outlines`-d levels, one level at a time."""
    narrow, longest = np.empty(len(levels)), np.empty(len(levels))
    for k, lv in enumerate(levels):
        # numpy's product (BLAS may fuse its multiply-adds), reductions compiled
        narrow[k], longest[k] = projection_extents(lv.poly @ lv.normals.T)
    return narrow, longest


__all__ = [
    "Level",
    "convex_hull_xy",
    "extents_each",
    "extents_padded",
    "gaps_and_extents",
    "gaps_and_extents_dense",
    "prepare_outlines",
]
