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

import statistics

import numpy as np

from perception.planes.base import Plane
from perception.stairs_config import StairConfig
from perception.stairs_outline import Level, gaps_and_extents, prepare_outlines, within_gap


def group_levels(horizontal: list[Plane], cfg: StairConfig) -> list[Level]:
    """Stage 2: group by height, then by xy contact within a height group."""
    horizontal = sorted(horizontal, key=lambda p: float(p.centroid[2]))
    singles = [Level([p]) for p in horizontal]
    groups: list[list[int]] = []
    for i, lv in enumerate(singles):
        if groups and lv.z - singles[groups[-1][-1]].z <= cfg.level_tolerance:
            groups[-1].append(i)
        else:
            groups.append([i])
    prepare_outlines(singles)  # one batch; merged levels are prepared when needed
    if all(len(g) == 1 for g in groups):
        return singles
    levels = []
    for g in groups:
        if len(g) == 1:
            levels.append(singles[g[0]])
            continue
        close = within_gap([singles[i] for i in g], cfg.merge_gap).tolist()
        parent = {i: i for i in g}
        # Pairs in row-major order over the upper triangle, in plain Python (a few
        # hundred at most: numpy's per-call overhead would dominate).
        for a, row in enumerate(close):
            for b in range(a + 1, len(row)):
                if row[b]:
                    parent[_find(parent, g[b])] = _find(parent, g[a])
        clusters: dict[int, list[int]] = {}
        for i in g:
            clusters.setdefault(_find(parent, i), []).append(i)
        levels.extend(
            Level([horizontal[i] for i in c]) if len(c) > 1 else singles[c[0]]
            for c in clusters.values()
        )
    return sorted(levels, key=lambda lv: lv.z)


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
    gaps_l = gaps[np.ix_(cand, cand)].tolist()
    z = [levels[i].z for i in cand]
    w = [levels[i].weight for i in cand]
    best = [(1, w[j]) for j in range(n)]
    prev = [-1] * n
    lo_rise, hi_rise = cfg.min_rise, cfg.max_rise
    lo_gap, hi_gap = -cfg.max_tread_overlap, cfg.max_tread_gap
    for j in range(n):
        for i in range(j):
            if not lo_rise <= z[j] - z[i] <= hi_rise:
                continue
            score = (best[i][0] + 1, best[i][1] + w[j])
            if score > best[j] and lo_gap <= gaps_l[i][j] <= hi_gap:
                best[j], prev[j] = score, i
    j = max(range(n), key=lambda k: best[k])
    chain = []
    while j >= 0:
        chain.append(cand[j])
        j = prev[j]
    chain.reverse()
    if len(chain) < 3:
        return chain
    zs = [levels[i].z for i in chain]
    rises = [b - a for a, b in zip(zs[:-1], zs[1:], strict=True)]
    med = statistics.median(rises)
    ok = [abs(r - med) <= cfg.rise_regularity * med for r in rises]
    return chain[longest_consistent_run(ok)]


__all__ = ["chain_levels", "group_levels", "longest_consistent_run", "split_floor"]
