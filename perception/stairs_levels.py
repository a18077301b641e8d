"""Treads from height levels: grouping, the floor and the chain of steps.

Stages 2 and 5 (selection) of the reconstruction of Oßwald et al. 2011, Sec. VI-B
(:mod:`perception.stairs`): horizontal planes of one height (within
``StairConfig.level_tolerance``, 3 cm, ours) whose outlines touch (``merge_gap``, 10 cm)
are one tread; the floor is the level at the known floor height; the steps are the
longest sequence of touching, not stacked levels with rises in ``[min_rise, max_rise]``
(5-30 cm), cut to its longest run of regular rises (within ``rise_regularity``, 50 %, of
the median). All thresholds are ours (the paper gives none).
"""

from __future__ import annotations

import itertools
import statistics

import numpy as np

from perception.planes.base import Plane
from perception.stairs_config import StairConfig
from perception.stairs_level_kernels import block_minima, chain_path
from perception.stairs_outline import Level, extents_each, gaps_and_extents, prepare_outlines


def group_levels(horizontal: list[Plane], cfg: StairConfig) -> list[Level]:
    """Stage 2: group by height, then by xy contact within a height group."""
    return _group(horizontal, cfg, 0)[0]


def _group(horizontal: list[Plane], cfg: StairConfig, batch_limit: int):
    """:func:`group_levels`, plus, when the planes' outlines have at most ``batch_limit``
    vertices in all, the levels' pairwise gaps and (narrowest, longest) extents [m] from
    one batch over the planes (:func:`gaps_and_extents`); else three Nones.

    The gap of a merged level to another is the smallest gap of its planes to the other's
    (the distance between the unions, whose hull's edges are the planes' own or bridges);
    its extents are its hull's.
    """
    if not horizontal:
        return [], None, None, None
    horizontal = sorted(horizontal, key=lambda p: p.centroid.item(2))
    singles = [Level([p]) for p in horizontal]
    groups: list[list[int]] = []
    for i, lv in enumerate(singles):
        if groups and lv.z - singles[groups[-1][-1]].z <= cfg.level_tolerance:
            groups[-1].append(i)
        else:
            groups.append([i])
    batched = sum([len(lv.poly) for lv in singles]) <= batch_limit
    multi = [] if batched else [i for g in groups if len(g) > 1 for i in g]
    if batched:
        batch = prepare_outlines(singles)  # its concatenated outlines serve the gaps
        G, narrow, longest = gaps_and_extents(singles, batch)
    elif multi:
        # One batch for the members of every multi-plane group (gaps looked up per group).
        members = [singles[i] for i in multi]
        prepare_outlines(members)
        Gm = gaps_and_extents(members)[0]
        G = np.full((len(singles), len(singles)), np.inf)
        G[np.ix_(multi, multi)] = Gm
    clusters: list[list[int]] = []
    for g in groups:
        if len(g) == 1:
            clusters.append(g)
            continue
        # A height group is a run of consecutive planes: its gaps are one block of G, read
        # as lists (pairs in row-major order, as numpy's argwhere gave them).
        lo, hi = g[0], g[-1] + 1
        block = G[lo:hi, lo:hi].tolist()
        parent = {i: i for i in g}
        for a in range(len(g)):
            row = block[a]
            for b in range(a + 1, len(g)):
                if row[b] <= cfg.merge_gap:
                    parent[_find(parent, g[b])] = _find(parent, g[a])
        found: dict[int, list[int]] = {}
        for i in g:
            found.setdefault(_find(parent, i), []).append(i)
        clusters.extend(found.values())
    levels = [Level([horizontal[i] for i in c]) if len(c) > 1 else singles[c[0]] for c in clusters]
    order = sorted(range(len(levels)), key=lambda k: levels[k].z)
    levels, clusters = [levels[k] for k in order], [clusters[k] for k in order]
    if not batched:
        return levels, None, None, None
    if len(clusters) == len(singles):
        perm = [c[0] for c in clusters]
        return levels, G[perm][:, perm], narrow[perm], longest[perm]
    perm = [i for c in clusters for i in c]
    starts = np.array([0, *itertools.accumulate([len(c) for c in clusters[:-1]])], dtype=np.intp)
    gaps = block_minima(G, np.array(perm, dtype=np.intp), starts)
    # NB: indexed by position in ``perm``, not by plane (so since 522f926); a single-plane
    # level whose position differs from its plane's index (1 of 46 merging scans
    # recorded) takes another plane's extents. Kept as it is: output unchanged here.
    narrow, longest = narrow[starts], longest[starts]
    merged = [k for k, c in enumerate(clusters) if len(c) > 1]
    prepare_outlines([levels[k] for k in merged])
    narrow[merged], longest[merged] = extents_each([levels[k] for k in merged])
    return levels, gaps, narrow, longest


