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
    core = eroded_labels(image.reshape(rows, cols), erosion).reshape(-1)
    members = np.flatnonzero(core >= 0)
    k = core[members]
    p = points[members]
    count = np.bincount(k, minlength=num).astype(np.float64)
    safe = np.maximum(count, 1.0)
    mean = np.stack([np.bincount(k, p[:, i], minlength=num) for i in range(3)], 1) / safe[:, None]
    d = p - mean[k]
    cov = np.empty((num, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(k, d[:, i] * d[:, j], minlength=num)
    cov /= safe[:, None, None]
    eigvals, eigvecs = np.linalg.eigh(cov)
    normals = np.ascontiguousarray(eigvecs[:, :, 0])
    spread = np.sqrt(np.clip(eigvals[:, 1], 0.0, None))
    use = (count >= max(min_points, 3)) & (spread >= min_extent)
    return normals, use


__all__ = ["eroded_labels", "eroded_normals"]
