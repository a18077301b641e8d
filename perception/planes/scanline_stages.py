"""Scan-line grouping, steps 2-4 on line segments in one compiled call (numba).

:func:`regions` runs :func:`~perception.planes.scanline_regions.neighbours`,
:func:`~perception.planes.scanline_regions.seed_and_grow` (seeds and region growing,
Oßwald et al. 2011, Sec. IV), :func:`~perception.planes.scanline_refine.merge` and the
rounds of :func:`~perception.planes.scanline_refine.core_moments` and
:func:`~perception.planes.scanline_refine.reassign` (refinement, ours), the same kernels
in the same order as one Python call each, without the interpreter, dispatch and boxing
of the intermediate arrays between them (seven calls per sweep). Thresholds and their
paper values: :class:`perception.planes.scanline.ScanlineConfig`.
"""

from __future__ import annotations

from perception.planes.scanline_fit import njit
from perception.planes.scanline_refine import core_moments, merge, reassign
from perception.planes.scanline_regions import neighbours, seed_and_grow


@njit(cache=True, error_model="numpy")
def regions(
    st,
    en,
    row,
    col,
    x,
    y,
    z,
    m,
    sigma,
    mf,
    row_gap_distance,
    seed_factor,
    sigma_floor,
    grow_factor,
    offset_factor,
    min_plane_points,
    min_plane_lines,
    max_grow_iterations,
    merge_factor,
    cos_merge,
    core_band,
    cos_apart,
    core_min_lines,
    reassign_passes,
    by_offset,
):
    """Region labels of the line segments after growing, merging and reassignment.

    Args:
        st, en, row, col, x, y, z, m, sigma: Segments and points as
            :func:`~perception.planes.scanline_lines.extract_lines_and_means` and
            :func:`~perception.planes.scanline_lines.valid_centred` give them.
        mf: The moments the refinement's planes are fitted to (``m`` or the line means).
        row_gap_distance, seed_factor, sigma_floor, grow_factor, offset_factor,
        min_plane_points, min_plane_lines, max_grow_iterations, merge_factor, core_band,
        core_min_lines, reassign_passes: The :class:`ScanlineConfig` fields.
        cos_merge, cos_apart: Cosines of ``merge_angle_deg`` and ``core_angle_deg``.
        by_offset: ``reassign_by == "offset"``.

    Returns:
        (label per segment, -1 for none; number of regions).
    """
    src, dst, down_ptr, nbr, ptr = neighbours(st, en, row, col, x, y, z, row_gap_distance)
    label, num = seed_and_grow(
        m,
        sigma,
        src,
        dst,
        down_ptr,
        nbr,
        ptr,
        seed_factor,
        sigma_floor,
        grow_factor,
        offset_factor,
        min_plane_points,
        min_plane_lines,
        max_grow_iterations,
    )
    label, num = merge(m, label, num, src, dst, st, en, merge_factor, sigma_floor, cos_merge)
    for _ in range(reassign_passes):
        R = core_moments(m, mf, label, num, src, dst, st, en, core_band, cos_apart, core_min_lines)
        label, num = reassign(
            m, sigma, label, num, src, dst, grow_factor, offset_factor, R, by_offset
        )
    return label, num


__all__ = ["regions"]
