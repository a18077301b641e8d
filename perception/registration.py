"""Support-plane registration: level a scan and put its horizontal planes at known heights.

Our addition, not in Oßwald, Gutmann, Hornung and Bennewitz, "From 3D Point Clouds to
Climbing Stairs", Humanoids 2011: their Nao estimated its head pose from odometry and
kinematics, and they report step position errors of up to 5 cm from that estimate (Sec.
VII). Our simulated lidar carries the same kind of error, a per-sweep head-pose bias
(:mod:`sim.lidar`: 0.3 deg per axis, 1 cm per axis), which tilts and shifts every plane of
the scan together (about 1.3 cm of height error at 2-3 m).

The robot knows more than the head pose, though: from its own kinematics it knows its
sole poses, and the soles rest flat on a horizontal surface. So horizontal surfaces are
level, and the surface under the feet lies at the soles' height. Before reconstruction we
estimate a small correction of the whole scan, a rotation about the sensor (roll and
pitch) and a vertical shift:

1. tilt: the (point-count weighted, robust) mean gradient of the horizontal planes (normals
   within ``max_tilt_deg`` of +z, at least ``min_points`` inliers) is removed, i.e. the
   scan is rotated so that those planes become level (roll/pitch of at most
   ``max_correction_deg``);
2. height: every levelled plane is matched to the nearest reference height within
   ``match_tolerance``: the soles' height, the floor height (the level the mission started
   on), and the heights of surfaces fused from earlier scans; the shift is the weighted
   median of the differences (at most ``max_shift``). Earlier scans are themselves
   registered, so the chain starts at the floor the robot stood on.

The correction is applied to the planes (normals, offsets, centroids, outlines) and can be
applied to the cloud; points, not the segmentation, move, so segment labels stay valid.
Yaw and horizontal translation are not corrected (level surfaces do not constrain them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from models.validate import check_integer, check_range
from perception.cloud import PointCloud
from perception.planes.base import Plane


@dataclass(frozen=True, kw_only=True)
class RegistrationConfig:
    """Thresholds of the support-plane registration (ours; the paper has none)."""

    max_tilt_deg: float = 6.0
    """Planes whose normal is within this of +z take part [deg]."""
    min_points: int = 200
    """...and that have at least this many inliers."""
    max_correction_deg: float = 2.0
    """Largest roll or pitch correction accepted [deg] (the bias is 0.3 deg per axis)."""
    match_tolerance: float = 0.04
    """A levelled plane matches a reference height this close [m]."""
    max_shift: float = 0.05
    """Largest vertical shift accepted [m] (the bias is 1 cm plus 0.3 deg at a few m)."""

    def __post_init__(self):
        for name in ("max_tilt_deg", "max_correction_deg"):
            check_range(
                f"registration.{name}",
                getattr(self, name),
                0,
                30,
                lo_open=True,
                hi_open=True,
                unit="deg",
            )
        for name in ("match_tolerance", "max_shift"):
            check_range(
                f"registration.{name}", getattr(self, name), 0, math.inf, lo_open=True, unit="m"
            )
        check_integer("registration.min_points", self.min_points, 3)


@dataclass(frozen=True, kw_only=True)
class Registration:
    """A scan correction ``p' = R (p - pivot) + pivot + [0, 0, dz]``."""

    R: np.ndarray
    """Rotation (3, 3), roll and pitch only."""
    pivot: np.ndarray
    """Centre of the rotation (the sensor position) [m], (3,)."""
    dz: float
    """Vertical shift [m]."""
    planes_used: int = 0
    """Horizontal planes that set the tilt."""
    heights_matched: int = 0
    """Planes matched to a reference height."""

    @property
    def tilt_deg(self) -> float:
        """Angle of the rotation [deg]."""
        return math.degrees(math.acos(min(1.0, (np.trace(self.R) - 1.0) / 2.0)))

    def apply_points(self, points: np.ndarray) -> np.ndarray:
        """Corrected points (..., 3) [m] (NaN rows stay NaN)."""
        p = np.asarray(points, float)
        return (p - self.pivot) @ self.R.T + self.pivot + np.array([0.0, 0.0, self.dz])

    def apply_plane(self, plane: Plane) -> Plane:
        """The plane moved by the correction (same inliers)."""
        n = self.R @ plane.normal
        c = self.apply_points(plane.centroid)
        return dataclasses.replace(
            plane,
            normal=n,
            offset=float(n @ c),
            centroid=c,
            polygon=self.apply_points(plane.polygon),
        )

    def apply_cloud(self, cloud: PointCloud) -> PointCloud:
        """The cloud with points and sensor origins moved (a depth image's pose unchanged)."""
        origins = None if cloud.origins is None else self.apply_points(cloud.origins)
        return dataclasses.replace(cloud, points=self.apply_points(cloud.points), origins=origins)

    def to_dict(self) -> dict:
        return {
            "tilt_deg": round(self.tilt_deg, 4),
            "dz_cm": round(100.0 * self.dz, 3),
            "planes_used": self.planes_used,
            "heights_matched": self.heights_matched,
        }


