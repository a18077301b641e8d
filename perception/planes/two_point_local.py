"""Local surface orientation for the ``two_point`` segmenter: a veto, not a segmenter.

Ours, not in Oßwald et al. 2011 (Sec. V-B) or Kida et al.: a slice perpendicular to a
main direction also cuts a thin band out of every surface at an angle to it, and when
that surface is curved (a spiral's outer wall) or folded (the inner faces of winders,
posts), the band's own best plane is parallel to the slice, so neither the eigenvalue
test nor the normal-deviation test rejects it; attached to a tread in the same slice it
stretches the tread's outline by tens of cm. So each point gets the orientation of the
surface around it: the smallest eigenvector of the covariance of all points in its voxel
(``local_cell``) and the 26 neighbours (a block of three voxels a side), from per-voxel
moments. A point may join a plane of normal ``n`` unless its block is planar (smallest
eigenvalue below ``local_planarity`` times the middle one, the middle one at least 0.05
times the largest: not a line) with a normal more than ``local_normal_deg`` from ``n``.
Blocks at edges and corners are not planar and veto nothing, nor do blocks with fewer
than ``min_support`` points.
"""

from __future__ import annotations

import numpy as np

from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_sort_kernels import radix_argsort
from perception.planes.two_point_voxel_kernels import block_orientation, cell_positions, flat_keys

_LINE_RATIO = 0.05  # a block with lambda1 < this * lambda2 is a line, not a plane [-]
_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])


def bounds_of(*point_sets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners [m] of the bounding box of one or more (N, 3) point sets.

    Per column (``points.min(axis=0)`` on an (N, 3) array costs 40x more; same values).
    """
    lower = np.array([min(p[:, a].min() for p in point_sets) for a in range(3)])
    upper = np.array([max(p[:, a].max() for p in point_sets) for a in range(3)])
    return lower, upper


def voxel_keys(
    points: np.ndarray, cell: float, bounds: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Flat voxel key per point (with a one-voxel margin) and the 27 flat block offsets.

    Args:
        points: (N, 3) points [m].
        cell: Voxel size [m].
        bounds: (lower, upper) corners of the grid [m], default the points' own; keys of
            two point sets are comparable when both use the same bounds (holding both).
    """
    lower, upper = bounds_of(points) if bounds is None else bounds
    dims = np.floor((upper - lower) / cell).astype(np.int64) + 3
    flat = flat_keys(np.ascontiguousarray(points, dtype=np.float64), lower, cell, dims[1], dims[2])
    offsets = (_OFFSETS[:, 0] * dims[1] + _OFFSETS[:, 1]) * dims[2] + _OFFSETS[:, 2]
    return flat, offsets


def local_orientation(points: np.ndarray, config: TwoPointConfig, query=None):
    """Per point: the local normal, and whether its block is planar enough to veto.

    Args:
        points: (N, 3) points [m], best centred near the origin.
        config: ``local_cell``, ``local_planarity``, ``min_support``.
        query: (Q, 3) points to look the orientation up for (their voxel's block of
            ``points``); default ``points``. Query points in voxels without points of
            ``points`` get no veto.

    Returns:
        (normals (Q, 3) unit, planar (Q,) bool).
    """
    bounds = bounds_of(points) if query is None else bounds_of(points, query)
    keys, offsets = voxel_keys(points, config.local_cell, bounds)
    # Planar: thin across (lambda0 small) but not a line (lambda1 not small): a block
    # holding one scan line of a sparsely sampled plane has no known orientation.
    cells, inverse, normals, planar = block_orientation(
        np.ascontiguousarray(points, dtype=np.float64),
        keys,
        radix_argsort(keys),
        offsets,
        config.local_planarity,
        _LINE_RATIO,
        config.min_support,
    )
    if query is None:
        return normals[inverse], planar[inverse]
    qkeys = voxel_keys(query, config.local_cell, bounds)[0]
    pos = cell_positions(cells, qkeys, radix_argsort(qkeys))
    found = pos >= 0
    pos = np.maximum(pos, 0)
    return normals[pos], planar[pos] & found
