"""One scan's clouds to the fused stair model: the perception call path of mission and env.

The mission (:class:`sim.mission.Mission`, every stop-and-look) and the gym env
(:class:`sim.env.StairClimbEnv`, its lidar reset) both perceive through
:func:`perceive_scan`, so they cannot drift apart: per sensor cloud, in the scan's order,

1. lidar clouds go through :func:`perception.outliers.remove_outliers` when an
   :class:`~perception.outliers.OutlierConfig` is given (spurious returns and mixed
   pixels; ours, the papers do not filter);
2. :func:`perception.pipeline.perceive` segments planes with the sensor's method and
   reconstructs the stair model (Oßwald et al. 2011, Sec. V-VI), registered on the support
   plane from the sole poses (our addition) when ``perception.register`` is on, with the
   model fused so far as the reference heights;
3. a model with treads is fused into the running one (:func:`perception.fusion.fuse`,
   Sec. VI-B: newer steps replace older ones at the same height).

No thresholds of its own: those of each step are in its config.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from models.geometry import StairModel
from perception.cloud import PointCloud
from perception.fusion import FusionConfig, fuse
from perception.outliers import OutlierConfig, remove_outliers
from perception.pipeline import PerceptionConfig, PerceptionResult, perceive


@dataclass(frozen=True, kw_only=True)
class CloudPerception:
    """What one sensor cloud of a scan gave."""

    sensor: str
    """``lidar`` or ``stereo``."""
    method: str
    """The plane segmenter run on it (``perception.method`` resolved for the sensor)."""
    result: PerceptionResult
    """Planes, the reconstructed model (or the reason there is none), timings."""
    outliers_removed: int
    """Points the outlier filter removed (0 when it is off or for stereo) [-]."""

    def summary(self) -> dict:
        """The scan's row of ``report.json`` (without its time)."""
        return {
            "sensor": self.sensor,
            "method": self.method,
            **self.result.summary(),
            "outliers_removed": self.outliers_removed,
        }


@dataclass(frozen=True, kw_only=True)
class ScanPerception:
    """The outcome of :func:`perceive_scan`."""

    model: StairModel | None
    """The fused model after the scan (``previous`` when no cloud gave a tread)."""
    usable: bool
    """True when at least one cloud gave a model with treads (fused into ``model``)."""
    clouds: tuple[CloudPerception, ...]
    """Per sensor cloud, in the scan's order."""


def perceive_scan(
    clouds: Mapping[str, PointCloud],
    *,
    perception: PerceptionConfig,
    outliers: OutlierConfig | None,
    fusion: FusionConfig,
    T_world_soles: np.ndarray | None,
    previous: StairModel | None,
) -> ScanPerception:
    """Filter, perceive and fuse the clouds of one scan (module docstring).

    Args:
        clouds: World-frame clouds by sensor name (``lidar``, ``stereo``), as
            :attr:`sim.scanning.Scan.clouds`.
        perception: Segmenter, reconstruction and registration settings.
        outliers: Thresholds of the lidar outlier filter; None: no filter.
        fusion: Tolerances of the fusion with ``previous``.
        T_world_soles: Sole poses from the robot's own kinematics (K, 4, 4) [m]; used for
            the support-plane registration when ``perception.register`` is on.
        previous: The model fused from earlier scans (None before the first).

    Returns:
        The fused model, whether the scan was usable, and what each cloud gave.
    """
    soles = T_world_soles if perception.register else None
    model, usable, out = previous, False, []
    for name, cloud in clouds.items():
        removed = 0
        if name == "lidar" and outliers is not None:
            cloud, mask = remove_outliers(cloud, outliers)
            removed = int(mask.sum())
        method = perception.method_for(name)
        res = perceive(
            cloud,
            sensor=name,
            method=method,
            stairs=perception.stairs,  # perceive() resolves it for the sensor
            segmenter_config=perception.segmenter_config(name),
            T_world_soles=soles,
            reference=model,
            registration=perception.registration,
            outline_quantile=perception.outline_quantile,
        )
        out.append(
            CloudPerception(sensor=name, method=method, result=res, outliers_removed=removed)
        )
        if res.model is not None and res.model.treads:
            model = fuse(model, res.model, fusion)
            usable = True
    return ScanPerception(model=model, usable=usable, clouds=tuple(out))


__all__ = ["CloudPerception", "ScanPerception", "perceive_scan"]
