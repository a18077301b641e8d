"""One JSON-safety helper for the mission report and the CLIs (:mod:`models.json_safe`)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from models.geometry import StairModel
from models.json_safe import json_safe
from models.staircase import StairSpec, ground_truth
from perception.metrics import stair_errors
from sim.mission_report import MissionReport


def _clean_errors_reference(err: dict) -> dict:
    # What sim.mission_report._clean_errors did before the fold.
    return {
        k: [float(x) if math.isfinite(float(x)) else None for x in v] if isinstance(v, list) else v
        for k, v in err.items()
    }


def _models():
    truth = ground_truth(StairSpec())
    rng = np.random.default_rng(3)
    shifted = StairModel(
        treads=tuple(
            dataclasses.replace(t, center=t.center + rng.normal(0.0, 0.01, 3), width=t.width * 0.9)
            for t in truth.treads
        ),
        landing=truth.landing,
    )
    nothing = StairModel(treads=())  # nothing matched: every [mean, std] is NaN
    return truth, (truth, shifted, nothing)


def test_report_errors_are_what_the_old_cleaner_gave():
    truth, models = _models()
    for model in models:
        report = MissionReport()
        report.score(model, truth)
        expected = _clean_errors_reference(stair_errors(model, truth))
        assert report.stair_errors == expected
        assert json.dumps(report.stair_errors, allow_nan=False)  # strict JSON
    report = MissionReport()
    report.score(models[2], truth)
    assert report.stair_errors["height_cm"] == [None, None]


def test_json_safe_walks_nested_structures():
    obj = {"a": [1.0, math.nan, (math.inf, -math.inf)], "b": {"c": 2, "d": None, "e": "x"}}
    assert json_safe(obj) == {"a": [1.0, None, [None, None]], "b": {"c": 2, "d": None, "e": "x"}}
    assert json_safe(np.float64(0.5)) == 0.5  # numpy floats are floats
    assert json_safe(float("nan")) is None