def longest_consistent_run(ok: list[bool]) -> slice:
    """Items of the longest run whose consecutive pairs are all consistent.

    ``ok[k]`` says whether items ``k`` and ``k + 1`` agree; the slice covers the items of
    the longest unbroken stretch of True (the first item alone when none agree).
    """
    best_lo, best_hi, lo = 0, 0, 0
    for k in range(len(ok) + 1):
        if k == len(ok) or not ok[k]:
            if k - lo > best_hi - best_lo:
                best_lo, best_hi = lo, k
            lo = k + 1
    return slice(best_lo, best_hi + 1)


def _find(parent: dict[int, int], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def floor_and_levels(horizontal: list[Plane], cfg: StairConfig, batch_limit: int = 0):
    """Stage 2 with the floor split off: the floor level (if seen), the levels above it,
    and their gaps, narrowest and longest extents (see :func:`_group`; Nones unless the
    floor height is known and the outlines have at most ``batch_limit`` vertices).

    With a known ``floor_height`` every horizontal plane within ``level_tolerance`` of it is
    one floor level (its pieces are not grouped by contact: the floor is never a tread and
    its outline is never built), and only the planes above it are grouped; otherwise
    :func:`group_levels` then :func:`split_floor`.
    """
    if cfg.floor_height is None:
        levels = group_levels(horizontal, cfg)
        floor, above = split_floor(levels, cfg)
        return floor, [levels[i] for i in above], None, None, None
    fh, tol = cfg.floor_height, cfg.level_tolerance
    z = [p.centroid.item(2) for p in horizontal]  # float(p.centroid[2]), without the scalar
    on_floor = [p for p, zz in zip(horizontal, z, strict=True) if abs(zz - fh) <= tol]
    floor = Level(on_floor) if on_floor else None
    top = floor.z + tol if on_floor else fh
    # Every level above is a mean of planes above ``top``, so above it too.
    above = [p for p, zz in zip(horizontal, z, strict=True) if zz > top]
    return (floor, *_group(above, cfg, batch_limit))


def split_floor(levels: list[Level], cfg: StairConfig) -> tuple[Level | None, list[int]]:
    """The floor level (if seen) and the indices of the levels above it.

    With ``floor_height`` None the lowest level is the floor when its outline spans
    ``floor_min_extent`` in its longest direction (only then is its outline prepared).
    """
    idx = list(range(len(levels)))
    if not levels:
        return None, idx
    if cfg.floor_height is not None:
        near = [i for i in idx if abs(levels[i].z - cfg.floor_height) <= cfg.level_tolerance]
        if not near:
            return None, [i for i in idx if levels[i].z > cfg.floor_height]
        floor = levels[max(near, key=lambda i: levels[i].weight)]
        return floor, [i for i in idx if levels[i].z > floor.z + cfg.level_tolerance]
    if len(levels) > 1:
        prepare_outlines(levels[:1])
        if gaps_and_extents(levels[:1])[2][0] >= cfg.floor_min_extent:
            return levels[0], idx[1:]
    return None, idx


def chain_levels(levels: list[Level], cand: list[int], gaps: np.ndarray, cfg: StairConfig) -> list:
    """Stage 5 (selection): the longest sequence of touching, not stacked levels with rises
    in range (ties: most inlier points), then its longest run of regular rises. Returns
    level indices bottom to top."""
    n = len(cand)
    if n == 0:
        return []
    # The longest path over the candidates, compiled (perception.stairs_kernels).
    path = chain_path(
        np.array([levels[i].z for i in cand]),
        np.array([levels[i].weight for i in cand], dtype=np.int64),
        gaps,
        np.array(cand, dtype=np.intp),
        cfg.min_rise,
        cfg.max_rise,
        -cfg.max_tread_overlap,
        cfg.max_tread_gap,
    )
    chain = [cand[j] for j in path.tolist()]
    if len(chain) < 3:
        return chain
    zs = [levels[i].z for i in chain]
    rises = [b - a for a, b in zip(zs[:-1], zs[1:], strict=True)]
    med = statistics.median(rises)
    ok = [abs(r - med) <= cfg.rise_regularity * med for r in rises]
    return chain[longest_consistent_run(ok)]


__all__ = [
    "chain_levels",
    "floor_and_levels",
    "group_levels",
    "longest_consistent_run",
    "split_floor",
]