IDENTITY = Registration(R=np.eye(3), pivot=np.zeros(3), dz=0.0)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` to unit vector ``b`` (Rodrigues)."""
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cw = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cw, 0.5 * cw[-1])])


def register(
    planes: list[Plane],
    *,
    pivot: np.ndarray,
    reference_heights: np.ndarray,
    config: RegistrationConfig | None = None,
) -> Registration:
    """Estimate the roll/pitch/height correction of a scan from its horizontal planes.

    Args:
        planes: Segmented planes in the (reported) world frame.
        pivot: Sensor position [m], (3,): the rotation's centre.
        reference_heights: Known heights of horizontal surfaces [m], (K,): the soles'
            height, the floor, the surfaces fused so far.
        config: Thresholds; defaults to :class:`RegistrationConfig()`.

    Returns:
        The correction; :data:`IDENTITY` (with the pivot) when no plane qualifies.
    """
    cfg = config if config is not None else RegistrationConfig()
    pivot = np.asarray(pivot, float)
    cos_t = math.cos(math.radians(cfg.max_tilt_deg))
    hor = [p for p in planes if len(p.inliers) >= cfg.min_points and abs(p.normal[2]) >= cos_t]
    if not hor:
        return dataclasses.replace(IDENTITY, pivot=pivot)
    normals = np.array([p.normal if p.normal[2] > 0 else -p.normal for p in hor])
    w = np.array([len(p.inliers) for p in hor], float)
    # Robust mean normal: drop planes tilted far more than the weighted median tilt.
    grad = -normals[:, :2] / normals[:, 2:3]
    med = np.array([_weighted_median(grad[:, k], w) for k in range(2)])
    keep = np.linalg.norm(grad - med, axis=1) <= math.tan(math.radians(1.5))
    if not keep.any():
        keep[:] = True
    n = w[keep] @ normals[keep]
    n /= np.linalg.norm(n)
    R = _rotation_between(n, np.array([0.0, 0.0, 1.0]))
    if math.degrees(math.acos(min(1.0, float(n[2])))) > cfg.max_correction_deg:
        R = np.eye(3)
    levelled = Registration(R=R, pivot=pivot, dz=0.0)
    refs = np.asarray(reference_heights, float).ravel()
    diffs, wd = [], []
    for p, wp in zip(hor, w, strict=True):
        z = float(levelled.apply_points(p.centroid)[2])
        if len(refs) == 0:
            break
        k = int(np.argmin(np.abs(refs - z)))
        if abs(refs[k] - z) <= cfg.match_tolerance:
            diffs.append(refs[k] - z)
            wd.append(wp)
    dz = _weighted_median(np.array(diffs), np.array(wd)) if diffs else 0.0
    if abs(dz) > cfg.max_shift:
        dz = 0.0
    return Registration(
        R=R, pivot=pivot, dz=dz, planes_used=int(keep.sum()), heights_matched=len(diffs)
    )


__all__ = ["IDENTITY", "Registration", "RegistrationConfig", "register"]
