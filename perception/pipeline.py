"""One perception step: a point cloud in, planes and a stair model out, with timings.

The mission calls :func:`perceive` once per scan and sensor; ``stairclimb scan`` and the
perception benchmark call it for every method. It never raises for an unusable scan:
the result carries ``model=None`` and the reason, so the caller can rescan.

Given the robot's sole poses, the planes are first registered
(:mod:`perception.registration`, our addition): levelled and shifted so that horizontal
surfaces sit at known heights (the soles', the floor's, those fused from earlier scans).

Segmenter tuning for the simulated URG-04LX (ours, :data:`LIDAR_SCANLINE`): the paper's
scan-line thresholds (Oßwald et al. 2011, Sec. IV: 5 cm gap) were chosen for the Nao's
Hokuyo; with our noise model (1 cm range sigma, mixed pixels, encoder noise) a 5 cm gap and
a 0.1 mm sigma floor break rows into short lines whose sigmas are far below the real
noise, so seeds and growth accept planes spanning several surfaces. The pipeline therefore
runs scan-line grouping with ``gap_distance`` 8 cm, ``sigma_floor`` 8 mm (of the order of
the range noise) and ``split_factor`` 3; :class:`perception.planes.scanline.ScanlineConfig`
keeps the paper's defaults.

Segmenter per sensor (ours, ``method = "auto"``, the default): scan-line grouping with
:data:`LIDAR_SCANLINE` on the lidar's organized range image, and
:data:`perception.depth_filter.STEREO_METHOD` (normalized cuts) with the stereo
thresholds on the block-median filtered depth image (scan-line grouping is poor on SGBM
depth, see ``BENCHMARKS.md``, ``stereo/scanline``). An explicit method applies to every
sensor. :func:`segmenter_for` is the one place that makes this choice; the mission, the
``scan`` command and the perception benchmark all ask it.

Robust tread outlines (ours, ``outline_quantile``): a plane's outline is the convex hull of
its inliers, so a few stray rows (a riser's top line absorbed by the tread within the
noise, mixed pixels) push a hull edge out by several cm, and edges taken from the outline
(where no riser was segmented) make treads too deep. With ``outline_quantile = q`` the
inliers of each horizontal plane are first clipped, along the two principal axes of their
xy spread, to the extent a uniform spread with those ``q`` / ``1 - q`` quantiles would
have, ``[mid - e / 2, mid + e / 2]`` with ``e = (s_{1-q} - s_q) / (1 - 2 q)``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from models.errors import ConfigError, PerceptionError
from models.geometry import StairModel
from perception.cloud import PointCloud
from perception.planes import METHODS, Plane, Segmentation, get_segmenter
from perception.planes.scanline import ScanlineConfig
from perception.registration import Registration, RegistrationConfig, register
from perception.stairs import StairConfig, reconstruct

LIDAR_SCANLINE = ScanlineConfig(gap_distance=0.08, sigma_floor=0.008, split_factor=3.0)
"""Scan-line thresholds tuned for the simulated lidar (see the module docstring)."""

Sensor = Literal["lidar", "stereo", "both", "ground_truth"]

AUTO = "auto"
"""``PerceptionConfig.method`` value choosing the segmenter per sensor (:func:`resolve_method`)."""


def resolve_method(sensor: str, method: str = AUTO) -> str:
    """The segmenter that runs on ``sensor``'s clouds.

    Args:
        sensor: ``lidar`` or ``stereo`` (the name of the cloud; any other name is treated
            like the lidar).
        method: A segmenter name, applied as is, or ``"auto"``: ``scanline`` on the lidar,
            :data:`perception.depth_filter.STEREO_METHOD` on stereo.
    """
    if method != AUTO:
        return method
    if sensor == "stereo":
        from perception.depth_filter import STEREO_METHOD

        return STEREO_METHOD
    return "scanline"


@dataclass(frozen=True)
class SegmenterChoice:
    """What :func:`perceive` runs on one sensor's cloud."""

    method: str
    """Segmenter name (resolved, never ``"auto"``)."""
    config: object | None
    """The segmenter's config (None: the method's own defaults)."""
    depth_filter: bool
    """Segment the block-median filtered depth image
    (:func:`perception.depth_filter.filtered_segmenter`) when the cloud is a depth image."""


