"""Tread outlines for the stair reconstruction: convex hulls, levels and their extents.

Helpers of :mod:`perception.stairs` (Oßwald et al. 2011, Sec. VI-B, stages 2 and 4: the
horizontal planes of one height level and the convex hulls that bound their edges). A
:class:`Level` is one candidate tread; :func:`prepare_outlines` stores its outline's
edges, and :func:`gaps_and_extents` measures, batched over all levels, how far outlines
are apart (separating axes) and how deep and wide each one is; :func:`within_gap` decides
which pieces of one height touch (float32, with a float64 fallback near the limit).

Conventions: world z up; outlines are counter-clockwise seen from above, in xy [m]; a
single plane's outline need not be convex (the lidar scan-line hulls of the closed-loop
scans turn back by up to 0.5 rad at some vertices), so the gaps take every vertex.
"""

from __future__ import annotations

import math

import numpy as np

from perception.planes.base import Plane

# ---------------------------------------------------------------- 2D polygon helpers


def convex_hull_xy(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of (N, 2) points."""
    pts = np.asarray(pts, float)
    if len(pts) < 3:
        return pts
    if len(pts) > 64:
        from scipy.spatial import ConvexHull, QhullError

        try:
            return pts[ConvexHull(pts).vertices]  # counter-clockwise in 2-D
        except (QhullError, ValueError):
            pass
    srt = pts[np.lexsort((pts[:, 1], pts[:, 0]))].tolist()
    lower: list = []
    upper: list = []
    for p in srt:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], p) <= 1e-15:
            lower.pop()
        lower.append(p)
    for p in reversed(srt):
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], p) <= 1e-15:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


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
        "_list",
        "_edge_lists",
    )

    def __init__(self, planes: list[Plane]):
        if len(planes) == 1:
            p = planes[0]
            normal = p.normal.tolist()
            point = p.centroid.tolist()
            self._poly, self._planes = p.polygon[:, :2], None
            weight = len(p.inliers)
        else:
            w = np.array([max(len(p.inliers), 1) for p in planes], float)
            n = w @ np.array([p.normal for p in planes])
            normal = (n / math.sqrt(n.dot(n))).tolist()  # as np.linalg.norm, less overhead
            point = (w @ np.array([p.centroid for p in planes]) / w.sum()).tolist()
            self._poly, self._planes = None, planes
            weight = int(w.sum())
        if normal[2] < 0:
            normal = [-v for v in normal]
        self.normal = normal
        self.offset = normal[0] * point[0] + normal[1] * point[1] + normal[2] * point[2]
        self.weight = weight
        self.z = point[2]
        self.cxy = (point[0], point[1])
        self.normals = self.lengths = None
        self._list = self._edge_lists = None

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
        self._poly, self._list, self._edge_lists = value, None, None
        self.normals = self.lengths = None

    def poly_list(self) -> list:
        """The outline as a list of [x, y] (cached)."""
        if self._list is None:
            self._list = self.poly.tolist()
        return self._list

    def edge_lists(self) -> tuple[list, list]:
        """The prepared outline's edge normals (as [nx, ny]) and lengths as lists (cached)."""
        if self._edge_lists is None:
            self._edge_lists = (self.normals.tolist(), self.lengths.tolist())
        return self._edge_lists

    def z_at(self, q):
        """Height of the level's plane above xy points (..., 2) [m]."""
        n = self.normal
        q = np.asarray(q, float)
        return (self.offset - n[0] * q[..., 0] - n[1] * q[..., 1]) / n[2]

    def z_xy(self, q) -> float:
        """Height of the level's plane above one xy point [m]."""
        n = self.normal
        return (self.offset - n[0] * q[0] - n[1] * q[1]) / n[2]


def prepare_outlines(levels: list[Level]) -> None:
    """Orient every outline counter-clockwise, drop repeated vertices, and store each
    level's edge lengths and unit outward normals (batched over all levels; levels
    already prepared are skipped)."""
    levels = [lv for lv in levels if lv.normals is None]
    if not levels:
        return
    L = len(levels)
    count = np.array([len(lv.poly) for lv in levels])
    start = np.zeros(L, dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    V = np.concatenate([lv.poly for lv in levels])
    nxt = np.arange(1, len(V) + 1)
    nxt[start + count - 1] = start
    W = V[nxt]
    E = W - V
    length = np.hypot(E[:, 0], E[:, 1])
    area = np.add.reduceat(V[:, 0] * W[:, 1] - W[:, 0] * V[:, 1], start)
    redo = [False] * L
    if area.min() < 0 or length.min() < 1e-9:
        # Rare: clockwise or repeated vertices. Fix those outlines and redo only them.
        for k, lv in enumerate(levels):
            sl = slice(start[k], start[k] + count[k])
            keep = length[sl] > 1e-9
            if not keep.all() and keep.sum() >= 3:
                lv.poly, redo[k] = lv.poly[keep], True
            if area[k] < 0:
                lv.poly, redo[k] = lv.poly[::-1], True
    N = E[:, ::-1] * np.array([1.0, -1.0]) / np.maximum(length, 1e-12)[:, None]
    bounds = np.append(start, len(V)).tolist()
    for k, lv in enumerate(levels):
        if not redo[k]:
            lo, hi = bounds[k], bounds[k + 1]
            lv.lengths, lv.normals = length[lo:hi], N[lo:hi]
            lv._edge_lists = None
    if any(redo):
        prepare_outlines([lv for lv, r in zip(levels, redo, strict=True) if r])


def gaps_and_extents(levels: list[Level]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairwise signed xy gaps (L, L) and per-level (narrowest, longest) extents [m] of
    :func:`prepare_outlines`-d levels, batched.

    Gaps by separating axes: the largest separation along the outward edge normals of
    either convex outline, a lower bound of the Euclidean distance that is exact unless the
    closest features are two corners; negative when the outlines overlap (minus the
    smallest penetration depth along those normals). Extents are the widths
    across each level's own edge normals (for a rectangle: its depth and its width).
    """
    L = len(levels)
    count = np.array([len(lv.poly) for lv in levels])
    start = np.zeros(L, dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    V = np.concatenate([lv.poly for lv in levels])
    N = np.concatenate([lv.normals for lv in levels])
    sup = np.einsum("ij,ij->i", V, N)
    # Vertex slabs as in within_gap: minima across slabs, the support subtracted after.
    vmax = int(count.max())
    slabs = start + np.minimum(np.arange(vmax)[:, None], count - 1)  # (vmax, L)
    low = (V[slabs.ravel()] @ N.T).reshape(vmax, L, len(V)).min(axis=0)  # (L, E)
    low -= sup  # low[b, e]: separation of level b from edge e's line
    G = np.maximum.reduceat(low, start, axis=1)  # G[b, a]: separation of b from a's edges
    own = -low[np.repeat(np.arange(L), count), np.arange(len(V))]  # widths across own edges
    narrow, longest = np.minimum.reduceat(own, start), np.maximum.reduceat(own, start)
    return np.maximum(G, G.T), narrow, longest


def within_gap(levels: list[Level], limit: float) -> np.ndarray:
    """(L, L) bool: the pairs of :func:`prepare_outlines`-d levels whose gap by
    :func:`gaps_and_extents` is at most ``limit`` [m], decided as that gap decides.

    The product runs in float32 (half the CPU time of float64 for the floor's 10-20
    pieces, the largest product of the reconstruction). Its rounding error is below
    ``13 u S`` with ``u = 2**-24`` and ``S`` the largest vertex coordinate magnitude [m]
    (conversions, two products, a sum and a difference, each within ``u`` of terms at
    most ``sqrt(2) S``); when any gap lies within ``1e-5 (1 + S)`` m of ``limit`` (ten
    times that bound), the float64 gaps decide instead, so the answer is always theirs.
    """
    L = len(levels)
    count = np.array([len(lv.poly) for lv in levels])
    start = np.zeros(L, dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    V = np.concatenate([lv.poly for lv in levels])
    N = np.concatenate([lv.normals for lv in levels])
    sup = np.einsum("ij,ij->i", V, N)
    # Vertices slab by slab: slab k holds every level's k-th vertex (its last one again
    # past its end, which leaves minima unchanged), so the minimum over each level's
    # vertices is an elementwise minimum across slabs (numpy's segmented reductions cost
    # ~25 ns a segment here, a fifth of this function with reduceat).
    vmax = int(count.max())
    slabs = start + np.minimum(np.arange(vmax)[:, None], count - 1)  # (vmax, L)
    D = V.astype(np.float32)[slabs.ravel()] @ N.astype(np.float32).T
    low = D.reshape(vmax, L, len(V)).min(axis=0)  # (L, E): level b's lowest along normal e
    low -= sup.astype(np.float32)  # after the minimum: rounding is monotone, same values
    G = np.maximum.reduceat(low, start, axis=1)  # G[b, a]: separation of b from a's edges
    gaps = np.maximum(G, G.T)
    margin = 1e-5 * (1.0 + float(np.abs(V).max()))
    if not (np.abs(gaps - limit) > margin).all():  # also when a gap is NaN
        return gaps_and_extents(levels)[0] <= limit
    return gaps <= limit


def extents_each(levels: list[Level]) -> tuple[np.ndarray, np.ndarray]:
    """(narrowest, longest) extents of :func:`prepare_outlines`-d levels, one level at a time."""
    narrow, longest = np.empty(len(levels)), np.empty(len(levels))
    for k, lv in enumerate(levels):
        proj = lv.poly @ lv.normals.T
        width = proj.max(axis=0) - proj.min(axis=0)
        narrow[k], longest[k] = width.min(), width.max()
    return narrow, longest


__all__ = [
    "Level",
    "convex_hull_xy",
    "extents_each",
    "gaps_and_extents",
    "within_gap",
    "prepare_outlines",
]
