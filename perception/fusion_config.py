"""Tolerances of the stair-model fusion (:mod:`perception.fusion`).

Oßwald, Gutmann, Hornung and Bennewitz, "From 3D Point Clouds to Climbing Stairs",
Humanoids 2011, Sec. VI-B fuse steps by "the same height" and give no number; we use a
third of the rise. Every other tolerance here is ours (the paper has no such rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from models.errors import ConfigError
from models.validate import check_integer, check_range


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """Tolerances of :func:`fuse` (ours; the paper names only "the same height")."""

    level_fraction: float = 1.0 / 3.0
    """Two steps are at the same level when their heights differ by less than this times
    the new step's rise."""
    min_level_tolerance: float = 0.02
    """...but at least this [m] (guards a badly estimated rise)."""
    position_tolerance: float = 0.10
    """A re-sighting is consistent when the centres are this close in xy [m]..."""
    yaw_tolerance_deg: float = 10.0
    """...the yaws this close [deg]..."""
    size_tolerance: float = 0.06
    """...and depth and width this close [m] (treads only, not the landing);"""
    min_containment: float = 0.8
    """...or (a partial view of the same surface) at least this fraction of the smaller
    outline's area lies inside the other outline."""
    partial_area_fraction: float = 0.8
    """A consistent re-sighting whose outline lies inside the earlier one and covers less
    than this fraction of its area is a partial view: it confirms the step (confidence)
    but keeps the earlier, more complete geometry."""
    inconsistent_factor: float = 0.5
    """An inconsistent re-sighting gets the new confidence times this."""
    misfit_factor: float = 1.0
    """A tread the newest scan saw whose centre fits none of its neighbours one rise away
    (:func:`perception.tread_pairs.centre_fits`, ``neighbour_tolerance``) gets its
    confidence times this (ours). 1 (default) disables: at 0.5 the lidar mission of
    seed 3 (``tests/test_mission.py``) stopped on tread 3 (tread 4's confidence 0.45
    after 2 rescans), since every re-sighting is doubted again; the mission's trust check
    (:func:`sim.trust.distrust`) already refuses a tread that fits none of its
    neighbours, by position."""
    depth_regularity: float = 0.15
    """Regular going (ours): once the fused model has ``min_regular_treads`` treads, a
    sighting whose depth is off their median depth by more than this fraction of it is
    implausible; between an implausible and a plausible sighting of one step the
    plausible one is kept. 0 disables."""
    min_regular_treads: int = 3
    """Treads needed for the median depth of ``depth_regularity``."""
    complete_narrow: bool = True
    """Rebuild a tread narrower (or wider) than both neighbours by more than
    ``size_tolerance``, or whose depth is irregular (``depth_regularity``), from their
    shared edges (ours; see :func:`perception.fusion_edges.complete_narrow`)."""
    neighbour_tolerance: float = 0.08
    """Position consistency (ours): once the fused model has ``min_regular_treads``
    treads, a sighting whose centre is farther than this [m] (along the ascent; across
    it, this plus half the width difference: :func:`perception.tread_pairs.centre_fits`)
    from where the fused neighbours one rise below and above put it (their centres plus
    or minus the median centre-to-centre going) is implausible, like an irregular depth:
    between an implausible and a plausible sighting of one step the plausible one is kept
    (so one outlier-corrupted scan cannot replace a good tread). 0 disables."""
    edge_tolerance: float = 0.05
    """Shared edges (ours): when a tread's back edge and the next tread's front edge, the
    same riser, have midpoints farther apart than this [m] (xy), the tread with the shorter
    version of that edge takes the other's (see :func:`perception.fusion_edges.mend_edges`), when
    the result's depth is regular. 0 disables."""
    mend_width_margin: float = 0.02
    """...and only when the two versions of the shared edge differ in length by more than
    this [m] (a clear culprit: the shorter, cut one)."""
    rebuild_depth_slack: float = 0.005
    """A tread rebuilt from its neighbours' edges (:func:`perception.fusion_edges.mend_edges`,
    :func:`perception.fusion_edges.complete_narrow`) may not end further from the median
    depth than its own depth, or than this [m] when its own is closer (ours, issue #5). On
    a winder two versions of an edge can have their midpoints at different radii, and a
    rebuild then moves the depth measured between midpoints: a lidar mission (seed 0, 2 %
    outliers) fell after a mend took tread 6 from 0.275 to 0.254 m (truth 0.280). The slack
    lets a tread whose depth is the median itself still be mended."""

    def __post_init__(self):
        check_range(
            "fusion.level_fraction", self.level_fraction, 0.0, 0.5, lo_open=True, hi_open=True
        )
        for name in ("min_level_tolerance", "position_tolerance", "size_tolerance"):
            check_range(
                f"fusion.{name}", getattr(self, name), 0.0, math.inf, lo_open=True, unit="m"
            )
        check_range(
            "fusion.yaw_tolerance_deg",
            self.yaw_tolerance_deg,
            0.0,
            180.0,
            lo_open=True,
            hi_open=True,
        )
        for name in ("partial_area_fraction", "min_containment"):
            check_range(f"fusion.{name}", getattr(self, name), 0.0, 1.0, lo_open=True)
        check_range("fusion.depth_regularity", self.depth_regularity, 0.0, 1.0, hi_open=True)
        check_integer("fusion.min_regular_treads", self.min_regular_treads, 1)
        for name in (
            "mend_width_margin",
            "edge_tolerance",
            "neighbour_tolerance",
            "rebuild_depth_slack",
        ):
            check_range(f"fusion.{name}", getattr(self, name), 0.0, math.inf, unit="m")
        for name in ("misfit_factor", "inconsistent_factor"):
            check_range(f"fusion.{name}", getattr(self, name), 0.0, 1.0)
        if not isinstance(self.complete_narrow, bool):
            raise ConfigError("fusion.complete_narrow", self.complete_narrow, "true or false")


__all__ = ["FusionConfig"]
