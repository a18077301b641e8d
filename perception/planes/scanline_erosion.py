"""Scan-line grouping, output fits on eroded regions: each plane's normal from its
pixels away from the region's border in the organized image (ours, for stereo depth).

SGBM (Hirschmüller 2008) matches blocks and aggregates costs along image paths, so it
rounds creases and nosings: on the block-median filtered depth image
(:mod:`perception.depth_filter`) the riser's top row lies behind the true riser (it
bends towards the tread above) and its bottom row in front of it (it fills the crease
with the tread below), by up to ~1 cm at 1-2 m. A total-least-squares fit through all of
a riser's pixels therefore leans back by 2-7 deg (up to 14 deg on the far, 4-5 row risers
of the start pose), which moves the riser's intersection with the tread above back and
with the tread below forward: both treads come out short (bench seed 0, 4 frames,
`stereo/scanline`: mean depth error 1.37 cm, -0.5 to -1.3 cm on most treads). Scan-line
grouping's own core fits (:func:`perception.planes.scanline_refine.core_moments`) drop
whole border lines, which does not help where the image rows cross a riser diagonally
(the trunk turned on the spiral: each row runs from the riser's bottom to its top).

:func:`eroded_normals` therefore fits each plane, as normalized cuts does with
``NCutsConfig.fit_erosion`` (:mod:`perception.planes.ncuts`), to its pixels eroded by
``erosion`` pixels in the 4-neighbourhood (a pixel survives one round when its four
image neighbours carry its label: pixels next to another plane, an unlabelled or invalid
pixel or the image border go). Its inliers, centroid and hull stay those of the whole
region (:func:`perception.planes.scanline_planes.build_planes` with ``fitted``). The
eroded fit is kept only when the core still has ``min_points`` pixels and spreads at
least ``min_extent`` (2 cm std, i.e. ~7 cm for a uniform band) along the plane's
narrower in-plane axis: SGBM's depth errors are correlated along image rows, so a core
of two rows (a far riser, or a tread strip seen at a grazing angle) fixes its tilt across
the rows by two row offsets only (a far riser's core of 2 rows, 1.6 cm std, fitted 13.6
deg off vertical on seed 0's start pose, against 1.3 deg with all its pixels).
"""

from __future__ import annotations

import numpy as np

from perception.planes.scanline_fit import njit


def eroded_labels(labels: np.ndarray, erosion: int) -> np.ndarray:
    """Labels of an organized image eroded ``erosion`` times in the 4-neighbourhood.

    Args:
        labels: (rows, cols) int labels, negative for none.
        erosion: Rounds of erosion (>= 0).

    Returns:
        (rows, cols) labels, -1 where a pixel did not survive; outside the image counts
        as no label (as ``scipy.ndimage.binary_erosion`` with ``border_value=0``).
    """
    out = np.asarray(labels)
    rows, cols = out.shape
    for _ in range(erosion):
        keep = out >= 0
        pad = np.pad(out, 1, constant_values=-1)
        for dr, dc in ((0, 1), (2, 1), (1, 0), (1, 2)):
            keep &= pad[dr : dr + rows, dc : dc + cols] == out
        out = np.where(keep, out, -1)
    return out


@njit(cache=True, error_model="numpy")
def eroded_moments(points, image, rows, cols, num):
    """Count, mean and covariance of each label's pixels that survive one more round of
    4-neighbourhood erosion of ``image``.

    Args:
        points: Cloud points (rows * cols, 3) [m], row-major.
        image: Labels (rows * cols,) int64, negative for none.
        rows, cols: Image shape.
        num: Number of labels.

    Returns:
        (count (num,), mean (num, 3) [m], covariance (num, 3, 3) [m^2]); the sums are
        taken about each label's first surviving point (no cancellation far from the
        origin).
    """
    count = np.zeros(num)
    ref = np.zeros((num, 3))
    s1 = np.zeros((num, 3))
    s2 = np.zeros((num, 3, 3))
    for r in range(1, rows - 1):  # border pixels never survive (outside = no label)
        for c in range(1, cols - 1):
            i = r * cols + c
            k = image[i]
            if k < 0:
                continue
            if image[i - 1] != k or image[i + 1] != k:
                continue
            if image[i - cols] != k or image[i + cols] != k:
                continue
            if count[k] == 0:
                for a in range(3):
                    ref[k, a] = points[i, a]
            count[k] += 1
            d0 = points[i, 0] - ref[k, 0]
            d1 = points[i, 1] - ref[k, 1]
            d2 = points[i, 2] - ref[k, 2]
            s1[k, 0] += d0
            s1[k, 1] += d1
            s1[k, 2] += d2
            s2[k, 0, 0] += d0 * d0
            s2[k, 0, 1] += d0 * d1
            s2[k, 0, 2] += d0 * d2
            s2[k, 1, 1] += d1 * d1
            s2[k, 1, 2] += d1 * d2
            s2[k, 2, 2] += d2 * d2
    mean = np.zeros((num, 3))
    cov = np.zeros((num, 3, 3))
    for k in range(num):
        n = count[k]
        if n == 0:
            continue
        m0, m1, m2 = s1[k, 0] / n, s1[k, 1] / n, s1[k, 2] / n
        mean[k, 0], mean[k, 1], mean[k, 2] = ref[k, 0] + m0, ref[k, 1] + m1, ref[k, 2] + m2
        m = (m0, m1, m2)
        for a in range(3):
            for b in range(a, 3):
                v = s2[k, a, b] / n - m[a] * m[b]
                cov[k, a, b] = v
                cov[k, b, a] = v
    return count, mean, cov


def eroded_normals(
    points: np.ndarray,
    idx: np.ndarray,
    lab: np.ndarray,
    num: int,
    shape: tuple[int, int],
    *,
    erosion: int,
    min_points: int,
    min_extent: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per label the total-least-squares normal of its eroded pixels, where usable.

    Args:
        points: All cloud points (N, 3) [m], row-major over ``shape``.
        idx: Cloud index of each valid point (ascending).
        lab: Label per valid point (-1: none), 0..num-1.
        num: Number of labels.
        shape: (rows, cols) of the organized cloud.
        erosion: Rounds of 4-neighbourhood erosion (>= 1).
        min_points: A label's eroded core needs at least this many pixels [-].
        min_extent: ... and this standard deviation along its narrower in-plane axis
            (the square root of its covariance's middle eigenvalue) [m].

    Returns:
        (normals (num, 3), use (num,) bool): the fitted unit normals (sign arbitrary) and
        whether each is to be used (the ``fitted`` argument of
        :func:`perception.planes.scanline_planes.build_planes`).
    """
    rows, cols = shape
    image = np.full(rows * cols, -1, np.int64)
    image[idx] = lab
    if erosion > 1:  # all rounds but the last here, the last in the kernel
        image = eroded_labels(image.reshape(rows, cols), erosion - 1).reshape(-1)
    pts = np.ascontiguousarray(points, dtype=np.float64)
    count, _, cov = eroded_moments(pts, image, rows, cols, num)
    eigvals, eigvecs = np.linalg.eigh(cov)  # LAPACK's, batched (as build_planes)
    normals = np.ascontiguousarray(eigvecs[:, :, 0])
    spread = np.sqrt(np.clip(eigvals[:, 1], 0.0, None))
    use = (count >= max(min_points, 3)) & (spread >= min_extent)
    return normals, use


__all__ = ["eroded_labels", "eroded_moments", "eroded_normals"]
