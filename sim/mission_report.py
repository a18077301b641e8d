"""What a mission reports: ``report.json`` (outcome, per-scan and per-leg rows, Table I errors).

:class:`MissionReport` is filled by :class:`sim.mission.Mission` as it runs; its
``stair_errors`` are the final fused model against the ground truth, the rows of Table I
of Oßwald et al. 2011 (:func:`perception.metrics.stair_errors`), with non-finite values
written as JSON ``null`` (:func:`models.json_safe.json_safe`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from models.geometry import StairModel
from models.json_safe import json_safe
from perception.metrics import stair_errors


@dataclass(eq=False)
class MissionReport:
    """Outcome of a mission; :meth:`to_dict` is ``report.json``."""

    reached_top: bool = False
    fell: bool = False
    reason: str = ""
    treads_reached: int = 0
    num_treads: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    real_time_factor: float = 0.0
    seed: int = 0
    config: dict = field(default_factory=dict)
    scans: list[dict] = field(default_factory=list)
    """Per scan: time, sensor, method, points, planes, perception_ms, treads_seen, ..."""
    climbs: list[dict] = field(default_factory=list)
    """Per climbing leg: target tread, outcome, sim and wall time."""
    stair_errors: dict = field(default_factory=dict)
    """Final fused model vs ground truth (Table I rows)."""
    final_model: dict | None = None
    perception_ms_total: float = 0.0

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}

    def score(self, model: StairModel, truth: StairModel) -> None:
        """Record ``model`` as the final model and its errors against ``truth``."""
        self.final_model = model.to_dict()
        self.stair_errors = json_safe(stair_errors(model, truth))


__all__ = ["MissionReport"]
