"""Iterated RANSAC plane extraction: the baseline the literature's segmenters beat.

Fischler & Bolles' RANSAC applied greedily: fit the plane with the most inliers within
``distance_threshold`` (three random points per hypothesis), refit it by least squares on
its inliers, remove them and repeat until fewer than ``min_inliers`` points remain or
``max_planes`` planes are found. Optionally each plane's inliers are split into Euclidean
connected components (``split_components``), each kept if it has ``min_inliers`` points.

Kept to show its known failure on stairs (Oßwald et al. 2011, Sec. V; Hegde & Ye 2009):
with a coarse threshold the plane with the most inliers is a slanted one through the
step edges, whose band of +-threshold holds the treads and risers of several steps.
None of the thresholds comes from a paper; defaults are ours.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from models.validate import check_integer, check_range
from perception.cloud import PointCloud
from perception.planes.base import Segmentation, fit_plane, labels_from_planes, make_plane


@dataclass(frozen=True, kw_only=True)
class RansacConfig:
    """Parameters of iterated RANSAC plane extraction."""

    distance_threshold: float = 0.02
    """Largest point-to-plane distance of an inlier [m]."""
    iterations: int = 500
    """Plane hypotheses (random point triples) per extracted plane."""
    score_points: int = 5000
    """Hypotheses are scored on a random subset of at most this many points; the best
    one's inliers are then taken among all points."""
    min_inliers: int = 50
    """Fewest inliers of a plane (and of a component when splitting); fewer ends it."""
    max_planes: int = 20
    """Most planes extracted."""
    split_components: bool = False
    """Split each plane's inliers into Euclidean connected components."""
    component_distance: float = 0.08
    """Linking distance of the connected components [m]."""
    seed: int = 0
    """Seed of the generator used when ``segment`` gets no ``rng``."""

    def __post_init__(self):
        for name in ("distance_threshold", "component_distance"):
            check_range(
                f"ransac.{name}", getattr(self, name), 0.0, math.inf, lo_open=True, unit="m"
            )
        for name in ("iterations", "max_planes", "score_points"):
            check_integer(f"ransac.{name}", getattr(self, name), 1)
        check_integer("ransac.min_inliers", self.min_inliers, 3)


def best_plane(
    points: np.ndarray, config: RansacConfig, rng: np.random.Generator
) -> tuple[np.ndarray, float, np.ndarray]:
    """The RANSAC plane with the most inliers, refit by least squares.

    Args:
        points: (N, 3) finite points [m], N >= 3.
        config: ``iterations``, ``score_points`` and ``distance_threshold``.
        rng: Source of randomness.

    Returns:
        (unit normal, offset [m], boolean inlier mask (N,)).
    """
    triples = rng.integers(0, len(points), size=(config.iterations, 3))
    a, b, c = points[triples[:, 0]], points[triples[:, 1]], points[triples[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals = normals[ok] / norms[ok, None]
    offsets = np.einsum("ij,ij->i", normals, a[ok])
    scored = points
    if len(points) > config.score_points:  # score hypotheses on a random subset
        scored = points[rng.choice(len(points), config.score_points, replace=False)]
    best, best_count = 0, -1
    for start in range(0, len(normals), 64):  # chunks bound the (N, 64) distance matrix
        dist = np.abs(scored @ normals[start : start + 64].T - offsets[start : start + 64])
        counts = (dist <= config.distance_threshold).sum(axis=0)
        k = int(np.argmax(counts)) if len(counts) else 0
        if len(counts) and counts[k] > best_count:
            best, best_count = start + k, int(counts[k])
    if best_count < 0:
        return np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(len(points), dtype=bool)
    normal, offset = normals[best], float(offsets[best])
    inliers = np.abs(points @ normal - offset) <= config.distance_threshold
    if inliers.sum() >= 3:
        normal, offset, *_ = fit_plane(points[inliers])
        refit = np.abs(points @ normal - offset) <= config.distance_threshold
        if refit.sum() >= inliers.sum():
            inliers = refit
        else:
            normal, offset = normals[best], float(offsets[best])
    return normal, float(offset), inliers


def _components(points: np.ndarray, distance: float) -> np.ndarray:
    """Euclidean connected components (KD-tree radius graph) of points."""
    pairs = cKDTree(points).query_pairs(distance, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2
    )
    return connected_components(graph, directed=False)[1]


def segment(
    cloud: PointCloud,
    config: RansacConfig | None = None,
    *,
    rng: np.random.Generator | None = None,
) -> Segmentation:
    """Extract planes one after the other by RANSAC.

    Args:
        cloud: Any cloud; NaN rows are ignored. ``cloud.origins``, when given, orients
            each normal towards the mean sensor origin of the plane's inliers.
        config: Parameters; defaults to :class:`RansacConfig()`.
        rng: Source of randomness; defaults to ``np.random.default_rng(config.seed)``.

    Returns:
        Segmentation with method ``"ransac"``, planes in extraction order (split
        components largest first within a plane), labels in the cloud's point order.
    """
    config = config or RansacConfig()
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    t0 = time.perf_counter()
    remaining = np.flatnonzero(cloud.valid)
    groups: list[np.ndarray] = []
    while len(remaining) >= config.min_inliers and len(groups) < config.max_planes:
        _, _, inliers = best_plane(cloud.points[remaining], config, rng)
        if inliers.sum() < config.min_inliers:
            break
        members = remaining[inliers]
        remaining = remaining[~inliers]
        if not config.split_components:
            groups.append(members)
            continue
        comp = _components(cloud.points[members], config.component_distance)
        counts = np.bincount(comp)
        for k in np.argsort(-counts, kind="stable"):
            if counts[k] >= config.min_inliers and len(groups) < config.max_planes:
                groups.append(members[comp == k])
    planes = []
    for idx in groups:
        viewpoint = None if cloud.origins is None else cloud.origins[idx].mean(axis=0)
        planes.append(make_plane(cloud.points, idx, viewpoint))
    runtime = time.perf_counter() - t0
    return Segmentation(
        planes=planes,
        labels=labels_from_planes(planes, len(cloud)),
        method="ransac",
        runtime_s=runtime,
    )
