"""Strips of a larger plane that ``two_point`` found as planes of their own.

Post-processing of ours after improved two-point random sampling (Kida et al.; Oßwald,
Gutmann, Hornung and Bennewitz, Humanoids 2011, Sec. V-B, whose thresholds all stay as
they are). A slice along one main direction that crosses a larger plane at an angle cuts
a strip out of it: the bottom 2-4 cm of a riser in a slice just above its tread, the
edge of a tread in a slice through the riser below it. Such a strip is planar, at least
``min_cluster_size`` points and often not thin enough for the paper's eigenvalue test
(a 3 cm high, 30 cm long riser foot has ``lambda3 / lambda2 ~ 100`` or less), so it can
pass as a plane of its own, tilted or horizontal. The reassignment
(:func:`~perception.planes.two_point_refine.reassign`) keeps it, since its own fit lies
closer to its points than the larger plane does. As a horizontal plane it joins its
tread's level in the stair model and carries the tread's outline past the riser: on
the bench's lidar frames (``stairclimb bench perception --frames 4 --seed 0``,
``seed0_tread1``) a 76-point strip of a riser's foot took the tread's outline 3-4 cm
past the riser, over the next tread, which broke the chain of treads there.

The rule: a plane most of whose points (at least ``strip_fraction``, 0.55, of them) lie
within ``border_band`` (2 cm) of one larger plane nearby at more than ``merge_angle_deg``
(the paper's 11 deg) to it is a strip of that plane; its points within the band and inside
the box of that plane's own points along its in-plane principal axes go to that plane, the
others to no plane. "Nearby" and "at an angle" are those of the border refit
(:mod:`~perception.planes.two_point_border`): the other plane has points in the same block
of ``reassign_cell`` voxels (the voxel and its 26 neighbours). Planes are the
total-least-squares fits of the groups. A plane's own border strip is at most the band's
width across its extent, so a plane of a real face (at least ``2 * border_band`` wide
across every neighbour at an angle) keeps most of its points. The host must hold at least
``strip_host_ratio`` (4; > 1, so that two planes cannot be each other's host) times the
strip's points, and the band shrinks to ``trim_sigmas`` (3) times the rms of the strip's
own fit (the square root of its smallest covariance eigenvalue): on the PPE test_500 cloud
a 435-point fragment of a face lay half within 2 cm of its 6x larger neighbour, and with a
host ratio of 1 (or a fraction of 0.5) the neighbour took it and fell below Hoover's 80 %
(20/38 -> 19/38 correct).

Effect (depth row, mean over ``TwoPointConfig.seed`` 0-4 on the bench frames, ``--repeats
1``): lidar 1.10 -> 1.05 cm, stereo 0.78 -> 0.68 cm; over seeds 5-9, lidar 1.25 -> 1.39
and stereo 0.65 -> 0.66 cm, when every strip point in the band went to the host: a host
grew past its own face (seed 9: a riser took points below the tread under it, and the
stair model no longer took it for that tread's riser). Points join only inside the
host's extent since: seeds 0-4 lidar 1.03, stereo 0.69 cm; seeds 5-9 lidar 1.24, stereo
0.65 cm (without the rule 1.25 and 0.65).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_fit_kernels import group_planes
from perception.planes.two_point_refine import point_voxels
from perception.planes.two_point_voxel_kernels import planes_around, voxel_planes


@njit(cache=True)
def strip_hosts(
    points, order, starts, around, label, num, sizes, ratio, normals, offsets, cos_apart, band
):
    """Per point the nearest much larger plane nearby at an angle within ``band`` of it.

    Args:
        points: (N, 3) points [m]; order, starts, around: :func:`voxel_neighbours`.
        label: (N,) plane per point, -1 for none; num: number of planes.
        sizes: (P,) points per plane; ratio: only planes with at least ``ratio`` times the
            points of the point's own plane count.
        normals: (P, 3) unit normals; offsets: (P,) [m] (``n . p = offset``).
        cos_apart: A plane counts when ``|n_p . n_q| < cos_apart`` (at an angle).
        band: (P,) distance from another plane below which a point of each plane is in
            that plane's band [m].

    Returns:
        ((N,) int64 plane per point, -1 for none and for unlabelled points; (P, P) int64
        counts: ``[p, q]`` points of plane p whose plane is q).
    """
    m = len(starts) - 1
    start, plane, _ = voxel_planes(order, starts, label, num)
    stamp = np.full(num, -1, np.int64)
    cand = np.empty(num, np.int64)
    out = np.full(len(points), -1, np.int64)
    counts = np.zeros((num, num), np.int64)
    for v in range(m):
        nc = planes_around(v, around, start, plane, stamp, cand)
        if nc < 2:
            continue
        for t in range(starts[v], starts[v + 1]):
            i = order[t]
            p = label[i]
            if p < 0:
                continue
            best = band[p]
            for c in range(nc):
                q = cand[c]
                if q == p or sizes[q] < ratio * sizes[p]:
                    continue
                dot = (
                    normals[p, 0] * normals[q, 0]
                    + normals[p, 1] * normals[q, 1]
                    + normals[p, 2] * normals[q, 2]
                )
                if abs(dot) >= cos_apart:
                    continue
                d = abs(
                    points[i, 0] * normals[q, 0]
                    + points[i, 1] * normals[q, 1]
                    + points[i, 2] * normals[q, 2]
                    - offsets[q]
                )
                if d < best:
                    best = d
                    out[i] = q
            if out[i] >= 0:
                counts[p, out[i]] += 1
    return out, counts


def hand_back_strips(
    points: np.ndarray, groups: list, config: TwoPointConfig, voxels: tuple | None = None
) -> list:
    """Groups that are strips of a much larger plane at an angle given back to it.

    Args:
        points: (N, 3) points [m], best centred near the origin.
        groups: Index arrays (into ``points``), sorted, one per plane, disjoint, each of at
            least ``min_cluster_size`` points.
        config: ``strip_fraction`` (None: groups returned as they are),
            ``strip_host_ratio``, ``border_band``, ``trim_sigmas``, ``merge_angle_deg``,
            ``reassign_cell``.
        voxels: :func:`~perception.planes.two_point_refine.point_voxels` of ``points``,
            computed when None.

    Returns:
        ``groups`` itself when no group is a strip; else the groups in their order without
        the strips, each host with the strip points in its band and inside its extent
        (:func:`within_extent`) added (sorted). A strip whose host is itself a strip hands
        its points to no plane.
    """
    num = len(groups)
    if config.strip_fraction is None or config.border_band == 0 or num < 2:
        return groups
    label = np.full(len(points), -1, dtype=np.int64)
    for k, members in enumerate(groups):
        label[members] = k
    _, means, normals, eigvals = group_planes(points, label, label >= 0, num)
    offsets = np.einsum("ij,ij->i", normals, means)
    _, order, starts, around = voxels if voxels is not None else point_voxels(points, config)
    sizes = np.array([len(g) for g in groups], dtype=np.int64)
    # A strip's points lie off the larger plane by their noise, as off their own fit.
    band = np.minimum(config.border_band, config.trim_sigmas * np.sqrt(eigvals[:, 0]))
    host, counts = strip_hosts(
        points, order, starts, around, label, num, sizes, float(config.strip_host_ratio),
        normals, offsets, math.cos(math.radians(config.merge_angle_deg)), band,
    )  # fmt: skip
    best = np.argmax(counts, axis=1)
    strip = counts[np.arange(num), best] >= config.strip_fraction * sizes
    if not strip.any():
        return groups
    gained: dict[int, list] = {}
    for p in np.flatnonzero(strip).tolist():
        q = int(best[p])
        if not strip[q]:
            members = groups[p]
            gained.setdefault(q, []).append(members[host[members] == q])
    out = []
    for k, g in enumerate(groups):
        if strip[k]:
            continue
        if k in gained:
            added = np.concatenate(gained[k])
            g = np.sort(np.concatenate([g, added[within_extent(points, g, added)]]))
        out.append(g)
    return out


@njit(cache=True)
def within_extent(points: np.ndarray, members: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Mask of the ``query`` points inside the extent of the plane of ``members``: the box
    of its points along its two in-plane principal axes (a strip's points join their host
    only where the host already is, so a host never grows past its own face).

    Args:
        points: (N, 3) points [m], best centred near the origin.
        members: Indices of the plane's points; query: indices of the points to test.

    Returns:
        (len(query),) bool.
    """
    centre = np.zeros(3)
    for i in members:
        for a in range(3):
            centre[a] += points[i, a]
    centre /= len(members)
    scatter = np.zeros((3, 3))
    for i in members:
        for a in range(3):
            for b in range(3):
                scatter[a, b] += (points[i, a] - centre[a]) * (points[i, b] - centre[b])
    _, axes = np.linalg.eigh(scatter)
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for i in members:
        for k in range(2):
            c = 0.0
            for a in range(3):
                c += (points[i, a] - centre[a]) * axes[a, k + 1]
            lo[k] = min(lo[k], c)
            hi[k] = max(hi[k], c)
    out = np.ones(len(query), np.bool_)
    for j in range(len(query)):
        i = query[j]
        for k in range(2):
            c = 0.0
            for a in range(3):
                c += (points[i, a] - centre[a]) * axes[a, k + 1]
            if c < lo[k] or c > hi[k]:
                out[j] = False
    return out


__all__ = ["hand_back_strips", "strip_hosts", "within_extent"]