def segmenter_for(
    sensor: str, method: str = AUTO, *, scanline: ScanlineConfig = LIDAR_SCANLINE
) -> SegmenterChoice:
    """The segmenter, its config and the depth filter used for ``sensor``.

    Lidar: scan-line grouping gets ``scanline`` (:data:`LIDAR_SCANLINE`, tuned for the
    simulated URG-04LX), other methods their defaults. Stereo: every method runs on the
    block-median filtered depth image with
    :func:`perception.depth_filter.stereo_segmenter_config` (None for methods without
    stereo thresholds).

    Args:
        sensor: ``lidar`` or ``stereo``.
        method: Segmenter name or ``"auto"`` (:func:`resolve_method`).
        scanline: Scan-line thresholds for the lidar.
    """
    method = resolve_method(sensor, method)
    if sensor == "stereo":
        from perception.depth_filter import stereo_segmenter_config

        return SegmenterChoice(method, stereo_segmenter_config(method), True)
    return SegmenterChoice(method, scanline if method == "scanline" else None, False)


def stairs_for(sensor: str, stairs: StairConfig | None = None) -> StairConfig:
    """``stairs`` (defaults when None) with an ``auto`` walking line resolved for
    ``sensor``: ``extents`` on the lidar, ``midpoints`` on stereo."""
    stairs = stairs if stairs is not None else StairConfig()
    if stairs.walking_line != "auto":
        return stairs
    line = "extents" if sensor == "lidar" else "midpoints"
    return dataclasses.replace(stairs, walking_line=line)


@dataclass(frozen=True, kw_only=True)
class PerceptionConfig:
    """Which sensor and segmenter feed the stair model."""

    sensor: Sensor = "lidar"
    """``lidar``, ``stereo``, ``both`` (models from each, fused), or ``ground_truth``
    (the true model, for comparison runs: no perception at all)."""
    method: str = AUTO
    """Plane segmenter, one of :data:`perception.planes.METHODS`, applied to every sensor;
    ``"auto"``: per sensor, scan-line grouping on the lidar and
    :data:`perception.depth_filter.STEREO_METHOD` on stereo (:func:`resolve_method`)."""
    stairs: StairConfig = field(default_factory=StairConfig)
    """Thresholds of the planes-to-stairs reconstruction."""
    scanline: ScanlineConfig = field(default_factory=lambda: LIDAR_SCANLINE)
    """Scan-line grouping thresholds used by the mission (tuned for our lidar, not the
    paper's defaults: see the module docstring)."""
    register: bool = True
    """Register each scan on the support plane when the sole poses are known."""
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    """Thresholds of the support-plane registration."""
    outline_quantile: float = 0.02
    """Robust outlines of horizontal planes (module docstring); 0 keeps the convex hull."""

    def method_for(self, sensor: str) -> str:
        """The segmenter run on ``sensor``'s clouds (``method`` resolved)."""
        return resolve_method(sensor, self.method)

    def segmenter_for(self, sensor: str) -> SegmenterChoice:
        """Segmenter, config and depth filter for ``sensor`` (:func:`segmenter_for`)."""
        return segmenter_for(sensor, self.method, scanline=self.scanline)

    def stairs_for(self, sensor: str) -> StairConfig:
        """The reconstruction thresholds for ``sensor``'s scans (:func:`stairs_for`)."""
        return stairs_for(sensor, self.stairs)

    def label(self) -> str:
        """``<sensor>/<method>`` with the method resolved (``both/scanline+ncuts``)."""
        if self.sensor == "ground_truth":
            return "ground_truth"
        sensors = ("lidar", "stereo") if self.sensor == "both" else (self.sensor,)
        return f"{self.sensor}/" + "+".join(self.method_for(s) for s in sensors)

    def segmenter_config(self, sensor: str = "lidar"):
        """The config to pass to ``sensor``'s segmenter (None: the method's defaults)."""
        return self.segmenter_for(sensor).config

    def __post_init__(self):
        if self.sensor not in ("lidar", "stereo", "both", "ground_truth"):
            raise ConfigError(
                "perception.sensor", self.sensor, "one of lidar, stereo, both, ground_truth"
            )
        q = self.outline_quantile
        if not (isinstance(q, (int, float)) and 0.0 <= q < 0.25):
            raise ConfigError("perception.outline_quantile", q, "in [0, 0.25)")
        if self.method != AUTO and self.method not in METHODS:
            raise ConfigError(
                "perception.method", self.method, f"'{AUTO}' or one of {sorted(METHODS)}"
            )


