"""Scan-line grouping, output: :class:`Plane` objects from per-point labels, fast.

The same planes as :func:`perception.planes.base.make_plane` builds (total-least-squares
fit of the inliers, normal towards the sensor or up, convex hull of the inliers projected
on the plane in the same in-plane basis), computed for all planes in one pass over the
points instead of one numpy / Qhull round trip per plane:

- the inliers' means and centred covariances in a numba kernel, which also gathers their
  coordinates into contiguous arrays (plane by plane) for the hulls; the
  eigen-decomposition in one batched ``numpy.linalg.eigh`` call (or, for scan-line, by
  Jacobi rotations: :func:`~perception.planes.scanline_fit.covariance_eigen`), the normals
  oriented in one compiled loop;
- the hull of each plane's inliers on its plane by
  :func:`perception.planes.scanline_hull.hulls_xyz` (Andrew's monotone chain after an
  Akl-Toussaint octagon prefilter and one quickhull step), all planes in one compiled
  call; ``hull``, ``hull_xyz`` and ``hulls_xyz`` are re-exported here.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from models.errors import ConfigError
from perception.planes.base import Plane
from perception.planes.scanline_fit import covariance_eigen, njit
from perception.planes.scanline_hull import hull, hull_xyz, hulls_xyz

__all__ = [
    "build_planes",
    "hull",
    "hull_xyz",
    "hulls_xyz",
    "orient",
    "plane_arrays",
    "use_fitted",
]


@njit(cache=True, error_model="numpy")
def plane_arrays(points, origins, idx, lab, num, min_points):
    """Inliers, centroids, covariances and viewpoints of the planes, and the cloud labels.

    Args:
        points: All cloud points (N, 3) [m].
        origins: Per-point sensor origins (N, 3) [m], or an empty (0, 3) array.
        idx: Cloud index of each valid point (ascending).
        lab: Label per valid point (-1: none), 0..num-1.
        num: Number of labels.
        min_points: Labels with fewer points are dropped.

    Returns:
        (members, bounds, centroids (K, 3), covariances (K, 3, 3) [m^2], viewpoints (K, 3),
        labels (N,) int32, X, Y, Z): ``members[bounds[k]:bounds[k + 1]]`` are the cloud
        indices (ascending) of kept plane k; the viewpoint is the mean origin of every
        ``len // 64``-th inlier (zeros without origins); labels index the kept planes;
        ``X, Y, Z`` are the members' coordinates [m] (contiguous, for the hulls).
    """
    count = np.zeros(num, np.int64)
    # By runs of equal labels: one add per run, not an increment per point through memory
    # (a chain of stores and reloads of the same counter along a run).
    npts = len(lab)
    p = 0
    while p < npts:
        kl = lab[p]
        q = p + 1
        while q < npts and lab[q] == kl:
            q += 1
        if kl >= 0:
            count[kl] += q - p
        p = q
    plane_of_label = np.full(num, -1, np.int64)
    K = 0
    for k in range(num):
        if count[k] >= min_points:
            plane_of_label[k] = K
            K += 1
    bounds = np.zeros(K + 1, np.int64)
    for k in range(num):
        if plane_of_label[k] >= 0:
            bounds[plane_of_label[k] + 1] = count[k]
    for k in range(K):
        bounds[k + 1] += bounds[k]
    fill = bounds[:-1].copy()
    members = np.empty(bounds[K], np.int64)
    X, Y, Z = np.empty(bounds[K]), np.empty(bounds[K]), np.empty(bounds[K])
    labels = np.full(points.shape[0], -1, np.int32)
    sums = np.zeros((K, 3))
    # Runs of equal labels (a scan-line piece's points are consecutive): the fill position
    # and the coordinate sums stay in registers along a run instead of a store-to-load
    # chain through memory per point (the same additions in the same order: same sums).
    p = 0
    while p < npts:
        kl = lab[p]
        k = plane_of_label[kl] if kl >= 0 else -1
        if k < 0:
            p += 1
            continue
        f = fill[k]
        s0, s1, s2 = sums[k, 0], sums[k, 1], sums[k, 2]
        # Unsigned indices (all are >= 0): no negative-index wraparound code per access.
        fu = np.uint64(f)
        while p < npts and lab[p] == kl:
            i = np.uint64(idx[p])
            px, py, pz = points[i, 0], points[i, 1], points[i, 2]
            members[fu] = i
            X[fu], Y[fu], Z[fu] = px, py, pz
            fu += np.uint64(1)
            labels[i] = k
            s0 += px
            s1 += py
            s2 += pz
            p += 1
        fill[k] = f + np.int64(fu - np.uint64(f))
        sums[k, 0], sums[k, 1], sums[k, 2] = s0, s1, s2
    centroids = np.zeros((K, 3))
    covs = np.zeros((K, 3, 3))
    views = np.zeros((K, 3))
    for k in range(K):
        n = bounds[k + 1] - bounds[k]
        cx, cy, cz = sums[k, 0] / n, sums[k, 1] / n, sums[k, 2] / n
        sxx = sxy = sxz = syy = syz = szz = 0.0
        Xk, Yk, Zk = (
            X[bounds[k] : bounds[k + 1]],
            Y[bounds[k] : bounds[k + 1]],
            Z[bounds[k] : bounds[k + 1]],
        )
        for t in range(n):  # views indexed from 0: no wraparound code
            dx, dy, dz = Xk[t] - cx, Yk[t] - cy, Zk[t] - cz
            sxx += dx * dx
            sxy += dx * dy
            sxz += dx * dz
            syy += dy * dy
            syz += dy * dz
            szz += dz * dz
        centroids[k, 0], centroids[k, 1], centroids[k, 2] = cx, cy, cz
        covs[k, 0, 0], covs[k, 0, 1], covs[k, 0, 2] = sxx / n, sxy / n, sxz / n
        covs[k, 1, 0], covs[k, 1, 1], covs[k, 1, 2] = sxy / n, syy / n, syz / n
        covs[k, 2, 0], covs[k, 2, 1], covs[k, 2, 2] = sxz / n, syz / n, szz / n
        if origins.shape[0] > 0:  # sums in registers (the same additions in the same order)
            step = max(1, n // 64)
            vn = 0
            ox = oy = oz = 0.0
            for t in range(bounds[k], bounds[k + 1], step):
                i = members[t]
                ox += origins[i, 0]
                oy += origins[i, 1]
                oz += origins[i, 2]
                vn += 1
            views[k, 0], views[k, 1], views[k, 2] = ox / vn, oy / vn, oz / vn
    return members, bounds, centroids, covs, views, labels, X, Y, Z


@njit(cache=True, error_model="numpy")
def orient(centroids, eigvecs, views, towards_views):
    """Normals (K, 3) and offsets (K,) [m] of the planes, as :func:`base.make_plane` orients
    them: the eigenvector of the smallest eigenvalue (``eigvecs[k][:, 0]``, from
    ``np.linalg.eigh`` as :func:`base.fit_plane`), turned towards the plane's viewpoint when
    ``towards_views``, else upwards (+z); one compiled loop instead of batched numpy calls.
    """
    K = centroids.shape[0]
    normals = np.empty((K, 3))
    offsets = np.empty(K)
    for k in range(K):
        nx, ny, nz = eigvecs[k, 0, 0], eigvecs[k, 1, 0], eigvecs[k, 2, 0]
        cx, cy, cz = centroids[k, 0], centroids[k, 1], centroids[k, 2]
        off = nx * cx + ny * cy + nz * cz
        if towards_views:
            flip = nx * (views[k, 0] - cx) + ny * (views[k, 1] - cy) + nz * (views[k, 2] - cz) < 0
        else:
            flip = nz < 0
        if flip:
            nx, ny, nz, off = -nx, -ny, -nz, -off
        normals[k, 0], normals[k, 1], normals[k, 2], offsets[k] = nx, ny, nz, off
    return normals, offsets


@njit(cache=True, error_model="numpy")
def use_fitted(
    lab, idx, members, bounds, fitted_normals, use, centroids, covs, normals, offsets, rms
):
    """Replace, in place, the normal, offset [m] and rms [m] of each kept plane whose label
    has ``use``: the fitted normal turned like the inliers' fit, the offset through the
    inliers' centroid, the rms about that plane (``sqrt(n^T C n)``); one compiled loop, the
    same operations in the same order as the numpy expressions it replaced (same bits).

    Args:
        lab: Label per valid point (-1: none), 0..num-1 with ``num = len(use)``.
        idx: Cloud index of each valid point (ascending).
        members, bounds: The kept planes' inliers from :func:`plane_arrays` (a plane's
            label is that of its first inlier, found by binary search in ``idx``).
        fitted_normals, use: Per label (num, 3) unit normals and (num,) bool.
        centroids, covs: Per kept plane (K, 3) [m] and (K, 3, 3) [m^2].
        normals, offsets, rms: Per kept plane, updated in place.
    """
    for K in range(len(bounds) - 1):
        k = lab[np.searchsorted(idx, members[bounds[K]])]
        if use[k]:
            nx, ny, nz = fitted_normals[k, 0], fitted_normals[k, 1], fitted_normals[k, 2]
            # numpy's einsum("ij,ij->i") sums three products as (p0 + p2) + p1 (two SIMD
            # lanes), into an output of zeros.
            dot = 0.0 + ((nx * normals[K, 0] + nz * normals[K, 2]) + ny * normals[K, 1])
            sign = -1.0 if dot < 0 else 1.0
            nx, ny, nz = nx * sign, ny * sign, nz * sign
            normals[K, 0], normals[K, 1], normals[K, 2] = nx, ny, nz
            off = (nx * centroids[K, 0] + nz * centroids[K, 2]) + ny * centroids[K, 1]
            offsets[K] = 0.0 + off
            n = (nx, ny, nz)
            q = 0.0  # einsum("ki,kij,kj->k"): (n_i C_ij) n_j, i outer, j inner
            for i in range(3):
                for j in range(3):
                    q += n[i] * covs[K, i, j] * n[j]
            rms[K] = np.sqrt(max(q, 0.0))


@njit(cache=True, error_model="numpy")
def _oriented_hulls(
    centroids, eigvecs, views, towards_views, lab, idx, members, bounds, fitted_normals, use,
    covs, rms, X, Y, Z,
):  # fmt: skip
    """:func:`orient`, then :func:`use_fitted` (when ``use`` is not empty; ``rms`` updated in
    place), then :func:`hulls_xyz`, in one compiled call: (normals, offsets, polygons,
    vertex bounds)."""
    normals, offsets = orient(centroids, eigvecs, views, towards_views)
    if len(use) > 0:
        use_fitted(
            lab, idx, members, bounds, fitted_normals, use, centroids, covs, normals, offsets, rms
        )
    polygons, vb = hulls_xyz(X, Y, Z, bounds, normals, offsets)
    return normals, offsets, polygons, vb


def build_planes(points, idx, lab, num, origins, min_points, fitted=None, *, eigen="lapack"):
    """:class:`Plane` objects of the labelled points, as :func:`base.make_plane` builds them.

    Args:
        points: All cloud points (N, 3) [m] (NaN rows allowed).
        idx: Cloud index of each valid point (ascending).
        lab: Label per valid point (-1: none), labels 0..num-1.
        num: Number of labels.
        origins: Per-point sensor origins (N, 3) [m] or None; a subsample of each plane's
            (every ``len // 64``-th inlier) orients its normal towards the sensor, else the
            normal points up.
        min_points: Labels with fewer points are dropped.
        fitted: Optional (normals (num, 3), use (num,) bool) per label: where ``use``, the
            plane reports that normal (turned like the inliers' fit) through its inliers'
            centroid, its rms about that plane and its hull on it (scan-line's line-mean
            fits, :mod:`~perception.planes.scanline_denoise`); None: the inliers' fits.
        eigen: ``"lapack"``: the inliers' covariances decomposed by ``numpy.linalg.eigh``
            (the bits of :func:`base.make_plane`); ``"jacobi"``: by
            :func:`~perception.planes.scanline_fit.covariance_eigen` in the same compiled
            loop for all planes (the same to rounding, without numpy's overhead).

    Returns:
        (planes in label order, labels (N,) int32 indexing them, -1 for none).
    """
    orig = np.zeros((0, 3)) if origins is None else np.ascontiguousarray(origins, np.float64)
    members, bounds, centroids, covs, views, labels, X, Y, Z = plane_arrays(
        points, orig, idx, lab, num, min_points
    )
    if len(centroids) == 0:
        return [], labels
    if eigen not in ("lapack", "jacobi"):
        raise ConfigError("eigen", eigen, "'lapack' or 'jacobi'")
    if eigen == "jacobi":
        eigvals, eigvecs, rms = covariance_eigen(covs)
    else:
        eigvals, eigvecs = np.linalg.eigh(covs)  # LAPACK's compiled once in numpy
        eigvals = np.clip(eigvals, 0.0, None)
        rms = np.sqrt(eigvals[:, 0])
    if fitted is None:
        fitted = (np.zeros((0, 3)), np.zeros(0, np.bool_))
    normals, offsets, polygons, vb = _oriented_hulls(
        centroids, eigvecs, views, origins is not None, lab, idx, members, bounds,
        fitted[0], fitted[1], covs, rms, X, Y, Z,
    )  # fmt: skip
    planes = planes_from_arrays(
        members, bounds, normals, offsets, centroids, eigvals, rms, polygons, vb
    )
    return planes, labels


# Plane is a frozen dataclass whose __init__ only stores its fields, one
# object.__setattr__ call each (most of the CPU of building ~60 planes per sweep); filling
# the instance dict in one call builds the same objects. Used only while Plane has exactly
# these fields and no __post_init__, else the constructor.
_PLANE_FIELDS = ("normal", "offset", "inliers", "centroid", "eigenvalues", "rms", "polygon")
_FAST_PLANES = (
    tuple(f.name for f in dataclasses.fields(Plane)) == _PLANE_FIELDS
    and not hasattr(Plane, "__post_init__")
    and not hasattr(Plane, "__slots__")
)


def planes_from_arrays(
    members: np.ndarray,
    bounds: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    centroids: np.ndarray,
    eigvals: np.ndarray,
    rms: np.ndarray,
    polygons: np.ndarray,
    vb: np.ndarray,
) -> list[Plane]:
    """One :class:`Plane` per row of the batched arrays (plane ``k``'s inliers are
    ``members[bounds[k]:bounds[k + 1]]``, its polygon ``polygons[vb[k]:vb[k + 1]]``; its
    normal, centroid and eigenvalues are row views of ``normals``, ``centroids`` and
    ``eigvals``)."""
    b, v = bounds.tolist(), vb.tolist()
    inliers = [members[i:j] for i, j in zip(b[:-1], b[1:], strict=True)]
    outlines = [polygons[i:j] for i, j in zip(v[:-1], v[1:], strict=True)]
    rows = zip(
        list(normals),
        offsets.tolist(),
        inliers,
        list(centroids),
        list(eigvals),
        rms.tolist(),
        outlines,
        strict=True,
    )
    if not _FAST_PLANES:
        return [
            Plane(normal=n, offset=o, inliers=i, centroid=c, eigenvalues=e, rms=r, polygon=p)
            for n, o, i, c, e, r, p in rows
        ]
    # What the frozen __init__ does, without its per-field setattr: the instance dict in
    # one assignment.
    new, set_attr = object.__new__, object.__setattr__
    planes = []
    for n, o, i, c, e, r, p in rows:
        plane = new(Plane)
        set_attr(
            plane,
            "__dict__",
            {
                "normal": n,
                "offset": o,
                "inliers": i,
                "centroid": c,
                "eigenvalues": e,
                "rms": r,
                "polygon": p,
            },
        )
        planes.append(plane)
    return planes
