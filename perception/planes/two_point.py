"""Improved two-point random sampling plane segmentation.

The method of Kida et al. as improved and evaluated by Oßwald, Gutmann, Hornung and
Bennewitz, "From 3D point clouds to climbing stairs: A comparison of plane segmentation
approaches for humanoids", Humanoids 2011, Sec. V-B:

1. Sample a set V of |V| = 10000 difference vectors: a random point and a second point
   drawn among its neighbours 2-7 cm away (:mod:`~perception.planes.two_point_sampling`).
2. Find the main normal directions by RANSAC on V, one after the other.
3. For each main direction, slice the cloud along it
   (:mod:`~perception.planes.two_point_slicing`).
4. Cluster each slice; clusters of at least 20 points are plane segments.
5. Reject thin, long segments by their covariance eigenvalues (``lambda3 >
   max_eigenvalue_ratio * lambda2``).
6. Merge adjacent segments whose normals differ by at most 11 deg and whose offsets
   differ by at most 3 cm (:mod:`~perception.planes.two_point_refine`).

Thresholds with the paper's values: |V| = 10000, neighbour band 0.02-0.07 m, minimum
cluster size 20 points, merge thresholds 0.03 m and 11 deg. Every other value is ours and
documented on :class:`~perception.planes.two_point_config.TwoPointConfig`.

Additions of ours (each module says why): direction finding and segmentation alternate,
and after each round the vectors whose first point is now in a segment leave V (rather
than every vector perpendicular to the direction: that would also take the vectors of
winder risers, which the next rounds need); points already in a segment are not sliced
again; each direction is refined from its segments' normals and the cloud re-sliced along
it; segments are fitted robustly and rejected when their normal leaves the slicing
direction or their rms fills the slice; after merging, every point is reassigned to
the nearest nearby plane (the riser strips that tread slices take go back to their
risers), and the reassigned planes are merged again by the paper's thresholds (the
reassignment refits them: pieces the first merge kept apart may now be one plane,
:func:`~perception.planes.two_point_refine.remerge`); a plane lying mostly within
``border_band`` of a much larger plane at an angle is a strip a slice cut out of it, and
its points go back to that plane (:mod:`~perception.planes.two_point_strips`); finally
each plane reports the fit of its core, without the strips within ``border_band`` of a
neighbouring plane at an angle (:mod:`~perception.planes.two_point_border`: the creases
that stereo rounds and the lidar's mixed pixels tilt a riser's fit over all its inliers by
2-5 deg; inliers and labels are unchanged). Organization is ignored, so unorganized
clouds and clouds merged from several viewpoints work alike.

Speed (ours): directions, slices, clusters and merging run on a random subset of at most
``segment_max_points`` points; only the final reassignment and the second merge use every
point (the reassignment labels them against the planes found, with their local
orientation from the subset). The loops (each slicing pass,
the local orientation, the merge adjacency, the reassignment, RANSAC scoring and
supporters, the neighbour search of V on a grid of 7 cm cells instead of a KD-tree) are
numba kernels (:mod:`~perception.planes.two_point_slice_kernels`,
:mod:`~perception.planes.two_point_fit_kernels`,
:mod:`~perception.planes.two_point_grid_kernels`,
:mod:`~perception.planes.two_point_voxel_kernels` and
:mod:`~perception.planes.two_point_neighbour_kernels`, single-threaded, compiled on first
use and cached on disk); every voxel grid is sorted by one stable radix sort
(:mod:`~perception.planes.two_point_sort_kernels`), and the planes are built in one pass
as :func:`~perception.planes.scanline_planes.build_planes` builds them (the planes
:func:`~perception.planes.base.make_plane` builds, the hull may start at another vertex,
the border refit aside); labels are the same as those of the numpy formulation.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from perception.cloud import PointCloud
from perception.planes.base import Segmentation
from perception.planes.two_point_border import border_fitted_planes
from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_local import local_orientation
from perception.planes.two_point_neighbour_kernels import finite_centred
from perception.planes.two_point_refine import merge, point_voxels, reassign, remerge
from perception.planes.two_point_sampling import (
    ransac_direction,
    sample_difference_vectors,
    unit_rows,
    voxel_centroids,
)
from perception.planes.two_point_slicing import (
    Segment,
    direction_segments,
    grid_components,
    slice_along,
)
from perception.planes.two_point_strips import hand_back_strips


def find_segments(
    points: np.ndarray,
    vectors: np.ndarray,
    first: np.ndarray,
    local,
    config: TwoPointConfig,
    rng: np.random.Generator,
) -> tuple[list[Segment], np.ndarray]:
    """Main directions and their segments, found alternately.

    Each round runs RANSAC on the active difference vectors, then slices and clusters the
    points not yet in a segment along the direction found. Vectors whose first point a
    segment now explains leave V (plain iterated RANSAC removes the supporters; removing
    the explained vectors instead keeps, for instance, the vertical vectors of the next
    winder riser, which every riser normal shares, and drops the noisy tread vectors that
    would support spurious directions tilted from the tread normal). A round that yields
    no segment removes its supporters instead. Points already in a segment of an earlier
    (stronger) direction are not sliced again: otherwise the strip that a slice cuts out
    of an earlier, perpendicular plane (the floor at the foot of a riser) joins the later
    plane's cluster.

    Args:
        points: (N, 3) finite points [m], best centred near the origin.
        vectors: (M, 3) difference vectors [m] (:func:`sample_difference_vectors`).
        first: (M,) index of each vector's first point.
        local: Local orientation of the points (:func:`local_orientation`).
        config: Parameters.
        rng: Source of randomness.

    Returns:
        (segments, (D, 3) refined main directions).
    """
    unit = unit_rows(vectors)
    cos_same = math.cos(math.radians(config.min_direction_angle_deg))
    min_support = max(3, math.ceil(config.min_direction_support * len(unit)))
    active = np.ones(len(unit), dtype=bool)
    free = np.ones(len(points), dtype=bool)
    segments, directions = [], []
    for _ in range(config.max_directions):
        idx = np.flatnonzero(active)
        result = ransac_direction(unit, vectors, config, rng, rows=idx)
        if result is None or result[1].sum() < min_support:
            break
        n, support = result
        found = []
        if all(abs(float(n @ d)) < cos_same for d in directions):
            found, n = direction_segments(points, np.flatnonzero(free), n, local, config)
            if any(abs(float(n @ d)) >= cos_same for d in directions):
                found = []  # refined onto an earlier direction: its leftovers, no planes
        if not found:
            active[idx[support]] = False
            continue
        directions.append(n)
        for s in found:
            segments.append(s)
            free[s.indices] = False
        active &= free[first]
        if free.sum() < config.min_cluster_size:
            break
    return segments, np.array(directions).reshape(-1, 3)


def _subsample(num: int, config: TwoPointConfig, rng: np.random.Generator):
    """Random subset (sorted indices) on which the segments are found, and its config.

    At most ``segment_max_points`` points; the point counts of the config
    (``min_cluster_size``, ``min_support``) shrink by the sampling fraction, so a segment
    still stands for at least 20 points of the cloud.
    """
    if num <= config.segment_max_points:
        return np.arange(num), config
    sub = np.sort(rng.choice(num, config.segment_max_points, replace=False))
    frac = config.segment_max_points / num
    return sub, dataclasses.replace(
        config,
        min_cluster_size=max(3, math.ceil(frac * config.min_cluster_size)),
        min_support=max(3, math.ceil(frac * config.min_support)),
    )


def segment(
    cloud: PointCloud,
    config: TwoPointConfig | None = None,
    *,
    rng: np.random.Generator | None = None,
) -> Segmentation:
    """Segment a cloud into planes by improved two-point random sampling.

    Args:
        cloud: Organized or unorganized cloud; NaN rows are ignored. ``cloud.origins``,
            when given, orients each plane's normal towards the mean sensor origin of its
            inliers.
        config: Parameters; defaults to :class:`TwoPointConfig()`.
        rng: Source of randomness; defaults to ``np.random.default_rng(config.seed)``.

    Returns:
        Segmentation with method ``"two_point"``, planes largest first, labels in the
        cloud's point order; ``extra`` holds the refined main ``directions`` (D, 3), the
        number of difference vectors ``num_vectors`` and cumulative ``timings_s`` per stage.
    """
    config = config or TwoPointConfig()
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    t0 = time.perf_counter()
    # Centred near the origin: precision of the moment-based fits.
    valid, points = finite_centred(np.ascontiguousarray(cloud.points, dtype=np.float64))
    timings = {}
    directions = np.zeros((0, 3))
    vectors = np.zeros((0, 3))
    groups: list = []
    voxels = None
    if len(points) >= config.min_cluster_size:
        sub, sub_config = _subsample(len(points), config, rng)
        vectors, first = sample_difference_vectors(points[sub], sub_config, rng)
        timings["vectors"] = time.perf_counter() - t0
        # From the subset's voxel blocks, looked up for every point.
        local = local_orientation(points[sub], sub_config, query=points)
        local_sub = (local[0][sub], local[1][sub])
        timings["local"] = time.perf_counter() - t0
        found, directions = find_segments(points[sub], vectors, first, local_sub, sub_config, rng)
        timings["directions_and_slices"] = time.perf_counter() - t0
        groups = [sub[g] for g in merge(points[sub], found, sub_config)]
        timings["merge"] = time.perf_counter() - t0
        voxels = point_voxels(points, config)
        if config.reassign:
            groups = reassign(points, groups, local, config, voxels)
            if config.remerge:
                groups = remerge(points, groups, config, voxels)
            timings["reassign"] = time.perf_counter() - t0
    groups = [np.sort(g) for g in groups if len(g) >= config.min_cluster_size]
    if voxels is not None:
        groups = hand_back_strips(points, groups, config, voxels)
        timings["strips"] = time.perf_counter() - t0
    groups.sort(key=lambda g: (-len(g), int(g[0])))
    # The planes make_plane builds (fit, orientation, hull), for all planes in one pass,
    # each plane's normal and offset fitted without its border strips.
    planes, labels = border_fitted_planes(
        cloud.points, valid, points, groups, cloud.origins, config, voxels
    )
    timings["planes"] = time.perf_counter() - t0
    runtime = time.perf_counter() - t0
    timings["total"] = runtime
    return Segmentation(
        planes=planes,
        labels=labels,
        method="two_point",
        runtime_s=runtime,
        extra={"directions": directions, "num_vectors": len(vectors), "timings_s": timings},
    )


__all__ = [
    "TwoPointConfig",
    "find_segments",
    "grid_components",
    "ransac_direction",
    "sample_difference_vectors",
    "segment",
    "slice_along",
    "voxel_centroids",
]
