"""How the closed-loop mission proceeds: scans, retries, time budget, trust thresholds.

The settings of :class:`sim.mission.Mission` (``mission`` in the config tree): how many
treads one leg climbs between scans, how many scans and retries a run may take, the
simulated-time budget, the thresholds of the trust checks (:mod:`sim.trust`: ours, the
papers climb every reconstructed step, Oßwald et al. 2011, Sec. VII), whether lidar
clouds go through the outlier filter (:mod:`perception.outliers`), and the lead-foot
switch at a close riser (:mod:`sim.mission_policy`).
"""

from __future__ import annotations

from dataclasses import dataclass

from models.errors import ConfigError
from models.validate import check_integer, check_range


@dataclass(frozen=True, kw_only=True)
class MissionConfig:
    """How the loop proceeds."""

    treads_per_scan: int = 2
    """Treads climbed between two scans."""
    max_scans: int = 12
    """Most scans in one mission (retries included)."""
    max_retries: int = 2
    """Extra scans from the same stance when a scan gives no usable model."""
    time_limit_s: float = 300.0
    """Simulated-time budget of the whole mission [s]."""
    hold_top_s: float = 2.0
    """Time both soles must rest on the landing, upright, to count as the top [s]."""
    min_tread_confidence: float = 0.7
    """Trusted treads only (ours): the robot climbs no farther than the tread below the
    first one whose fused confidence is below this (one sighting with one riser gives
    0.7, two sightings without risers 0.75; see :mod:`perception.stairs` and
    :mod:`perception.fusion`). 0 trusts every tread."""
    width_tolerance: float = 0.05
    """...or whose width is off the median width of the other treads by more than this
    [m] (a partial or merged outline)..."""
    depth_tolerance: float = 0.15
    """...or whose depth is off the other treads' median depth by more than this fraction
    of it..."""
    rise_tolerance: float = 0.15
    """...or (position consistency, ours) whose rise above the surface below is off the
    model's median rise by more than this fraction of it (a missed or a false step, a
    height error: 1.8 cm at the default 0.12 m rise)..."""
    position_tolerance: float = 0.08
    """...or whose centre, seen from a neighbouring tread one rise away, is farther than
    this [m] from where the median going puts it along the mean ascent of the pair (across
    it: this plus half the pair's width difference, :func:`perception.tread_pairs.centre_fits`)
    (a displaced or merged outline; fault-free fused models stay within 3 cm,
    the displaced treads of docs/robustness.md were 10-29 cm off)..."""
    max_overlap: float = 0.35
    """...or whose outline overlaps a neighbour's by more than this fraction of the
    smaller area (fault-free consecutive outlines overlap by at most ~0.18)."""
    untrusted_rescans: int = 2
    """Rescans from one stance for an untrusted tread one or two above the feet before
    the mission stops with the reason."""
    outlier_filter: bool = True
    """Remove isolated lidar returns before perception
    (:func:`perception.outliers.remove_outliers`, with the thresholds of the config's
    ``outliers`` section, :class:`perception.outliers.OutlierConfig`). With the lidar's
    ``extents`` walking line (:meth:`perception.pipeline.PerceptionConfig.stairs_for`) it
    lets 1-5 % outliers climb, and fault-free seeds 0-4 reach the top; on the
    ``midpoints`` walking line it made seeds 1 and 3 stop / fall (docs/robustness.md,
    "Sensor faults")."""
    toe_clearance: float = 0.015
    """Lead foot (ours): when the measured toe of the foot that leads the step-to gait
    (``footsteps.lead``) is closer than this [m] to the back edge of the perceived tread
    it stands on (the riser ahead), and the other toe is farther, the next leg leads with
    the other foot. Measured: legs that started with the inner toe 0.7-1.2 cm (perceived;
    0.1-0.8 cm true) from the riser fell; leading with the other foot the same leg climbed.
    0 disables."""

    def __post_init__(self):
        for name, lo, hi in (
            ("treads_per_scan", 1, 30),
            ("max_scans", 1, 100),
            ("max_retries", 0, 10),
            ("untrusted_rescans", 0, 10),
        ):
            check_integer(f"mission.{name}", getattr(self, name), lo, hi)
        check_range("mission.time_limit_s", self.time_limit_s, 1, 3600, unit="s")
        check_range("mission.hold_top_s", self.hold_top_s, 0, 30, unit="s")
        for name, hi in (
            ("min_tread_confidence", 1.0),
            ("width_tolerance", 1.0),
            ("depth_tolerance", 1.0),
            ("rise_tolerance", 1.0),
            ("position_tolerance", 1.0),
            ("max_overlap", 1.0),
            ("toe_clearance", 0.1),
        ):
            check_range(f"mission.{name}", getattr(self, name), 0.0, hi)
        if not isinstance(self.outlier_filter, bool):
            raise ConfigError("mission.outlier_filter", self.outlier_filter, "true or false")


__all__ = ["MissionConfig"]
