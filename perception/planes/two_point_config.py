"""Parameters of the improved two-point random sampling segmenter (``two_point``).

Oßwald, Gutmann, Hornung and Bennewitz, "From 3D point clouds to climbing stairs: A
comparison of plane segmentation approaches for humanoids", Humanoids 2011, Sec. V-B,
give |V| = 10000 difference vectors, the 2-7 cm neighbour band, clusters of at least 20
points, the eigenvalue test for thin segments and the merge thresholds of 3 cm and
11 deg. Every other value is ours; each field says which.
"""

from __future__ import annotations

from dataclasses import dataclass

from models.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class TwoPointConfig:
    """Parameters of the improved two-point random sampling segmenter."""

    num_vectors: int = 10000
    """|V|, number of sampled difference vectors (paper: 10000)."""
    neighbour_min: float = 0.02
    """Smallest distance of the second point from the first [m] (paper: 0.02)."""
    neighbour_max: float = 0.07
    """Largest distance of the second point from the first [m] (paper: 0.07)."""
    neighbour_k: int = 16
    """Nearest voxel centroids searched for the second point (ours)."""
    direction_voxel: float = 0.03
    """Voxel size of the grid whose centroids are the second points of V [m] (ours);
    0 = the points themselves."""
    direction_max_points: int = 30000
    """Direction finding draws its first points from at most this many random points
    (ours)."""
    segment_max_points: int = 15000
    """Directions, slices, clusters and merging use a random subset of at most this many
    points; the reassignment labels all (ours, for speed)."""
    refine_max_points: int = 12000
    """The refinement passes of a direction slice an evenly strided subset of at most
    this many points (ours); the final pass slices all of them."""
    angle_tolerance_deg: float = 8.0
    """A vector v supports direction n when ``|n . v| < sin(tolerance)`` [deg] (ours)."""
    ransac_iterations: int = 200
    """Candidate normals per RANSAC round on V (ours)."""
    min_direction_support: float = 0.01
    """Smallest fraction of V supporting a main direction; fewer ends the search (ours)."""
    max_directions: int = 12
    """Most RANSAC rounds for main directions (ours): a floor, the treads and up to ten
    riser orientations."""
    min_direction_angle_deg: float = 5.0
    """A direction closer than this to an earlier one is not used (ours); small, since
    winder risers turn by 10-20 deg per step."""
    slice_thickness: float = 0.04
    """Thickness of a slice along a main direction [m] (ours)."""
    histogram_bin: float = 0.005
    """Bin width of the ``n . p`` histogram whose peaks centre the slices, and of the
    per-segment height histogram whose mode starts the robust fit [m] (ours)."""
    cluster_distance: float = 0.06
    """Euclidean clustering distance within a slice, grid cell size [m] (ours); also the
    voxel size of the adjacency used by merging and point reassignment."""
    min_cluster_size: int = 20
    """Fewest points of a plane segment (paper: 20)."""
    max_eigenvalue_ratio: float = 100.0
    """Reject segments with in-plane eigenvalues ``lambda3 > ratio * lambda2``, i.e.
    strips narrower than a tenth of their length (ours; the paper gives no value)."""
    refine_angle_deg: float = 0.1
    """Re-slice along a direction refined from its segments' normals when it moved by
    more than this [deg] (ours)."""
    refine_iterations: int = 3
    """Most re-slicings per direction (ours); 0 disables the refinement."""
    max_normal_deviation_deg: float = 15.0
    """Reject segments whose fitted normal is farther than this from the slicing
    direction [deg] (ours): a planar strip cut from a plane at an angle to the slices
    keeps that plane's normal."""
    max_rms_fraction: float = 0.25
    """Reject segments whose rms distance from their plane exceeds this fraction of the
    slice thickness (ours): points filling a slice evenly (rms = 0.29 thickness) are a
    cross-section of a surface at an angle, not a plane. Keep the thickness above about
    4x the sensor's noise so that real planes (rms ~ noise) pass."""
    trim_sigmas: float = 3.0
    """Robust fits and the final reassignment keep points within this many robust sigmas
    of a plane (ours)."""
    trim_floor: float = 0.001
    """Smallest trimming distance [m] (ours)."""
    reassign: bool = True
    """Finally give every point to the nearest plane (within ``trim_sigmas`` robust
    sigmas, clipped to half a slice .. a slice) among the planes occupying its
    neighbourhood (ours); False keeps the sliced segments (of the subset only)."""
    remerge: bool = True
    """After the reassignment, merge its planes again by the paper's thresholds
    (``merge_angle_deg``, ``merge_offset``; adjacency in the reassignment's
    ``reassign_cell`` voxels, also when ``merge_cell`` is 0; ours:
    :func:`~perception.planes.two_point_refine.remerge`); only with ``reassign``."""
    reassign_cell: float = 0.06
    """Voxel size of the reassignment's neighbourhood [m] (ours): a plane is a candidate
    for a point when one of its points is in the point's voxel or a 26-neighbour."""
    min_support: int = 8
    """Blocks (:mod:`~perception.planes.two_point_local`) with fewer points never veto
    (ours): their orientation is not known well enough."""
    min_neighbours: int = 3
    """The reassignment drops points with fewer than this many points of their plane
    (themselves included) in their voxel and its 26 neighbours (ours): isolated returns
    (mixed pixels at the step sides) would stretch the outline."""
    local_cell: float = 0.04
    """Voxel size of the local orientation (:mod:`~perception.planes.two_point_local`)
    [m] (ours): a point's surface is fitted to its voxel and the 26 neighbours."""
    local_planarity: float = 0.25
    """A block is planar when its smallest covariance eigenvalue is at most this times the
    middle one (ours); only planar blocks veto."""
    local_normal_deg: float = 45.0
    """A point in a planar block may not join a plane whose normal is farther than this
    from the block's [deg] (ours)."""
    merge_cell: float = 0.08
    """Voxel size of the merge's adjacency [m] (ours): only segments in neighbouring voxels
    merge; 0 = any two segments within the thresholds merge, adjacent or not."""
    merge_offset: float = 0.03
    """Merge segments whose offsets differ by at most this [m] (paper: 0.03)."""
    merge_angle_deg: float = 11.0
    """Merge segments whose normals differ by at most this [deg] (paper: 11)."""
    border_band: float = 0.02
    """The reported plane of a segment is refit without its inliers within this distance
    of a nearby plane at more than ``merge_angle_deg`` to it [m] (ours, post-processing:
    :mod:`~perception.planes.two_point_border`); half a slice, the strip of a neighbouring
    plane a slice takes in; 0 = fit all inliers."""
    border_min_core: float = 0.5
    """A plane keeps the fit over all its inliers when its core (inliers off the border)
    holds less than this fraction of them (ours)."""
    strip_fraction: float | None = 0.55
    """A plane with at least this fraction of its points within ``border_band`` (capped
    at ``trim_sigmas`` times the strip's own rms) of one larger nearby plane at more than
    ``merge_angle_deg`` to it is a strip of that plane: its points in the band and inside
    the box of the host's points along the host's in-plane axes go back to it, the rest to
    no plane (ours, :mod:`~perception.planes.two_point_strips`); None keeps every plane."""
    strip_host_ratio: float = 4.0
    """The larger plane of a strip holds at least this many times its points (ours; > 1,
    so that two planes cannot be each other's larger plane and both be dropped)."""
    seed: int = 0
    """Seed of the generator used when ``segment`` gets no ``rng``."""

    def __post_init__(self):
        def each(names: str, test, allowed: str) -> list:
            return [(n, test(getattr(self, n)), allowed) for n in names.split()]

        counts = (
            "num_vectors neighbour_k direction_max_points refine_max_points min_support "
            "segment_max_points "
            "min_neighbours ransac_iterations max_directions"
        )
        checks = [("refine_iterations", self.refine_iterations >= 0, ">= 0")]
        lengths = (
            "neighbour_max slice_thickness histogram_bin cluster_distance trim_floor reassign_cell "
            "local_cell"
        )
        angles = (
            "angle_tolerance_deg merge_angle_deg max_normal_deviation_deg refine_angle_deg "
            "local_normal_deg"
        )
        checks += [
            *each(counts, lambda v: v >= 1, ">= 1"),
            *each(lengths + " merge_offset trim_sigmas", lambda v: v > 0, "> 0"),
            *each(angles, lambda v: 0 < v < 90, "in (0, 90) deg"),
            ("min_cluster_size", self.min_cluster_size >= 3, ">= 3"),
            ("neighbour_min", 0 <= self.neighbour_min < self.neighbour_max, "in [0, max)"),
            ("direction_voxel", self.direction_voxel >= 0, ">= 0"),
            ("merge_cell", self.merge_cell >= 0, ">= 0"),
            ("border_band", self.border_band >= 0, ">= 0"),
            ("border_min_core", 0 <= self.border_min_core <= 1, "in [0, 1]"),
            ("min_direction_support", 0 < self.min_direction_support <= 1, "in (0, 1]"),
            ("histogram_bin", self.histogram_bin <= self.slice_thickness, "<= thickness"),
            ("min_direction_angle_deg", 0 <= self.min_direction_angle_deg < 90, "in [0, 90)"),
            ("max_eigenvalue_ratio", self.max_eigenvalue_ratio > 1, "> 1"),
            (
                "strip_fraction",
                self.strip_fraction is None
                or (
                    isinstance(self.strip_fraction, int | float)
                    and not isinstance(self.strip_fraction, bool)
                    and 0 < self.strip_fraction <= 1
                ),
                "None or in (0, 1]",
            ),
            ("strip_host_ratio", self.strip_host_ratio > 1, "> 1"),
            ("max_rms_fraction", self.max_rms_fraction > 0, "> 0"),
            ("local_planarity", 0 < self.local_planarity <= 1, "in (0, 1]"),
            ("reassign", isinstance(self.reassign, bool), "True or False"),
            ("remerge", isinstance(self.remerge, bool), "True or False"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ConfigError(f"two_point.{name}", getattr(self, name), allowed)
