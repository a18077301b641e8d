"""Slices along a main direction, clusters within them, and robust plane fits per cluster.

Steps 3-5 of improved two-point random sampling (Kida et al.; Oßwald, Gutmann, Hornung and
Bennewitz, Humanoids 2011, Sec. V-B): cut the cloud into slices perpendicular to a main
direction, cluster each slice, keep clusters of at least 20 points (paper's value) as plane
segments and reject thin, long segments by their covariance eigenvalues (``lambda3 >
max_eigenvalue_ratio * lambda2``; the paper gives no ratio, ours is 100).

Deviations, ours, and why:

- Clustering is connected components of an 8-connected occupancy grid in the slice's plane
  (cells of ``cluster_distance``) instead of a KD-tree radius graph: it links every pair of
  points closer than ``cluster_distance``, never links points farther apart than
  ``2 * sqrt(2) * cluster_distance`` and runs in O(N log N).
- A slice through a tread also holds the top and bottom few cm of the adjacent risers, so
  each cluster is fitted robustly: the mode of its heights along the direction (a
  histogram of ``histogram_bin``), then twice a total-least-squares fit of the points
  within ``trim_sigmas`` robust sigmas (1.4826 x median absolute residual, at least
  ``trim_floor``). All clusters of a slicing pass are fitted at once from their moments
  (3x3 eigenvalues by Newton's method on the characteristic cubic, as in
  :mod:`~perception.planes.scanline_fit`), medians from per-cluster histograms of the
  residuals (resolution 1/64 of half a slice).

Speed (ours): each slicing pass (veto, heights, slices, grid cells sorted by a radix sort,
connected components, strip test, robust fits, rejection) is one numba kernel,
:func:`~perception.planes.two_point_slice_kernels.slice_pass`, with the same labels as the numpy
formulation it replaced (commit d298b96).
- Slices are centred on sharp histogram peaks (a bin and its two neighbours), not on
  the fullest window of one thickness: the window would centre a tread's slice towards
  the riser strip on one side of it. A cluster whose height mode lies in an outer bin of
  its slice is the tail of a plane in the neighbouring slice (far, noisy floor) and is
  rejected.
- A segment is also rejected when its fitted normal deviates from the slicing direction
  by more than ``max_normal_deviation_deg`` (a planar strip of a plane at an angle to the
  slices) or when its rms fills the slice (``max_rms_fraction``: a cross-section of
  something, not a plane).
- The direction is refined to the mean normal of its segments and the points re-sliced
  along it (``refine_iterations``, on at most ``refine_max_points`` points): the RANSAC
  estimate on noisy difference vectors can be several degrees off, which cuts wide planes
  at the slices' faces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_fit_kernels import group_planes
from perception.planes.two_point_grid_kernels import grid_component_labels
from perception.planes.two_point_slice_kernels import slice_labels, slice_pass

_MAD_TO_SIGMA = 1.4826  # sigma / median absolute deviation of a Gaussian [-]
_MEDIAN_BINS = 64  # residual histogram bins per half slice for per-cluster medians [-]


@dataclass(frozen=True, eq=False)
class Segment:
    """A plane segment: its points and its robust total-least-squares fit."""

    indices: np.ndarray
    """Indices of its points (into the points given to the slicer), int64."""
    normal: np.ndarray
    """Unit normal (3,), sign arbitrary."""
    offset: float
    """``normal @ p = offset`` on the plane [m]."""
    centroid: np.ndarray
    """Mean of its points [m], (3,)."""
    eigenvalues: np.ndarray
    """Covariance eigenvalues of its points, ascending [m^2], (3,)."""
    sigma: float
    """Robust standard deviation of its points' plane distances [m]."""


