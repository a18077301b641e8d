"""Thresholds of the planes-to-stairs reconstruction (:mod:`perception.stairs`).

Oßwald et al. 2011 (Humanoids, Sec. VI-B) give no numeric thresholds for the stair
reconstruction; every default here is ours and documented under its field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from models.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class StairConfig:
    """Thresholds of the reconstruction (the paper gives none; ours, in brackets the unit)."""

    horizontal_max_tilt_deg: float = 12.0
    """A tread plane's normal is within this angle of +z [deg]."""
    vertical_max_tilt_deg: float = 15.0
    """A riser plane's normal is within this angle of the horizontal [deg]."""
    level_tolerance: float = 0.03
    """Horizontal planes whose heights differ by less than this are one level [m]."""
    merge_gap: float = 0.10
    """Same-level planes whose outlines are closer than this in xy are one tread [m]."""
    min_rise: float = 0.05
    """Smallest height step between consecutive treads [m]."""
    max_rise: float = 0.30
    """Largest height step between consecutive treads [m]."""
    rise_regularity: float = 0.5
    """Every rise must be within ``(1 +- rise_regularity) * median rise``."""
    max_tread_gap: float = 0.25
    """Largest xy gap between the outlines of consecutive treads [m]."""
    max_tread_overlap: float = 0.08
    """Largest xy overlap (penetration depth) of consecutive treads' outlines [m]: a tread
    stacked over another is clutter or a segmentation artefact, not the next step."""
    max_plane_rms: float = 0.03
    """Planes fitting their points worse than this (rms distance) are not used [m]."""
    min_tread_width: float = 0.20
    """A tread's outline must be at least this long in its longest direction [m]."""
    min_tread_depth: float = 0.08
    """A tread's outline must be at least this wide in its narrowest direction [m]
    (rejects handrail tops and slivers)."""
    max_riser_height: float = 0.40
    """Vertical planes taller than this are walls, not risers [m]."""
    min_riser_width: float = 0.10
    """Vertical planes narrower than this are posts, not risers [m]."""
    riser_top_tolerance: float = 0.05
    """A riser's top must be this close to its tread's height [m]."""
    riser_max_distance: float = 0.10
    """A riser's line must pass this close to its tread's outline [m]."""
    riser_crease_deg: float | None = 3.0
    """Of the risers passing the tests, those whose normal is more than this further from
    the tread pair's crease normal than the best one's are dropped, the widest of the rest
    wins [deg] (ours, :mod:`perception.stairs_risers`: stereo two-point seed-0 bench
    frames, a piece 8 deg off beat one 3 deg off by width). None: the widest wins."""
    edge_band: float = 0.05
    """Outline vertices this close to an edge line bound the edge [m]."""
    edge_search_deg: float = 50.0
    """Hull edges whose outward normal is within this of the expected one may be an edge [deg]."""
    max_turn_deg: float = 35.0
    """A back edge taken from the outline may turn at most this much from the front edge,
    and consecutive steps' yaws differ at most this much [deg] (winders turn by their turn
    per step, 18 deg in the default spiral)."""
    min_back_fraction: float = 0.5
    """A back side taken from the outline must be at least this fraction of the front
    edge's length; else (a partial view) the back edge continues the previous tread's
    turn."""
    winder_min_turn_deg: float = 4.0
    """A tread whose front and back edges turn by at least this is a winder: runs of
    winders share one axis and one walking line (:mod:`perception.stairs_winders`) [deg]."""
    winder_turn_tolerance_deg: float = 5.0
    """A winder whose turn differs from its run's median turn by more than this keeps its
    own walking line [deg]."""
    winder_ragged_back: bool = False
    """A winder whose back edge comes from its outline and turns unlike its run (by more
    than ``winder_turn_tolerance_deg``: a ragged far boundary of the view) takes as back
    edge its front edge turned by the run's median turn about the run's axis, the model of
    a spiral's winders (ours; :mod:`perception.stairs_winders`). False: it keeps its own
    walking line and back side. Off by default: with the refined scan-line planes it made
    the seed-4 mission stop on tread 6 (tread 7 measured 0.950 m wide three scans in a
    row; ``stairclimb climb --no-video --seed 4``, top in 5 scans with it off). Acts only
    with the ``extents`` walking line (the lidar's), and moves the back edge line, depth and
    yaw but not the outline's back corners (they stay on the ragged side)."""
    winder_axis_tolerance: float = 0.10
    """A winder's edge lines must pass this close to its run's axis to take the run's
    walking line [m]."""
    shared_edge_max_gap: float = 0.06
    """A tread's back side and the next tread's front side, both taken from their
    outlines, closer than this are one edge: both take the line midway [m] (each outline
    is pushed out by the range noise, one forwards, the other backwards)."""
    shared_edge_sides: Literal["both", "front"] = "front"
    """Which of two facing outline sides take the line midway: ``both``, or only the upper
    tread's ``front`` (the lower tread keeps its back side). Lidar single scans, seed 0
    bench frames: depth 1.02 / 0.79 cm (scan-line / two-point) with ``both``, 1.16 / 0.89 cm
    with ``front``; with ``both`` the lidar mission of seed 4 fell (pelvis tilt 40.1 deg,
    on a model closer to the truth), so ``front`` is the default."""
    partial_depth_fraction: float = 0.75
    """A tread with its front from the outline and its back from a riser, shallower than
    this fraction of the median depth of the treads with both risers, has its front out
    of view: the front edge is put at that median depth (:mod:`perception.stairs_treads`)."""
    partial_min_depth: float = 0.15
    """...with no tread bounded by two risers in view, such a tread shallower than this is
    dropped (its front is out of view, its depth unknown) [m]."""
    vertical_risers: bool = False
    """Model prior (ours; risers of real stairs are vertical, treads horizontal, as in the
    stair model of the paper, which intersects treads with risers at right angles): a
    riser is taken as the plane perpendicular to its tread through its points' centroid
    (its fitted normal without the part along the tread's normal), so the tread below and
    the tread above it get nearly the same edge line. False: the fitted riser plane meets
    each tread plane (lidar risers come out tilted by range noise, a few degrees, which
    puts the two treads' edges apart: 0.8 cm over a 12 cm rise on a bench riser). Bench
    frames of seed 0, single scans, depth (lidar scan-line / two-point, stereo scan-line /
    two-point): 0.94 / 1.13 / 1.39 / 1.33 cm off, 0.61 / 1.02 / 1.01 / 1.35 cm on. Off by
    default: on, the stereo mission of seed 0 took other stances and stopped on tread 7
    (tread 8 measured 0.957 m wide from one view, the trust check's limit 0.95 m; the
    width was the same with this prior off on that scan's planes)."""
    top_back_riser: bool = False
    """The chain's top tread takes as its back line the riser one median rise above it (the
    next step's riser, its tread unseen: :func:`perception.stairs_risers.top_back_riser`)
    rather than its outline's far side. Two-point on the bench frames, seeds 0-9 (helper
    script ev2 on the pickled frames, as ``bench perception --repeats 1``), depth row with /
    without it: lidar 0.70 / 0.88 cm, stereo 0.78 / 0.73 cm (9fc1deb). Off by default,
    because of the closed-loop campaign (``docs/robustness.md``, 14 missions):
    first the lidar mission with 2 % outliers (seed 0) fell after fusion's edge mend
    rebuilt a tread 0.254 m deep (guarded since 7c6fba8 / 9f7f527,
    ``FusionConfig.rebuild_depth_slack``); then seed 0 ended with a tread 0.316 m deep (the
    riser's ends widened the top tread, fixed in 9fc1deb); with both fixes all 12
    fault-free missions reach the top, but the 0.5 deg pose-error mission falls on tread 3
    (off: it stops there) and the 0.6 deg one stops on tread 0 (off: tread 1)."""
    partial_back_from_outline: bool = True
    """The partly seen tread's rule of ``partial_depth_fraction`` also applies when its back
    edge comes from its outline but lies within ``shared_edge_max_gap`` of the next tread's
    front edge and within ``edge_merge_deg`` of parallel to it (the step above bounds it; its
    riser unseen; the landing does not count): stereo two-point bench frames,
    the lowest tread in view had its front cut by the view, depth 21 cm short (ours)."""
    flight_width_prior: bool = True
    """Model prior (ours; a flight has one width, as every real straight or spiral flight):
    a tread narrower than the flight's width by more than ``flight_width_tolerance`` has an
    end out of view (cut by the field of view, hidden by the newel or the treads above) and
    takes the flight's width, the median width of its treads; the width it
    showed is kept in :attr:`models.geometry.Tread.width_seen` and its outline stays the
    observed one (:func:`perception.stairs_treads.flight_width`)."""
    flight_width_tolerance: float = 0.03
    """A tread narrower than the flight's width by more than this has an end out of view
    [m] (ours: 3 x the 1 cm width error of the treads whose ends were in view, lidar
    scan-line bench frames)."""
    flight_width_min_treads: int = 2
    """Treads (not completed from a partial view) needed to set the flight's width
    (fewer: no prior) [-] (ours)."""
    edge_merge_deg: float = 8.0
    """Hull edges within this angle of each other form one straight side [deg]."""
    floor_height: float | None = 0.0
    """Known floor height in the world [m]: the lowest level within ``level_tolerance`` of it
    is the floor. None: the lowest level is the floor if it spans ``floor_min_extent``."""
    floor_min_extent: float = 1.5
    """Extent that makes the lowest level the floor when ``floor_height`` is None [m]."""
    landing_depth_factor: float = 1.5
    """The top tread is the landing when deeper than this times the median tread depth."""
    landing_min_depth: float = 0.6
    """...or, when it is the only tread, when at least this deep [m]."""
    confidence_no_riser: float = 0.5
    """Confidence of a tread whose edges both come from its outline."""
    confidence_per_riser: float = 0.2
    """Added per edge (front, back) that comes from a riser intersection."""
    walking_line: Literal["auto", "midpoints", "extents"] = "auto"
    """Where depth and centre are taken: ``midpoints``, between the front and back edges'
    own midpoints; ``extents``, on the line through the middle of the union of both edges'
    extents across the ascent (an edge cut short by the view does not move it; lidar
    single scans: depth error 1.85 -> 1.56 cm, see :mod:`perception.stairs`). ``auto``:
    per sensor, resolved by :meth:`perception.pipeline.PerceptionConfig.stairs_for`
    (lidar ``extents``, stereo ``midpoints``: the setting each sensor's mission was
    measured to climb with, docs/robustness.md); :func:`perception.stairs.reconstruct`
    called directly treats ``auto`` as ``midpoints``."""

    def __post_init__(self):
        angles = (
            "horizontal_max_tilt_deg",
            "vertical_max_tilt_deg",
            "edge_search_deg",
            "max_turn_deg",
            "winder_min_turn_deg",
            "winder_turn_tolerance_deg",
        )
        if self.shared_edge_sides not in ("both", "front"):
            raise ConfigError("stairs.shared_edge_sides", self.shared_edge_sides, "both or front")
        if self.walking_line not in ("auto", "midpoints", "extents"):
            raise ConfigError(
                "stairs.walking_line", self.walking_line, "auto, midpoints or extents"
            )
        for name in angles + ("edge_merge_deg",):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v < 90.0):
                raise ConfigError(f"stairs.{name}", v, "an angle in (0, 90) deg")
        positive = (
            "level_tolerance",
            "merge_gap",
            "min_rise",
            "max_rise",
            "max_tread_gap",
            "max_tread_overlap",
            "max_plane_rms",
            "min_tread_width",
            "min_tread_depth",
            "max_riser_height",
            "min_riser_width",
            "riser_top_tolerance",
            "riser_max_distance",
            "edge_band",
            "floor_min_extent",
            "landing_min_depth",
            "winder_axis_tolerance",
            "shared_edge_max_gap",
            "partial_min_depth",
            "flight_width_tolerance",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"stairs.{name}", v, "a finite number > 0")
        if self.max_rise <= self.min_rise:
            raise ConfigError("stairs.max_rise", self.max_rise, f"> min_rise={self.min_rise}")
        if not 0.0 <= self.partial_depth_fraction < 1.0:
            raise ConfigError(
                "stairs.partial_depth_fraction", self.partial_depth_fraction, "in [0, 1)"
            )
        for name in (
            "flight_width_prior",
            "partial_back_from_outline",
            "top_back_riser",
            "vertical_risers",
            "winder_ragged_back",
        ):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"stairs.{name}", getattr(self, name), "True or False")
        v = self.riser_crease_deg
        if v is not None and (
            isinstance(v, bool) or not (isinstance(v, (int, float)) and 0.0 < v < 90.0)
        ):
            raise ConfigError("stairs.riser_crease_deg", v, "an angle in (0, 90) deg or None")
        n = self.flight_width_min_treads
        if isinstance(n, bool) or not (isinstance(n, int) and n >= 1):
            raise ConfigError(
                "stairs.flight_width_min_treads", self.flight_width_min_treads, "an integer >= 1"
            )
        if not 0.0 < self.min_back_fraction <= 1.0:
            raise ConfigError("stairs.min_back_fraction", self.min_back_fraction, "in (0, 1]")
        if not 0.0 < self.rise_regularity < 1.0:
            raise ConfigError("stairs.rise_regularity", self.rise_regularity, "in (0, 1)")
        if self.landing_depth_factor <= 1.0:
            raise ConfigError("stairs.landing_depth_factor", self.landing_depth_factor, "> 1")
        if self.floor_height is not None and not math.isfinite(self.floor_height):
            raise ConfigError("stairs.floor_height", self.floor_height, "finite or None")
        c0, dc = self.confidence_no_riser, self.confidence_per_riser
        if not (0.0 < c0 <= 1.0 and dc >= 0.0 and c0 + 2 * dc <= 1.0):
            raise ConfigError(
                "stairs.confidence_per_riser", dc, f"with confidence_no_riser={c0}: c0 + 2 dc <= 1"
            )


__all__ = ["StairConfig"]
