"""Geometric types shared by every layer: treads, stair models and poses.

A :class:`StairModel` is what perception produces and what planning consumes; the
ground truth of a generated staircase is the same type, so planner and metrics cannot
tell perceived and true models apart.

Frames: the world frame has z up; the staircase is built so that the first riser lies
in the plane x = 0 and the robot starts on the floor at negative x, facing +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def polygon_signed_area(poly: np.ndarray) -> float:
    """Signed area of an xy polygon (K, >= 2) [m^2] (shoelace formula).

    Positive when the vertices run counter-clockwise seen from above (z up), negative when
    clockwise, 0 for a degenerate outline; only the first two columns are read.
    """
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_area(poly: np.ndarray) -> float:
    """Area of an xy polygon (K, >= 2) [m^2] (:func:`polygon_signed_area` without sign)."""
    return abs(polygon_signed_area(poly))


def counter_clockwise(poly: np.ndarray) -> np.ndarray:
    """``poly`` (K, >= 2) with its vertices counter-clockwise seen from above.

    Reversed when :func:`polygon_signed_area` is negative, else returned as given (a
    degenerate outline of zero area too), as :attr:`Tread.polygon` requires.
    """
    return poly[::-1] if polygon_signed_area(poly) < 0 else poly


def yaw_to_rotation(yaw: float) -> np.ndarray:
    """Rotation matrix about +z by ``yaw`` [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a 3x3 rotation and a 3-vector."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


@dataclass(frozen=True, kw_only=True)
class Tread:
    """One walkable horizontal surface of a staircase (a step's tread or the landing).

    The tread frame has its origin at ``center`` (on the top surface, on the walking
    line, half-way along the tread's depth), x along the direction of ascent (``yaw``),
    y to the left, z up.
    """

    index: int
    """Position in the flight, 0 = first tread above the floor."""
    center: np.ndarray
    """Centre of the top surface on the walking line, world frame [m], shape (3,)."""
    yaw: float
    """Direction of ascent at the centre, about world z [rad]."""
    rise: float
    """Height of this tread's top above the previous surface [m]."""
    depth: float
    """Going: tread depth along the walking line [m]."""
    width: float
    """Tread width across the walking line [m]."""
    polygon: np.ndarray
    """Top-surface outline in the world frame, counter-clockwise seen from above, (K, 3) [m]."""
    is_landing: bool = False
    """True for the top landing."""
    confidence: float = 1.0
    """Confidence in [0, 1]; 1 for ground truth, fusion raises it with repeated sightings."""
    width_seen: float | None = None
    """The width actually observed [m] when ``width`` is not a measurement but a prior (an
    end of the tread out of view, ``width`` taken from the fully seen treads of the flight:
    :func:`perception.stairs_treads.flight_width`); None when ``width`` was measured (or is
    the ground truth). The outline ``polygon`` always stays the observed one."""

    @property
    def observed_width(self) -> float:
        """The width the sensor saw [m]: :attr:`width_seen` when ``width`` is a prior, else
        :attr:`width` (for tests of partial views, which a prior width would hide)."""
        return self.width if self.width_seen is None else float(self.width_seen)

    @property
    def height(self) -> float:
        """Height of the top surface above the world floor [m]."""
        return float(self.center[2])

    @property
    def T_world_tread(self) -> np.ndarray:
        """Pose of the tread frame in the world frame (4x4)."""
        return make_transform(yaw_to_rotation(self.yaw), np.asarray(self.center, float))

    def contains_xy(self, p_world: np.ndarray, margin: float = 0.0) -> bool:
        """True when the xy point is inside the outline, at least ``margin`` [m] from its edges."""
        poly = np.asarray(self.polygon)[:, :2]
        p = np.asarray(p_world, float)[:2]
        edges = np.roll(poly, -1, axis=0) - poly
        rel = p - poly
        cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
        dist = cross / np.linalg.norm(edges, axis=1)
        return bool(np.all(dist >= margin))


@dataclass(frozen=True, kw_only=True)
class StairModel:
    """A staircase as a sequence of treads, bottom to top, ending at the landing (if seen)."""

    treads: tuple[Tread, ...]
    """Step treads ordered by height, excluding the landing."""
    landing: Tread | None = None
    """The top landing, when known."""
    source: str = "ground_truth"
    """Where the model came from: ``ground_truth`` or ``<sensor>/<method>``."""
    extra: dict = field(default_factory=dict)
    """Free-form metadata (e.g. timings), never needed by the planner."""

    @property
    def surfaces(self) -> tuple[Tread, ...]:
        """Treads followed by the landing (if any): everything a foot may be placed on."""
        return self.treads + ((self.landing,) if self.landing is not None else ())

    def to_dict(self) -> dict:
        """JSON-serializable form."""

        def tread_dict(t: Tread) -> dict:
            return {
                "index": t.index,
                "center": [float(v) for v in t.center],
                "yaw": float(t.yaw),
                "rise": float(t.rise),
                "depth": float(t.depth),
                "width": float(t.width),
                "polygon": np.asarray(t.polygon, float).tolist(),
                "is_landing": bool(t.is_landing),
                "confidence": float(t.confidence),
            } | ({} if t.width_seen is None else {"width_seen": float(t.width_seen)})

        return {
            "source": self.source,
            "treads": [tread_dict(t) for t in self.treads],
            "landing": tread_dict(self.landing) if self.landing is not None else None,
        }

    @staticmethod
    def from_dict(d: dict) -> StairModel:
        """Inverse of :meth:`to_dict`."""

        def tread(t: dict) -> Tread:
            return Tread(
                index=int(t["index"]),
                center=np.asarray(t["center"], float),
                yaw=float(t["yaw"]),
                rise=float(t["rise"]),
                depth=float(t["depth"]),
                width=float(t["width"]),
                polygon=np.asarray(t["polygon"], float),
                is_landing=bool(t.get("is_landing", False)),
                confidence=float(t.get("confidence", 1.0)),
                width_seen=None if t.get("width_seen") is None else float(t["width_seen"]),
            )

        return StairModel(
            treads=tuple(tread(t) for t in d["treads"]),
            landing=tread(d["landing"]) if d.get("landing") else None,
            source=d.get("source", "unknown"),
        )
