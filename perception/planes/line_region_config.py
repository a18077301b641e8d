"""Thresholds of line-segment region growing: :class:`LineRegionConfig`.

A frozen config validated in ``__post_init__``; the ``*_k`` thresholds are multiples of
the estimated range noise. The method, the step each threshold belongs to and its default are
described in :mod:`perception.planes.line_region_growing` (Zhang & Xiao 2011 after Jiang &
Bunke 1994; the values are ours, the papers' full text was not available); the along-ray
geometry it uses is in :mod:`perception.planes.line_region_geometry`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from models.errors import ConfigError
from models.validate import check_integer, check_range


@dataclass(frozen=True, kw_only=True)
class LineRegionConfig:
    """Thresholds of line-segment region growing (multiples of the estimated noise)."""

    median_size: int = 3
    """Median filter window [px], odd; 1 disables the filter (paper: small median filter)."""
    sigma_min: float = 0.002
    """Floor of the noise estimate [m] (keeps thresholds finite on noise-free data)."""
    jump_rel: float = 0.05
    """A row is cut where consecutive depths differ by more than this fraction of depth."""
    split_k: float = 4.0
    """Split a row segment while a point is farther than split_k * sigma from its chord."""
    min_segment_points: int = 3
    """Shorter segments are dropped (noise fragments)."""
    seed_min_points: int = 8
    """Minimum points of each of the three segments of a seed."""
    seed_k: float = 2.0
    """Seed coplanarity: plane rms <= seed_k * sigma."""
    grow_k: float = 2.5
    """Growth error test: rms distance of a segment to the region plane <= grow_k * sigma."""
    bias_k: float = 4.0
    """Growth: the segment's mean residual must be <= (bias_k / sqrt(n) + bias_floor_k) *
    sigma for its n points (a riser row next to a tread is offset as a whole)."""
    bias_floor_k: float = 0.5
    """See ``bias_k``; the floor absorbs spatially correlated errors (stereo: raise it)."""
    region_k: float = 2.0
    """Growth: the region's plane rms including the new segment stays <= region_k * sigma."""
    max_k: float = 6.0
    """Seed and growth: largest point-to-plane distance <= max_k * sigma."""
    trim_k: float = 3.0
    """Edge trimming: drop region pixels farther than trim_k * sigma from the plane."""
    trim_iterations: int = 3
    """Rounds of fit-and-trim (a crease row pulled in by growth tilts the first fit)."""
    min_region_points: int = 50
    """Regions with fewer points after trimming are discarded."""

    def __post_init__(self):
        check_integer("line_region.median_size", self.median_size, 1)
        if self.median_size % 2 == 0:
            raise ConfigError(
                "line_region.median_size", self.median_size, "must be an odd integer >= 1"
            )
        for name in (
            "sigma_min",
            "jump_rel",
            "split_k",
            "seed_k",
            "grow_k",
            "bias_k",
            "bias_floor_k",
            "region_k",
            "max_k",
            "trim_k",
        ):
            check_range(f"line_region.{name}", getattr(self, name), 0.0, math.inf, lo_open=True)
        check_integer("line_region.trim_iterations", self.trim_iterations, 1)
        for name in ("min_segment_points", "seed_min_points", "min_region_points"):
            check_integer(f"line_region.{name}", getattr(self, name), 2)


__all__ = ["LineRegionConfig"]