def slice_along(heights: np.ndarray, config: TwoPointConfig) -> np.ndarray:
    """Slice index per point: slices of ``slice_thickness`` centred on histogram peaks.

    Peaks are picked greedily by count (histogram of ``heights`` with ``histogram_bin``
    bins, summed over the bin and its two neighbours; at least ``min_cluster_size``
    points in a window of one thickness; no two centres closer than one thickness); each
    point joins the slice whose centre is within half a thickness.

    Args:
        heights: (N,) projections ``n . p`` [m].
        config: ``slice_thickness``, ``histogram_bin``, ``min_cluster_size``.

    Returns:
        (N,) int64 slice index, -1 for points in no slice.
    """
    return _slices(heights, config)[0]


def _slices(heights: np.ndarray, config: TwoPointConfig) -> tuple[np.ndarray, np.ndarray]:
    """:func:`slice_along` and the slice centres [m] (ascending).

    Sharpest peaks first: most points within one bin either side, then in the bin. A
    window sum would centre a tread's slice off the tread, towards the riser strip that
    adds to one side of it.
    """
    return slice_labels(
        np.ascontiguousarray(heights, dtype=np.float64),
        config.histogram_bin,
        config.slice_thickness,
        config.min_cluster_size,
    )


def _grid_keys(coords: np.ndarray, group: np.ndarray, cell: float) -> tuple[np.ndarray, int]:
    """Flat cell keys (with a one-cell margin) of an occupancy grid per group, and the row
    length."""
    ij = np.floor(coords / cell).astype(np.int64)
    ij -= ij.min(axis=0) - 1  # one empty cell of margin so neighbour keys never wrap
    dims = ij.max(axis=0) + 2
    return (group * dims[0] + ij[:, 0]) * dims[1] + ij[:, 1], int(dims[1])


def grid_components(coords: np.ndarray, group: np.ndarray, cell: float) -> np.ndarray:
    """Connected components of points on an 8-connected 2D occupancy grid, per group.

    Args:
        coords: (N, 2) in-plane coordinates [m].
        group: (N,) non-negative group (slice) index; groups never connect.
        cell: Grid cell size [m].

    Returns:
        (N,) component index per point.
    """
    keys, row = _grid_keys(coords, group, cell)
    return grid_component_labels(keys, row, np.argsort(keys))


def group_fits(pts: np.ndarray, group: np.ndarray, num: int, mask: np.ndarray | None = None):
    """Total-least-squares planes of many point groups at once, from their moments.

    Args:
        pts: (N, 3) points [m], best centred near the origin (precision of the moments).
        group: (N,) group index in [0, num).
        num: Number of groups.
        mask: (N,) points that count, default all.

    Returns:
        (counts (G,), centroids (G, 3), normals (G, 3), eigenvalues (G, 3) ascending);
        empty groups get zero moments.
    """
    if mask is None:
        mask = np.ones(len(group), dtype=bool)
    return group_planes(np.ascontiguousarray(pts, dtype=np.float64), group, mask, num)


def group_medians(values: np.ndarray, group: np.ndarray, num: int, cap: float) -> np.ndarray:
    """Per-group median of non-negative ``values`` from a histogram (bins of cap / 64).

    Values above ``cap`` count in an overflow bin; a median there is returned as ``cap``.
    """
    q = np.minimum((values * (_MEDIAN_BINS / cap)).astype(np.int64), _MEDIAN_BINS)
    hist = np.bincount(group * (_MEDIAN_BINS + 1) + q, minlength=num * (_MEDIAN_BINS + 1))
    cum = np.cumsum(hist.reshape(num, _MEDIAN_BINS + 1), axis=1)
    half = 0.5 * cum[:, -1:]
    k = np.argmax(cum >= half, axis=1)
    return np.minimum((k + 0.5) * (cap / _MEDIAN_BINS), cap)