@dataclass(eq=False)
class PerceptionResult:
    """Output of one :func:`perceive` call."""

    source: str
    """``<sensor>/<method>``."""
    segmentation: Segmentation | None
    model: StairModel | None
    """The stair model, or None when the scan gave none (see ``reason``)."""
    reason: str = ""
    segment_ms: float = 0.0
    stairs_ms: float = 0.0
    num_points: int = 0
    registration: Registration | None = None
    """The correction applied to the planes (None: not registered)."""

    @property
    def total_ms(self) -> float:
        return self.segment_ms + self.stairs_ms

    def summary(self) -> dict:
        """JSON-able digest for reports."""
        return {
            "source": self.source,
            "points": self.num_points,
            "planes": len(self.segmentation.planes) if self.segmentation else 0,
            "treads_seen": len(self.model.treads) if self.model else 0,
            "landing_seen": bool(self.model and self.model.landing is not None),
            "segment_ms": round(self.segment_ms, 3),
            "stairs_ms": round(self.stairs_ms, 3),
            "perception_ms": round(self.total_ms, 3),
            "reason": self.reason,
            "registration": self.registration.to_dict() if self.registration else None,
        }


def perceive(
    cloud: PointCloud,
    *,
    sensor: str,
    method: str = AUTO,
    stairs: StairConfig | None = None,
    segmenter_config=None,
    T_world_soles: np.ndarray | None = None,
    reference: StairModel | None = None,
    registration: RegistrationConfig | None = None,
    outline_quantile: float = 0.0,
) -> PerceptionResult:
    """Segment planes in ``cloud`` and reconstruct the staircase from them.

    Args:
        cloud: The scan (world frame), organized when the method needs it.
        sensor: Name used in ``source`` (``lidar`` / ``stereo``).
        method: Segmenter name, or ``"auto"`` for the sensor's default
            (:func:`resolve_method`).
        stairs: Reconstruction thresholds (an ``auto`` walking line is resolved for
            ``sensor``: :func:`stairs_for`).
        segmenter_config: The method's own config. None: what :func:`segmenter_for`
            gives (the tuned scan-line thresholds on the lidar, the stereo thresholds on
            filtered stereo depth images), else the method's defaults.
        T_world_soles: Sole poses from the robot's kinematics (K, 4, 4) [m]; when given,
            the planes are registered (:func:`perception.registration.register`) with
            the soles' height, the floor height of ``stairs`` and ``reference``'s surface
            heights as known levels.
        reference: The model fused from earlier scans (its heights are references).
        registration: Registration thresholds (defaults when None).
        outline_quantile: Robust outlines of horizontal planes (module docstring; 0: the
            segmenter's convex hulls).
    """
    choice = segmenter_for(sensor, method)
    method = choice.method
    stairs = stairs_for(sensor, stairs)
    source = f"{sensor}/{method}"
    segment = get_segmenter(method)
    if choice.depth_filter and cloud.intrinsics is not None and cloud.T_world_camera is not None:
        # Stereo depth images: block-median downsampling and range cut, and segmenter
        # thresholds for SGBM noise (perception.depth_filter).
        from perception.depth_filter import filtered_segmenter

        segment = filtered_segmenter(segment)
        if segmenter_config is None:
            segmenter_config = choice.config
    elif segmenter_config is None and not choice.depth_filter:
        segmenter_config = choice.config  # e.g. the tuned scan-line thresholds on the lidar
    valid = cloud.valid
    n = int(valid.sum())
    if n == 0:
        return PerceptionResult(source, None, None, reason="no valid points", num_points=0)
    t0 = time.perf_counter()
    seg = segment(cloud, segmenter_config)
    t1 = time.perf_counter()
    viewpoint = None
    if cloud.origins is not None:
        viewpoint = np.nanmean(cloud.origins[valid], axis=0)
    planes, reg = seg.planes, None
    if outline_quantile > 0:
        planes = [robust_outline(p, cloud.points, outline_quantile) for p in planes]
    if T_world_soles is not None:
        reg = register_on_soles(
            planes,
            T_world_soles,
            viewpoint=viewpoint,
            floor_height=stairs.floor_height,
            reference=reference,
            config=registration,
        )
        planes = [reg.apply_plane(p) for p in planes]
        if viewpoint is not None:
            viewpoint = reg.apply_points(viewpoint)
    try:
        model = reconstruct(planes, stairs, viewpoint=viewpoint, source=source)
        reason = ""
    except PerceptionError as e:
        model, reason = None, str(e)
    t2 = time.perf_counter()
    return PerceptionResult(
        source,
        seg,
        model,
        reason=reason,
        segment_ms=(t1 - t0) * 1e3,
        stairs_ms=(t2 - t1) * 1e3,
        num_points=n,
        registration=reg,
    )


