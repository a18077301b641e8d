"""The difference vectors V and the main directions found in them by RANSAC.

Steps 1 and 2 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann,
Hornung and Bennewitz, Humanoids 2011, Sec. V-B): |V| = 10000 difference vectors, each
from a random point to a random neighbour 2-7 cm away (paper's values), are perpendicular
to the normal of the plane both points lie on; RANSAC on V finds the normal that most of
them are perpendicular to. Deviations, ours: the second points are voxel-grid centroids
(``direction_voxel``), which keeps the neighbour search small, and the winning normal is
refined as the smallest eigenvector of its supporters' scatter matrix. The k nearest
centroids are found on a uniform grid of ``neighbour_max`` cells
(:func:`nearest_within`: the answer of a KD-tree build and query in under half their CPU
time).
"""

from __future__ import annotations

import math

import numpy as np

from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_local import bounds_of, voxel_keys
from perception.planes.two_point_neighbour_kernels import (
    band_vectors,
    grid_centroids,
    nearest_in_cells,
)
from perception.planes.two_point_sort_kernels import radix_argsort
from perception.planes.two_point_voxel_kernels import best_candidate, perpendicular

_SCORE_VECTORS = 1000  # vectors of V that score the RANSAC candidates (ours) [-]


def unit_rows(vectors: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length (zero rows stay zero)."""
    return vectors / np.maximum(np.linalg.norm(vectors, axis=1), 1e-12)[:, None]


def voxel_centroids(points: np.ndarray, size: float) -> np.ndarray:
    """Centroids of the occupied cells of a voxel grid.

    Args:
        points: (N, 3) finite points [m].
        size: Voxel edge length [m].

    Returns:
        (M, 3) centroids [m], ordered by voxel key.
    """
    if len(points) == 0:
        return np.zeros((0, 3))
    return grid_centroids(np.ascontiguousarray(points, dtype=np.float64), float(size))


def nearest_within(
    query: np.ndarray, centres: np.ndarray, k: int, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest ``centres`` of each query point closer than ``radius``.

    The answer of ``scipy.spatial.cKDTree(centres).query(query, k=k,
    distance_upper_bound=radius)`` (distances ascending, ``inf`` and index
    ``len(centres)`` beyond the neighbours found), from a grid of cells ``radius`` wide
    (:func:`~perception.planes.two_point_neighbour_kernels.nearest_in_cells`).

    Args:
        query: (Q, 3) points [m].
        centres: (M, 3) points searched [m], M >= 1.
        k: Neighbours per query point.
        radius: Upper bound on the distance (exclusive) [m].

    Returns:
        (dist (Q, k) [m], index (Q, k) into ``centres``).
    """
    query = np.ascontiguousarray(query, dtype=np.float64)
    centres = np.ascontiguousarray(centres, dtype=np.float64)
    lower, upper = bounds_of(query, centres)
    ckeys, _ = voxel_keys(centres, radius, (lower, upper))
    qkeys, offsets = voxel_keys(query, radius, (lower, upper))
    # The block offsets with dk = -1 (di, dj = -1, 0, 1): each starts a run of three keys.
    steps = offsets[0::3] + 1
    return nearest_in_cells(
        query,
        qkeys,
        radix_argsort(qkeys),
        centres,
        ckeys,
        radix_argsort(ckeys),
        steps,
        lower,
        k,
        radius,
    )


def sample_difference_vectors(
    points: np.ndarray, config: TwoPointConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The set V: difference vectors from random points to random 2-7 cm neighbours.

    First points are drawn from the points (density-weighted, as in the paper), second
    points among the centroids of a voxel grid over them (on the plane too when the voxel
    is planar).

    Args:
        points: (N, 3) finite points [m].
        config: ``num_vectors``, the neighbour band, ``neighbour_k``, ``direction_voxel``,
            ``direction_max_points``.
        rng: Source of randomness.

    Returns:
        (vectors (M, 3) [m], index (M,) of each vector's first point in ``points``),
        M <= ``num_vectors``: first points without a neighbour in the band give none.
    """
    pool = np.arange(len(points))
    if len(points) > config.direction_max_points:
        pool = np.sort(rng.choice(len(points), config.direction_max_points, replace=False))
    q = (
        voxel_centroids(points[pool], config.direction_voxel)
        if config.direction_voxel
        else points[pool]
    )
    if len(q) < 2:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    first = pool[rng.integers(0, len(pool), size=config.num_vectors)]
    k = min(config.neighbour_k, len(q))
    dist, nbr = nearest_within(points[first], q, max(k, 2), config.neighbour_max)
    # One random score per neighbour; the best-scored neighbour in the band is the second
    # point (uniform among the k nearest centroids 2-7 cm away).
    score = rng.random(dist.shape)
    return band_vectors(
        np.ascontiguousarray(points, dtype=np.float64), first, q, dist, nbr, score,
        float(config.neighbour_min),
    )  # fmt: skip


def ransac_direction(
    unit: np.ndarray,
    vectors: np.ndarray,
    config: TwoPointConfig,
    rng: np.random.Generator,
    *,
    rows: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """One RANSAC round on V: the normal most difference vectors are perpendicular to.

    Candidates are cross products of two random vectors (at least ~11.5 deg apart),
    scored on a random subset of at most ``_SCORE_VECTORS`` (1000) vectors; the best is
    refined twice as the smallest eigenvector of its supporters' raw-vector scatter
    matrix (longer vectors weigh more, being more precise).

    Args:
        unit: (M, 3) unit difference vectors.
        vectors: (M, 3) the same, raw [m].
        config: ``ransac_iterations``, ``angle_tolerance_deg``.
        rng: Source of randomness.
        rows: Indices of the vectors taking part (ascending), default all; the same
            draws and result as on ``unit[rows]``, ``vectors[rows]`` without copying them.

    Returns:
        (unit normal, supporter mask over ``rows`` (or M)), or None without a usable
        candidate.
    """
    rows = np.arange(len(unit)) if rows is None else np.asarray(rows, dtype=np.int64)
    m = len(rows)
    if m < 3:
        return None
    unit = np.ascontiguousarray(unit, dtype=np.float64)
    sin_tol = math.sin(math.radians(config.angle_tolerance_deg))
    pairs = rows[rng.integers(0, m, size=(config.ransac_iterations, 2))]
    cross = np.cross(unit[pairs[:, 0]], unit[pairs[:, 1]])
    norms = np.linalg.norm(cross, axis=1)
    good = norms > 0.2
    if not good.any():
        return None
    candidates = cross[good] / norms[good, None]
    sub = unit[rows[rng.choice(m, size=min(m, _SCORE_VECTORS), replace=False)]]
    n = candidates[best_candidate(sub, candidates, sin_tol)]
    for _ in range(2):
        sup = vectors[rows[perpendicular(unit, rows, n, sin_tol)]]
        if len(sup) < 3:
            break
        n = np.linalg.eigh(sup.T @ sup)[1][:, 0]
    n = n * (1.0 if n[np.argmax(np.abs(n))] > 0 else -1.0)
    return n, perpendicular(unit, rows, n, sin_tol)
