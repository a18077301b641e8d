"""Scan-line grouping plane segmentation on an organized range image.

Jiang & Bunke (1994), "Fast segmentation of range images into planar regions by scan line
grouping", with the seed and growth rules of Gutmann et al. (2008), "3D perception and
environment map generation for humanoid robot navigation", as compared by Oßwald et al.
(2011), "From 3D point clouds to climbing stairs: A comparison of plane segmentation
approaches for humanoids", Sec. IV:

1. Every image row (a scan line) is split into groups at gaps larger than 5 cm between
   consecutive valid points. A least-squares line is fitted to each group and the group is
   split recursively at the point farthest from its chord while more than 15 consecutive
   points lie on one side of the fitted line (run test), or while the farthest point is
   more than 5 noise sigmas off the line (ours; the noise comes from second differences of
   the points across the line). Line segments with fewer than 5 points or shorter than
   5 cm are dropped.
2. Line segments of neighbouring rows are neighbours where they overlap in column range and
   (ours) their points in the middle of the overlap are closer than 10 cm.
   A seed is three line segments in neighbouring rows, overlapping in column range, whose
   joint plane fit has ``sigma <= 2 * sigma_line`` for each of the three lines; seeds are
   tried best (lowest sigma, then most points) first.
3. A region grows by every line segment of a neighbouring row (overlapping in columns) whose
   RMS distance to the region's plane is ``<= 2.5 * sigma_line`` and (ours) whose mean
   signed distance is ``<= 1 * sigma_line`` (applied once the region has more than its
   3 seed lines, whose plane is too uncertain); the plane is refitted and growth repeated
   until the region is stable. Seeds that do not grow past 3 lines are kept last, only if
   no larger region took their lines (three parallel scan lines fit a plane even across an
   edge).
4. Refinement (ours, thresholds in :class:`ScanlineConfig`): co-planar neighbouring planes
   (neighbours by a row edge, or pieces of one split scan line) are merged (joint sigma
   <= 1.5 * the larger of the grown regions' sigmas, normals within 11 deg); in two
   passes each line moves to the passing neighbouring plane nearest by its mean signed
   distance, the planes fitted to the regions' cores (without the lines within 2 cm of a
   neighbouring plane at more than 11 deg); points farther than 3 plane sigmas are trimmed;
   unlabelled points and segment ends join an image neighbour's plane when within that
   distance and nearer than to their own plane. The planes of the refinement and the
   reported ones are fitted through the lines' means along their directions, without the
   range noise across each line (:mod:`~perception.planes.scanline_denoise`); on stereo
   depth (``fit_erosion``) they take the normals of their regions eroded by one pixel
   (:mod:`~perception.planes.scanline_erosion`).

Mostly line segments are touched, not points: each segment keeps its moment sums
(count, sum of points, sum of outer products), so a plane fit of any union of segments is
O(1) from sums. Every sigma in a ratio test is floored at 0.1 mm so that noise-free data
(sigma ~ 0) works. Planes with fewer than 30 points are discarded.

Implementation: each step is a ``numba.njit(cache=True)`` kernel over flat arrays (the
valid points in row-major order, line segments as ``[start, end)`` point ranges, neighbour
lists in CSR form), one module per concept: :mod:`~perception.planes.scanline_fit`
(closed-form line / plane fits from moment sums), :mod:`~perception.planes.scanline_valid`
(the valid points, centred), :mod:`~perception.planes.scanline_lines`
(step 1), :mod:`~perception.planes.scanline_regions` (steps 2-3; the seeds in
:mod:`~perception.planes.scanline_seeds`; both with step 4's merges and reassignment in one
compiled call, :mod:`~perception.planes.scanline_stages`),
:mod:`~perception.planes.scanline_refine` (step 4), :mod:`~perception.planes.scanline_denoise`
(line-mean fits) and
:mod:`~perception.planes.scanline_planes` (the :class:`Plane` objects: fits and convex
hulls as :func:`perception.planes.base.make_plane` computes them, to rounding: the
covariances decomposed by Jacobi rotations, not LAPACK; the hulls in
:mod:`~perception.planes.scanline_hull`) and :mod:`~perception.planes.scanline_sort` (the
one stable sort the kernels share).
:mod:`~perception.planes.scanline_bench` times it. The first call of a process loads the
compiled kernels from numba's cache (about 1 s), or compiles them when there is none
(35-45 s of CPU once per checkout on the shared 2-core machine).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from models.errors import ConfigError, PointCloudError
from perception.cloud import PointCloud
from perception.planes.base import Segmentation
from perception.planes.scanline_denoise import region_normals
from perception.planes.scanline_erosion import eroded_normals
from perception.planes.scanline_lines import extract_lines_and_means
from perception.planes.scanline_planes import build_planes
from perception.planes.scanline_refine import refine_points
from perception.planes.scanline_stages import regions
from perception.planes.scanline_valid import valid_centred


@dataclass(frozen=True, kw_only=True)
class ScanlineConfig:
    """Thresholds of scan-line grouping (paper values from Oßwald et al. 2011, Sec. IV)."""

    gap_distance: float = 0.05
    """Split a scan line where consecutive valid points are farther apart [m] (paper: 5 cm)."""
    row_gap_distance: float = 0.1
    """Line segments of neighbouring rows are neighbours only where they overlap in columns
    and their points at the middle of the overlap are closer than this [m] (ours; column
    overlap alone links surfaces across a depth jump)."""
    run_length: int = 15
    """Split a line while more than this many consecutive points lie on one side of it
    (run test; paper: 15)."""
    split_factor: float = 5.0
    """Also split while the farthest point is more than this many noise sigmas off the
    fitted line; the noise is estimated per line from second differences of its points
    across the line (not a paper value: "clearly off the line compared with the noise")."""
    min_line_points: int = 5
    """Drop line segments with fewer points (paper: 5)."""
    min_line_length: float = 0.05
    """Drop line segments whose end points are closer than this [m] (paper: 5 cm)."""
    seed_factor: float = 2.0
    """Seed: joint plane sigma of three lines <= this times each line's sigma (paper: 2)."""
    grow_factor: float = 2.5
    """Growth: a line's RMS distance to the plane <= this times its own sigma (paper: 2.5)."""
    sigma_floor: float = 1e-4
    """Lower bound on every sigma in the ratio tests [m] (ours; lets noise-free data work)."""
    offset_factor: float = 1.0
    """Growth also needs the line's mean signed distance to the plane <= this times its
    sigma (ours: a line parallel to the plane just off it, such as a riser line below a
    nosing, can pass the RMS test but not this one)."""
    merge_factor: float = 1.5
    """Merge neighbouring planes when the joint sigma <= this times the larger of their
    sigmas (floored) (ours)."""
    merge_angle_deg: float = 11.0
    """Planes whose normals are more than this apart [deg] never merge, whatever their joint
    sigma (ours; the merge angle of two-point sampling, Oßwald et al. 2011 Sec. V-B: 11 deg;
    with the lidar's 8 mm sigma floor, small faces of neighbouring boxes at 50-65 deg passed
    the sigma test); 90 or more = no angle test (the test compares ``|cos|`` of the
    normals' angle)."""
    trim_factor: float = 3.0
    """Trim points farther than this many plane sigmas (floored) from their plane; border
    points within it join the plane (ours)."""
    border_passes: int = 1
    """Passes of border growth: each lets planes take one more ring of image neighbours
    that lie within the trim distance (ours)."""
    core_band: float = 0.02
    """Reassignment fits each region's plane to its core: without its border lines, those
    within this RMS distance [m] of a neighbouring region's plane at more than
    ``core_angle_deg`` to its own (ours; two-point's ``border_band``, 2 cm: a scan line
    along a tread's front edge fits the riser plane too and tilts it); 0 = all lines."""
    core_angle_deg: float = 11.0
    """Planes more than this apart [deg] count as at an angle for the core fits (ours; the
    merge angle of two-point sampling, Oßwald et al. 2011 Sec. V-B: 11 deg)."""
    core_min_lines: int = 2
    """A region whose core keeps fewer lines is fitted to all its lines (ours)."""
    reassign_by: Literal["offset", "rms"] = "offset"
    """Among the passing planes a line moves to the one nearest by its mean signed distance
    (``"offset"``, ours) or by its RMS distance (``"rms"``). The lidar's range noise lies
    along the beam, which meets a riser nearly head-on and a tread at a glancing angle: by
    RMS, a riser line just below a nosing fits the tread better than its own riser; its
    mean position is not biased so."""
    line_mean_fits: bool = True
    """Refinement and the reported planes fit planes through the lines' means and along
    their directions, leaving out the scatter across each line, which is range noise (ours,
    :mod:`~perception.planes.scanline_denoise`); False: total least squares over all
    points."""
    fit_erosion: int = 0
    """Reported planes take the normal fitted to their pixels eroded by this many pixels
    (4-neighbourhood of the organized image) where that core keeps ``min_plane_points / 2``
    pixels and ``fit_erosion_min_extent`` of spread (ours, for stereo: SGBM rounds creases
    and nosings, which tilts a riser fitted with its border pixels;
    :mod:`~perception.planes.scanline_erosion`); needs ``line_mean_fits`` off; 0: all
    points (the default)."""
    fit_erosion_min_extent: float = 0.02
    """The eroded core's standard deviation along the plane's narrower in-plane axis must
    be at least this for its fit to be used [m] (ours; 2 cm: ~7 cm of a 12 cm riser)."""
    reassign_passes: int = 2
    """Rounds of reassignment, each with the planes (cores) of the previous round (ours)."""
    min_plane_points: int = 30
    """Discard planes with fewer points (ours)."""
    min_plane_lines: int = 4
    """Regions of fewer line segments (seeds that did not grow) are kept only when their
    lines end up in no larger region (ours)."""
    max_grow_iterations: int = 20
    """Refit-and-regrow iterations per region before giving up on convergence (ours)."""
    max_split_rounds: int = 64
    """Bound on rounds of recursive line splitting (ours)."""

    def __post_init__(self):
        positive = (
            "gap_distance",
            "row_gap_distance",
            "split_factor",
            "seed_factor",
            "grow_factor",
            "sigma_floor",
        )
        positive += ("offset_factor", "merge_factor", "trim_factor")
        lengths = ("min_line_length", "core_band", "fit_erosion_min_extent")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in positive + lengths and (
                isinstance(value, bool) or not isinstance(value, (int, float))
            ):
                raise ConfigError(f"scanline.{f.name}", value, "a number")
            if f.name in positive and not value > 0:
                raise ConfigError(f"scanline.{f.name}", value, "a number > 0")
            if f.name in lengths and not value >= 0:
                raise ConfigError(f"scanline.{f.name}", value, "a length >= 0 m")
        if not isinstance(self.line_mean_fits, bool):
            raise ConfigError("scanline.line_mean_fits", self.line_mean_fits, "true or false")
        if self.fit_erosion and self.line_mean_fits:
            raise ConfigError(
                "scanline.fit_erosion", self.fit_erosion, "0 while line_mean_fits is on"
            )
        if self.reassign_by not in ("offset", "rms"):
            raise ConfigError("scanline.reassign_by", self.reassign_by, "'offset' or 'rms'")
        if not 0 < self.merge_angle_deg <= 180:
            raise ConfigError("scanline.merge_angle_deg", self.merge_angle_deg, "in (0, 180] deg")
        if not 0 < self.core_angle_deg < 90:
            raise ConfigError("scanline.core_angle_deg", self.core_angle_deg, "in (0, 90) deg")
        for name, low in (
            ("run_length", 1),
            ("min_line_points", 3),
            ("min_plane_points", 3),
            ("min_plane_lines", 3),
            ("max_grow_iterations", 1),
            ("border_passes", 0),
            ("fit_erosion", 0),
            ("max_split_rounds", 1),
            ("core_min_lines", 2),
            ("reassign_passes", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"scanline.{name}", value, f"an integer >= {low}")


def segment(cloud: PointCloud, config: ScanlineConfig | None = None) -> Segmentation:
    """Segment an organized cloud into planes by scan-line grouping.

    The first call in a process loads (or, the first time ever, compiles and caches) the
    numba kernels, which takes longer than a segmentation; see
    :mod:`perception.planes.scanline_bench`.

    Args:
        cloud: Organized point cloud (``shape=(rows, cols)``, rows = scan lines).
        config: Thresholds; defaults to :class:`ScanlineConfig` (paper values).

    Returns:
        Planes (normals towards the sensor when ``cloud.origins`` is known, else up),
        labels, runtime [s] and method ``"scanline"``; ``extra`` holds per-stage times [s]
        (``time_core_s`` is everything before building the :class:`Plane` objects) and the
        number of line segments kept.

    Raises:
        PointCloudError: The cloud is not organized.
    """
    cfg = config if config is not None else ScanlineConfig()
    if not cloud.organized:
        raise PointCloudError(
            "scanline needs an organized cloud (range image); build one from the sweep "
            f"(e.g. by spherical projection) first; got {len(cloud)} unorganized points"
        )
    t0 = time.perf_counter()
    pts = np.ascontiguousarray(cloud.points)  # one compiled layout for the kernels
    cols = cloud.shape[1]
    # Centred coordinates: less cancellation in moment-based fits.
    idx, row, col, x, y, z, where = valid_centred(pts, cols)

    def empty():
        labels = np.full(len(cloud), -1, np.int32)
        return Segmentation([], labels, "scanline", time.perf_counter() - t0, {"num_lines": 0})

    if len(idx) < 3:
        return empty()
    st, en, m, sigma, m_line = extract_lines_and_means(
        x,
        y,
        z,
        row,
        cfg.gap_distance,
        cfg.run_length,
        cfg.split_factor,
        cfg.min_line_points,
        cfg.min_line_length,
        cfg.sigma_floor,
        cfg.max_split_rounds,
        cfg.line_mean_fits,
    )
    t1 = time.perf_counter()
    if len(st) == 0:
        return empty()
    mf = m_line if cfg.line_mean_fits else m  # moments of the plane fits (line_moments(m))
    label, num = regions(  # neighbours, seed_and_grow, merge, core_moments + reassign rounds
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
        cfg.row_gap_distance,
        cfg.seed_factor,
        cfg.sigma_floor,
        cfg.grow_factor,
        cfg.offset_factor,
        cfg.min_plane_points,
        cfg.min_plane_lines,
        cfg.max_grow_iterations,
        cfg.merge_factor,
        math.cos(math.radians(cfg.merge_angle_deg)),
        cfg.core_band,
        math.cos(math.radians(cfg.core_angle_deg)),
        cfg.core_min_lines,
        cfg.reassign_passes,
        cfg.reassign_by == "offset",
    )
    t2 = time.perf_counter()
    lab = refine_points(
        x,
        y,
        z,
        idx,
        col,
        cols,
        where,
        st,
        en,
        m,
        label,
        num,
        cfg.trim_factor,
        cfg.sigma_floor,
        cfg.gap_distance,
        cfg.border_passes,
        mf,
    )
    t3 = time.perf_counter()
    fitted = region_normals(mf, label, num) if cfg.line_mean_fits else None
    if cfg.fit_erosion > 0:
        fitted = eroded_normals(
            pts,
            idx,
            lab,
            num,
            cloud.shape,
            erosion=cfg.fit_erosion,
            min_points=cfg.min_plane_points // 2,
            min_extent=cfg.fit_erosion_min_extent,
        )
    planes, labels = build_planes(
        pts, idx, lab, num, cloud.origins, cfg.min_plane_points, fitted=fitted, eigen="jacobi"
    )
    t4 = time.perf_counter()
    extra = {
        "num_lines": len(st),
        "time_lines_s": t1 - t0,
        "time_regions_s": t2 - t1,
        "time_points_s": t3 - t2,
        "time_core_s": t3 - t0,
        "time_planes_s": t4 - t3,
    }
    return Segmentation(planes, labels, "scanline", t4 - t0, extra)


__all__ = ["ScanlineConfig", "segment"]
