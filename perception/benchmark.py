"""Perception benchmark: every segmenter on the same labelled clouds, timed and scored.

Measures, per method and sensor, what Oßwald et al. 2011 (Humanoids, Sec. VII, Table I)
report — the step height / width / depth errors, the parallel / perpendicular plane
angle errors and the segmentation runtime — plus the region classification of Hoover et
al. 1996 (PAMI 18(7), Sec. 3) at their tolerance T = 0.8 against per-point true surface
labels. The same code runs peers from Open3D (iterated ``segment_plane`` RANSAC and
``detect_planar_patches``) behind the project's segmenter signature, so they are timed and
scored exactly like the project's methods.

Segmenter configs: each method runs with what :func:`perception.pipeline.perceive` would
use on that sensor, asked from :func:`perception.pipeline.segmenter_for` (tuned scan-line
thresholds on the lidar; the block-median depth filter and the stereo thresholds on
stereo). The Open3D peers get the same depth filter on stereo, with their own parameters.

Timing: one segmentation call is timed with ``time.perf_counter`` (wall) and
``time.process_time`` (CPU of the whole process, all threads); the reconstruction that
follows is timed separately, ``repeats`` times per frame (``stairs_median_ms`` wall,
``stairs_cpu_median_ms`` CPU: on a shared machine the CPU time is the steadier one).
``median_ms``/``p99_ms`` are over all frames x repeats (with few calls the p99 is close to
the maximum), after one untimed warm-up call per method and sensor (``first_call_ms``:
imports, and numba kernels loaded from their cache or compiled on a fresh checkout), and
one untimed reconstruction of its planes (the stair model's kernels load there).

Aggregation over frames: error rows are ``[mean, std]`` per frame (:func:`stair_errors`);
frames are pooled with equal weight, ``mean = mean_f(m_f)`` and
``std = sqrt(mean_f(s_f^2 + m_f^2) - mean^2)`` (the law of total variance, exact when the
frames have equally many matched surfaces). Counts (planes, steps) are summed.

This module imports no simulator: the frames come from ``sim.bench_frames`` (or any
labelled recording).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from models.errors import ConfigError, PerceptionError
from models.geometry import StairModel
from perception.benchmark_machine import machine_info  # noqa: F401 - re-exported for callers
from perception.benchmark_peers import (  # noqa: F401 - re-exported for callers
    PEERS,
    _viewpoint,
    open3d_available,
    segment_open3d_patches,
    segment_open3d_plane,
)
from perception.benchmark_seeds import seed_of, seeded
from perception.cloud import PointCloud
from perception.metrics import ERROR_KEYS, stair_errors
from perception.pipeline import (
    PerceptionConfig,
    SegmenterChoice,
    register_on_soles,
    robust_outline,
    segmenter_for,
)
from perception.planes import get_segmenter
from perception.planes.base import Segmentation
from perception.segmentation_metrics import hoover_scores
from perception.stairs import StairConfig, reconstruct
from perception.visibility import visible_surfaces

HOOVER_TOLERANCE = 0.8  # Hoover et al. 1996, Sec. 3: overlap tolerance of their tables [-]
MIN_REGION_POINTS = 50  # a true face counts (planes_true) with >= this many valid points [-]


@dataclass(frozen=True, eq=False)
class LabelledFrame:
    """One stop-and-look with true surface labels."""

    name: str
    """Where it was taken, e.g. ``seed0_tread3``."""
    clouds: dict[str, PointCloud]
    """World-frame cloud per sensor (``lidar``, ``stereo``)."""
    labels: dict[str, np.ndarray]
    """True face label per point of each cloud, (N,) int, -1 for none."""
    truth: StairModel
    """Ground-truth staircase."""
    extra: dict = field(default_factory=dict)
    """Anything else the producer wants to keep (not used by the scoring)."""


def true_regions(labels: np.ndarray, valid: np.ndarray, min_points: int = MIN_REGION_POINTS):
    """Labels restricted to valid points, faces with fewer than ``min_points`` dropped (-1)."""
    out = np.where(valid, np.asarray(labels).ravel(), -1)
    ids, counts = np.unique(out[out >= 0], return_counts=True)
    small = ids[counts < min_points]
    out[np.isin(out, small)] = -1
    return out


def segmenter(name: str) -> Callable[[PointCloud], Segmentation]:
    """A project method (``perception.planes.METHODS``) or a peer (:data:`PEERS`) by name."""
    if name == "open3d_segment_plane":
        return segment_open3d_plane
    if name == "open3d_planar_patches":
        return segment_open3d_patches
    return get_segmenter(name)


def choice_for(
    method: str,
    sensor: str,
    *,
    perception: PerceptionConfig | None = None,
    stereo_raw: bool = False,
) -> SegmenterChoice:
    """The segmenter config and depth filter a benchmarked method gets on ``sensor``.

    Project methods: :func:`perception.pipeline.segmenter_for` (as the pipeline runs them,
    with ``perception.scanline`` on the lidar). Peers: their own parameters, on the
    filtered depth image for stereo. ``stereo_raw``: stereo clouds at full resolution
    with each method's defaults.

    Args:
        method: Project method (or ``"auto"``) or peer name (:data:`PEERS`).
        sensor: ``lidar`` or ``stereo``.
        perception: The run's perception config (its scan-line thresholds are used).
        stereo_raw: Skip the stereo depth filter and stereo thresholds.
    """
    raw = stereo_raw and sensor == "stereo"
    if method in PEERS:
        return SegmenterChoice(method, None, sensor == "stereo" and not raw)
    if raw:
        return SegmenterChoice(segmenter_for(sensor, method).method, None, False)
    pcfg = perception if perception is not None else PerceptionConfig()
    return segmenter_for(sensor, method, scanline=pcfg.scanline)


# ---------------------------------------------------------------------------- measuring
def timed_segment(
    segment: Callable, cloud: PointCloud, config=None
) -> tuple[Segmentation, float, float]:
    """(segmentation, wall ms, process CPU ms) of one ``segment(cloud, config)`` call."""
    w0, c0 = time.perf_counter(), time.process_time()
    seg = segment(cloud, config)
    return seg, (time.perf_counter() - w0) * 1e3, (time.process_time() - c0) * 1e3


def _pool(rows: list[list[float]]) -> list[float] | None:
    rows = [r for r in rows if r is not None and math.isfinite(r[0])]
    if not rows:
        return None
    m = np.array([r[0] for r in rows])
    s = np.array([r[1] for r in rows])
    mean = float(m.mean())
    var = float(np.mean(s**2 + m**2) - mean**2)
    return [round(mean, 3), round(math.sqrt(max(var, 0.0)), 3)]


def _timing(wall: list[float], cpu: list[float]) -> dict:
    return {
        "median_ms": round(float(np.median(wall)), 3),
        "p99_ms": round(float(np.percentile(wall, 99)), 3),
        "cpu_median_ms": round(float(np.median(cpu)), 3),
        "calls": len(wall),
    }


def evaluate_frames(
    frames: list[LabelledFrame],
    method: str,
    sensor: str,
    *,
    repeats: int = 1,
    stairs: StairConfig | None = None,
    perception: PerceptionConfig | None = None,
    stereo_raw: bool = False,
    choice: SegmenterChoice | None = None,
    warm_up: bool = True,
) -> dict:
    """Time and score one method on one sensor's clouds of all frames.

    The planes go to :func:`perception.stairs.reconstruct` as in
    :func:`perception.pipeline.perceive` (robust outlines with the config's
    ``outline_quantile``), first without the sole-based registration (our addition, not
    part of the compared methods), then, when the frames carry sole poses, with it (the
    ``registered`` rows). One untimed call on the first frame comes first
    (imports and compiled kernels load there); its wall time is ``first_call_ms``.

    Args:
        frames: Labelled frames.
        method: Project method or peer name (:func:`segmenter`).
        sensor: Key of the frames' clouds.
        repeats: Timed calls per frame (the last one is scored).
        stairs: Reconstruction thresholds (``perception.stairs`` when None).
        perception: The run's perception config (defaults when None): its scan-line
            thresholds go to the lidar's scan-line grouping (:func:`choice_for`).
        stereo_raw: Stereo clouds at full resolution with the methods' defaults.
        choice: Segmenter config and depth filter to use instead of :func:`choice_for`'s.
            With ``depth_filter`` the segmenter runs on the block-median filtered depth
            image (:func:`perception.depth_filter.filtered_segmenter`, as
            :func:`perception.pipeline.perceive` does for stereo); labels and inliers are
            lifted back to full resolution, so scoring is unchanged. The filter's time
            is part of the timed call.
        warm_up: Make the untimed first call (False: ``first_call_ms`` is None; for
            accuracy-only reruns such as :mod:`perception.benchmark_seeds`).

    Returns:
        ``median_ms``, ``p99_ms``, ``cpu_median_ms``, ``segmenter_seed`` (the config's
        ``seed`` for a seeded method, :mod:`perception.benchmark_seeds`; else None),
        ``first_call_ms`` (the untimed warm-up),
        ``stairs_median_ms`` (wall),
        ``stairs_cpu_median_ms`` (process CPU time), ``calls``,
        ``planes_true``, ``planes_correct`` (Hoover at T = 0.8), ``over_segmented``,
        ``under_segmented``, ``missed``, ``noise``, the pooled error rows of
        :data:`perception.metrics.ERROR_KEYS` (``[mean, std]`` or None) and
        ``width_cm_observable`` (over the treads whose both ends were in view),
        ``steps_found``, ``steps_visible``, ``false_steps``, ``width_unobservable`` (matched
        treads with an end out of view) and ``frames_with_model``; with sole poses in the
        frames' ``extra["T_world_soles"]``, also ``registered``: the same error rows and
        step counts (plus ``frames``, those with a model) after the support-plane
        registration :func:`perception.pipeline.perceive` applies in the mission
        (:func:`perception.pipeline.register_on_soles`; single scan, no earlier model).
    """
    if repeats < 1:
        raise ConfigError("--repeats", repeats, ">= 1")
    if choice is None:
        choice = choice_for(method, sensor, perception=perception, stereo_raw=stereo_raw)
    pcfg = perception if perception is not None else PerceptionConfig()
    if stairs is None:
        stairs = pcfg.stairs_for(sensor)
    method, segmenter_config = choice.method, choice.config
    segment = segmenter(method)
    if choice.depth_filter:
        from perception.depth_filter import filtered_segmenter

        segment = filtered_segmenter(segment)
    wall, cpu, stairs_ms, stairs_cpu = [], [], [], []
    counts = dict.fromkeys(("planes_true", "planes_correct", "over_segmented"), 0)
    counts.update(dict.fromkeys(("under_segmented", "missed", "noise"), 0))
    counts.update(dict.fromkeys(("steps_found", "steps_visible", "false_steps"), 0))
    counts["frames_with_model"] = 0
    counts["width_unobservable"] = 0
    errors = {k: [] for k in (*ERROR_KEYS, "width_cm_observable")}
    registered = {k: [] for k in (*ERROR_KEYS, "width_cm_observable")}
    registered_counts = dict.fromkeys(("steps_found", "false_steps", "frames"), 0)
    first_call_ms = None
    quantile = pcfg.outline_quantile
    if frames and warm_up:  # untimed warm-up: imports, compiled kernels (numba's cache) load here
        cloud = frames[0].clouds[sensor]
        w0 = time.perf_counter()
        seg = segment(cloud, segmenter_config)
        first_call_ms = (time.perf_counter() - w0) * 1e3
        planes = seg.planes
        if quantile > 0:
            planes = [robust_outline(p, cloud.points, quantile) for p in planes]
        try:  # the stair model's kernels too, so that repeats=1 times a warm call
            reconstruct(planes, stairs, viewpoint=_viewpoint(cloud), source="warm-up")
        except PerceptionError:
            pass
    for frame in frames:
        cloud = frame.clouds[sensor]
        for _ in range(repeats):
            seg, w, c = timed_segment(segment, cloud, segmenter_config)
            wall.append(w)
            cpu.append(c)
        h = hoover_scores(
            seg.labels, true_regions(frame.labels[sensor], cloud.valid), HOOVER_TOLERANCE
        )
        counts["planes_true"] += h["num_true"]
        counts["planes_correct"] += h["correct"]
        for k in ("over_segmented", "under_segmented", "missed", "noise"):
            counts[k] += h[k]
        visible = visible_surfaces(cloud, frame.truth)
        counts["steps_visible"] += len(visible)
        viewpoint = _viewpoint(cloud)
        planes = seg.planes
        if quantile > 0:  # the outlines perceive() gives the reconstruction
            planes = [robust_outline(p, cloud.points, quantile) for p in planes]
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                model = reconstruct(
                    planes, stairs, viewpoint=viewpoint, source=f"{sensor}/{method}"
                )
            except PerceptionError:
                model = None
            stairs_ms.append((time.perf_counter() - t0) * 1e3)
            stairs_cpu.append((time.process_time() - c0) * 1e3)
        if "T_world_soles" in frame.extra:
            reg = register_on_soles(
                planes,
                frame.extra["T_world_soles"],
                viewpoint=viewpoint,
                floor_height=stairs.floor_height,
                config=pcfg.registration,
            )
            reg_planes = [reg.apply_plane(p) for p in planes]
            try:
                reg_model = reconstruct(
                    reg_planes,
                    stairs,
                    viewpoint=None if viewpoint is None else reg.apply_points(viewpoint),
                    source=f"{sensor}/{method}",
                )
            except PerceptionError:
                reg_model = None
            if reg_model is not None:
                err = stair_errors(
                    reg_model,
                    frame.truth,
                    visible=visible,
                    planes=[reg.apply_plane(p) for p in seg.planes],
                    points=reg.apply_points(cloud.points),
                )
                registered_counts["frames"] += 1
                for k in ("steps_found", "false_steps"):
                    registered_counts[k] += err[k]
                for k in registered:
                    registered[k].append(err[k])
        if model is None:
            continue
        counts["frames_with_model"] += 1
        err = stair_errors(
            model, frame.truth, visible=visible, planes=seg.planes, points=cloud.points
        )
        counts["steps_found"] += err["steps_found"]
        counts["false_steps"] += err["false_steps"]
        counts["width_unobservable"] += err["width_unobservable"]
        for k in (*ERROR_KEYS, "width_cm_observable"):
            errors[k].append(err[k])
    out = _timing(wall, cpu)
    out["segmenter_seed"] = seed_of(method, segmenter_config) if seeded(method) else None
    out["first_call_ms"] = None if first_call_ms is None else round(first_call_ms, 3)
    out["stairs_median_ms"] = round(float(np.median(stairs_ms)), 3)
    out["stairs_cpu_median_ms"] = round(float(np.median(stairs_cpu)), 3)
    out.update(counts)
    out.update({k: _pool(v) for k, v in errors.items()})
    if registered_counts["frames"]:
        out["registered"] = {**registered_counts, **{k: _pool(v) for k, v in registered.items()}}
    return out


def evaluate_labelled_cloud(
    cloud: PointCloud, labels_true: np.ndarray, method: str, *, repeats: int = 1
) -> dict:
    """Time and Hoover-score one method on a labelled cloud (e.g. the PPE test clouds)."""
    segment = segmenter(method)
    wall, cpu = [], []
    for _ in range(repeats):
        seg, w, c = timed_segment(segment, cloud)
        wall.append(w)
        cpu.append(c)
    h = hoover_scores(seg.labels, labels_true, HOOVER_TOLERANCE)
    out = _timing(wall, cpu)
    out.update(
        planes_true=h["num_true"],
        planes_correct=h["correct"],
        **{k: h[k] for k in ("over_segmented", "under_segmented", "missed", "noise")},
        planes_found=len(seg.planes),
    )
    return out


__all__ = [
    "HOOVER_TOLERANCE",
    "MIN_REGION_POINTS",
    "PEERS",
    "LabelledFrame",
    "choice_for",
    "evaluate_frames",
    "evaluate_labelled_cloud",
    "machine_info",
    "open3d_available",
    "segment_open3d_patches",
    "segment_open3d_plane",
    "segmenter",
    "timed_segment",
    "true_regions",
]