def register_on_soles(
    planes: list[Plane],
    T_world_soles: np.ndarray,
    *,
    viewpoint: np.ndarray | None,
    floor_height: float | None,
    reference: StairModel | None = None,
    config: RegistrationConfig | None = None,
) -> Registration:
    """The support-plane registration of a scan's planes (:func:`perception.registration.register`).

    Known levels: the soles' mean height, the floor height (when known) and the surface
    heights of ``reference``; the rotation pivots about the sensor (``viewpoint``), or
    about the soles' centre when the cloud has no sensor origins.

    Args:
        planes: Segmented planes (world frame).
        T_world_soles: Sole poses from the robot's kinematics (K, 4, 4) [m].
        viewpoint: Mean sensor position [m], (3,), or None.
        floor_height: Height of the level the run started on [m], or None.
        reference: The model fused from earlier scans, or None.
        config: Registration thresholds (defaults when None).
    """
    soles = np.asarray(T_world_soles, float).reshape(-1, 4, 4)
    refs = [float(np.mean(soles[:, 2, 3]))]
    if floor_height is not None:
        refs.append(floor_height)
    if reference is not None:
        refs.extend(t.height for t in reference.surfaces)
    pivot = viewpoint if viewpoint is not None else soles[:, :3, 3].mean(axis=0)
    return register(planes, pivot=pivot, reference_heights=np.array(refs), config=config)


_HORIZONTAL_COS = 0.978  # cos(12 deg): planes this close to level get robust outlines.
_MIN_OUTLINE_POINTS = 100  # Planes with fewer inliers keep their hull.


def robust_outline(plane: Plane, points: np.ndarray, quantile: float) -> Plane:
    """``plane`` with its outline from quantile-clipped inliers (module docstring).

    Args:
        plane: A segmented plane; non-horizontal or small planes are returned unchanged.
        points: The cloud's points (N, 3) [m] that ``plane.inliers`` index.
        quantile: ``q`` in (0, 0.25).
    """
    from scipy.spatial import ConvexHull, QhullError

    if abs(float(plane.normal[2])) < _HORIZONTAL_COS or len(plane.inliers) < _MIN_OUTLINE_POINTS:
        return plane
    P = points[plane.inliers]
    xy = P[:, :2] - P[:, :2].mean(axis=0)
    _, axes = np.linalg.eigh(np.cov(xy.T))
    keep = np.ones(len(P), dtype=bool)
    for k in range(2):
        s = xy @ axes[:, k]
        lo, hi = np.quantile(s, [quantile, 1.0 - quantile])
        half, mid = 0.5 * (hi - lo) / (1.0 - 2.0 * quantile), 0.5 * (lo + hi)
        keep &= np.abs(s - mid) <= half
    kept = P[keep]
    try:
        hull = kept[ConvexHull(kept[:, :2]).vertices]
    except (QhullError, ValueError):
        return plane
    polygon = hull - np.outer(hull @ plane.normal - plane.offset, plane.normal)
    return dataclasses.replace(plane, polygon=polygon)
