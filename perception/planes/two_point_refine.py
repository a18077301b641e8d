"""Merging of co-planar segments and the final point reassignment of ``two_point``.

Step 6 of improved two-point random sampling (Oßwald, Gutmann, Hornung and Bennewitz,
Humanoids 2011, Sec. V-B): merge spatially adjacent segments whose normals differ by at
most 11 deg and whose offsets differ by at most 3 cm (paper's values).

Then, ours (:func:`reassign`): each point goes to the nearest plane among those occupying
its neighbourhood, if within ``trim_sigmas`` robust sigmas of it (at least half a slice,
at most a slice), unless its planar neighbourhood is at an angle to the plane
(:mod:`~perception.planes.two_point_local`); isolated points are dropped. Why: a slice
along the tread normal also holds the top and bottom 2 cm of the adjacent risers and,
with 1 cm range noise, no height threshold separates them from the tread, so the tread
segment takes them (a quarter of each riser on the simulated lidar) and the riser
segment, sliced later from the remaining points, keeps only its middle. Distances to the
riser plane do separate them. It also hands back the points that the robust fits trimmed
and that lie close to a plane, and labels the points outside the segmentation subset.
"""

from __future__ import annotations

import math

import numpy as np

from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_local import voxel_keys
from perception.planes.two_point_slicing import (
    _MAD_TO_SIGMA,
    Segment,
    group_fits,
    group_medians,
)
from perception.planes.two_point_sort_kernels import radix_argsort
from perception.planes.two_point_voxel_kernels import (
    dense_groups,
    nearest_planes,
    segment_adjacency,
    voxel_neighbours,
)


def merge(points: np.ndarray, segments: list[Segment], config: TwoPointConfig) -> list:
    """Merge adjacent segments with normals <= 11 deg and offsets <= 3 cm apart.

    Two segments are adjacent when they occupy neighbouring (26-connected) voxels of size
    ``merge_cell``. The offset difference is each centroid's distance to the other
    plane (equal to ``|offset_i - offset_j|`` for parallel planes).

    Returns:
        List of index arrays (into ``points``), one per merged plane.
    """
    if not segments:
        return []
    if config.merge_cell == 0:
        return _merge_coplanar(segments, config)
    keys, offsets = voxel_keys(points, config.merge_cell)
    idx = np.concatenate([s.indices for s in segments])
    seg = np.repeat(np.arange(len(segments)), [len(s.indices) for s in segments])
    _, order, starts, around = voxel_neighbours(keys[idx], offsets, radix_argsort(keys[idx]))
    adjacent = segment_adjacency(order, starts, around, seg, len(segments))
    close = _close(segments, config) & adjacent
    return [np.concatenate([segments[k].indices for k in g]) for g in _components(close)]


def _components(close: np.ndarray) -> list:
    """Connected components (lists of indices, by first member) of a symmetric pair mask."""
    parent = list(range(len(close)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(close, 1)), strict=True):
        parent[root(j)] = root(i)
    groups: dict[int, list] = {}
    for k in range(len(close)):
        groups.setdefault(root(k), []).append(k)
    return list(groups.values())


def _close(segments: list[Segment], config: TwoPointConfig) -> np.ndarray:
    """(S, S) mask of segment pairs within the merge thresholds (11 deg, 3 cm)."""
    normals = np.array([s.normal for s in segments])
    centroids = np.array([s.centroid for s in segments])
    plane_offsets = np.array([s.offset for s in segments])
    return _close_planes(normals, centroids, plane_offsets, config)


def _close_planes(normals, centroids, plane_offsets, config: TwoPointConfig) -> np.ndarray:
    """(S, S) mask of plane pairs within the merge thresholds (11 deg, 3 cm)."""
    gap = np.abs(centroids @ normals.T - plane_offsets[None, :])
    cos_max = math.cos(math.radians(config.merge_angle_deg))
    return (np.abs(normals @ normals.T) >= cos_max) & (
        np.maximum(gap, gap.T) <= config.merge_offset
    )