def _basis(normal: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal in-plane basis of a plane with unit ``normal``."""
    n0, n1, n2 = (float(v) for v in normal)
    # u = n x a with a = x (or y when n is near x), then v = n x u, written out in floats
    # (the same roundings as the numpy formulation, at a tenth of its cost per pass).
    u0, u1, u2 = (0.0, n2, -n1) if abs(n0) < 0.9 else (-n2, 0.0, n0)
    norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    u0, u1, u2 = u0 / norm, u1 / norm, u2 / norm
    v0, v1, v2 = n1 * u2 - n2 * u1, n2 * u0 - n0 * u2, n0 * u1 - n1 * u0
    return np.array([[u0, v0], [u1, v1], [u2, v2]])


def _slice_pass(points, cand, n, local, config: TwoPointConfig) -> tuple:
    """One slicing pass along ``n``: the arrays of
    :func:`~perception.planes.two_point_slice_kernels.slice_pass` (members into
    ``points``, bounds, normals, means, eigenvalues, sigmas of the accepted segments)."""
    return slice_pass(
        points,
        np.asarray(cand, dtype=np.int64),
        local[0],
        local[1],
        math.cos(math.radians(config.local_normal_deg)),
        np.ascontiguousarray(n, dtype=np.float64),
        _basis(n),
        config.cluster_distance,
        config.min_cluster_size,
        config.max_eigenvalue_ratio,
        config.histogram_bin,
        config.slice_thickness,
        config.trim_sigmas,
        config.trim_floor,
        _MAD_TO_SIGMA,
        _MEDIAN_BINS,
        math.cos(math.radians(config.max_normal_deviation_deg)),
        (config.max_rms_fraction * config.slice_thickness) ** 2,
    )


def _segments(arrays: tuple) -> list[Segment]:
    """:class:`Segment` objects of the arrays of :func:`_slice_pass`."""
    members, bounds, normals, means, eigvals, sigmas = arrays
    offsets = np.einsum("ij,ij->i", normals, means).tolist()
    sig, b = sigmas.tolist(), bounds.tolist()
    return [
        Segment(
            indices=members[b[g] : b[g + 1]],
            normal=normals[g],
            offset=offsets[g],
            centroid=means[g],
            eigenvalues=eigvals[g],
            sigma=sig[g],
        )
        for g in range(len(sig))
    ]


def _mean_normal(arrays: tuple, n: np.ndarray) -> np.ndarray:
    """Point-weighted sum of the segments' normals, each turned towards ``n``.

    The sum of ``len(indices) * sign(normal . n) * normal`` over the segments, in order
    (a reduction along the first axis adds the rows one after the other).
    """
    _, bounds, normals, _, _, _ = arrays
    weights = np.diff(bounds) * np.sign(normals @ n)
    return np.add.reduce(weights[:, None] * normals, axis=0)


def direction_segments(
    points: np.ndarray, cand: np.ndarray, n: np.ndarray, local, config: TwoPointConfig
) -> tuple[list[Segment], np.ndarray]:
    """Segments among points ``cand`` along direction ``n``, with ``n`` refined.

    The direction is refined to the point-weighted mean normal of its segments and, while
    that moves it by more than ``refine_angle_deg`` (at most ``refine_iterations``
    times), the points are sliced again along it. Refinement passes slice an evenly
    strided subset of at most ``refine_max_points`` points, the final pass all of
    ``cand``; only the final pass's segments become :class:`Segment` objects.

    Returns:
        (segments, refined unit direction).
    """
    cos_refine = math.cos(math.radians(config.refine_angle_deg))
    sub = cand[:: math.ceil(len(cand) / config.refine_max_points)]
    found = _slice_pass(points, sub, n, local, config)
    for _ in range(config.refine_iterations):
        if len(found[5]) == 0:
            break
        mean = _mean_normal(found, n)
        better = mean / np.linalg.norm(mean)
        if better @ n >= cos_refine:
            break
        n = better
        found = _slice_pass(points, sub, n, local, config)
    if len(sub) < len(cand):
        found = _slice_pass(points, cand, n, local, config)
    return _segments(found), n