def _merge_coplanar(segments: list[Segment], config: TwoPointConfig) -> list:
    """Merge as the paper states it: every pair within the thresholds, adjacent or not
    (connected components of the pair graph)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    i, j = np.nonzero(_close(segments, config))
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(len(segments),) * 2)
    _, comp = connected_components(graph, directed=False)
    return [
        np.concatenate([segments[k].indices for k in np.flatnonzero(comp == c)])
        for c in range(comp.max() + 1)
    ]


def robust_planes(points: np.ndarray, groups: list, config: TwoPointConfig):
    """Robust planes of disjoint point groups: (normals, offsets, robust sigmas, means).

    A total-least-squares fit per group, then one refit of the points within
    ``trim_sigmas`` robust sigmas (1.4826 x median absolute distance, at least
    ``trim_floor``); all groups at once from their moments.
    """
    num = len(groups)
    idx = np.concatenate(groups)
    group = np.repeat(np.arange(num), [len(g) for g in groups])
    pts = points[idx]
    keep = np.ones(len(idx), dtype=bool)
    cap = config.slice_thickness
    for _ in range(2):
        _, mean, normals, _ = group_fits(pts, group, num, keep)
        dist = np.abs(np.einsum("ij,ij->i", pts - mean[group], normals[group]))
        sigma = _MAD_TO_SIGMA * group_medians(dist[keep], group[keep], num, cap)
        keep = dist <= np.maximum(config.trim_sigmas * sigma, config.trim_floor)[group]
    offsets = np.einsum("ij,ij->i", normals, mean)
    return normals, offsets, sigma, mean


def remerge(points: np.ndarray, groups: list, config: TwoPointConfig, voxels: tuple) -> list:
    """Step 6 (the paper's merge, :func:`merge`) again, on the planes after :func:`reassign`.

    Why: the reassignment moves points between planes and refits them, so two planes that
    the first merge kept apart may now be within the paper's thresholds (11 deg, 3 cm):
    on the bench's lidar sweeps, pieces at a tread's ends, whose segments held wall or
    step-side points, end up about 1 cm above the tread and parallel to it; as separate
    planes they split the tread's points and cut its outline short (riser pieces split
    the same way hand the reconstruction a fragment for a riser). Planes are the
    total-least-squares fits of the groups; adjacent when their points share a block of
    ``reassign_cell`` voxels (the reassignment's neighbourhood, :func:`point_voxels`).

    Args:
        points: (N, 3) points [m].
        groups: Index arrays (into ``points``), one per plane, disjoint.
        config: ``merge_offset``, ``merge_angle_deg``, ``min_cluster_size``.
        voxels: :func:`point_voxels` of ``points``.

    Returns:
        The merged index arrays, sorted; empty groups are dropped, groups smaller than
        ``min_cluster_size`` are returned as they are.
    """
    groups = [g for g in groups if len(g)]
    if len(groups) < 2:
        return groups
    label = np.full(len(points), -1, dtype=np.int64)
    for k, g in enumerate(groups):
        label[g] = k
    # Total-least-squares fits (the reassignment kept each point within its plane's bound).
    idx = np.flatnonzero(label >= 0)
    _, means, normals, _ = group_fits(points[idx], label[idx], len(groups))
    offsets = np.einsum("ij,ij->i", normals, means)
    _, order, starts, around = voxels
    adjacent = segment_adjacency(order, starts, around, label, len(groups))
    close = _close_planes(normals, means, offsets, config) & adjacent
    # Crumbs the reassignment left (fewer than ``min_cluster_size`` points, dropped after
    # it) have arbitrary fits, (0, 0, 1) for one point: they join nothing.
    big = np.array([len(g) >= config.min_cluster_size for g in groups])
    close &= big[:, None] & big[None, :]
    return [
        groups[ks[0]] if len(ks) == 1 else np.sort(np.concatenate([groups[k] for k in ks]))
        for ks in _components(close)
    ]


def point_voxels(points: np.ndarray, config: TwoPointConfig) -> tuple:
    """The voxels of ``reassign_cell`` of the points: (voxel, order, starts, around) of
    :func:`~perception.planes.two_point_voxel_kernels.voxel_neighbours`, shared by
    :func:`reassign` and the border refit (:mod:`~perception.planes.two_point_border`)."""
    keys, nbr = voxel_keys(points, config.reassign_cell)
    return voxel_neighbours(keys, nbr, radix_argsort(keys))


def reassign(
    points: np.ndarray, groups: list, local, config: TwoPointConfig, voxels: tuple | None = None
) -> list:
    """Give every point to the nearest nearby plane within its distance bound.

    The planes are refit robustly to ``groups``; a plane is a candidate for a point when
    one of its points lies in the point's voxel or a 26-neighbour (voxels of
    ``reassign_cell``) and the point's local orientation allows it (points within
    ``trim_floor`` of the plane always are); a point joins its nearest candidate plane if
    within ``trim_sigmas`` robust sigmas of it (bounds clipped to ``[slice_thickness / 2,
    slice_thickness]``), else no plane. Points with fewer than ``min_neighbours`` points
    of their plane in their block of voxels are then dropped.

    Args:
        points: (N, 3) points [m].
        groups: Index arrays (into ``points``), one per plane, disjoint.
        local: (normals, planar) of :func:`~perception.planes.two_point_local.local_orientation`:
            a point never joins a plane its planar neighbourhood is at an angle to.
        config: ``reassign_cell``, ``trim_sigmas``, ``trim_floor``, ``slice_thickness``,
            ``min_neighbours``, ``local_normal_deg``.
        voxels: :func:`point_voxels` of ``points``, computed when None.

    Returns:
        The new index arrays, one per plane of ``groups`` (possibly empty), sorted.
    """
    if not groups:
        return []
    normals, offsets, sigmas, _ = robust_planes(points, groups, config)
    bound = np.clip(
        config.trim_sigmas * sigmas, 0.5 * config.slice_thickness, config.slice_thickness
    )
    num = len(groups)
    label = np.full(len(points), -1, dtype=np.int64)
    for k, g in enumerate(groups):
        label[g] = k
    cos_max = math.cos(math.radians(config.local_normal_deg))
    voxel, order, starts, around = voxels if voxels is not None else point_voxels(points, config)
    chosen = nearest_planes(
        points, voxel, order, starts, around, label, num, normals, offsets, bound,
        np.ascontiguousarray(local[0]), local[1], cos_max, config.trim_floor,
    )  # fmt: skip
    # Isolated points (mixed pixels at the step sides, stray returns) would stretch the
    # outline: keep points with at least min_neighbours points of their plane around them.
    # The veto of a planar neighbourhood at an angle (two_point_local) does not apply to
    # points on the plane to within trim_floor (a sparse scan line at an edge sits in a
    # block whose fitted orientation lies between the two planes): see nearest_planes.
    members, bounds = dense_groups(voxel, order, starts, around, chosen, num, config.min_neighbours)
    return [members[bounds[k] : bounds[k + 1]] for k in range(num)]
