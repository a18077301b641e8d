"""``stairclimb scan``: the run directory the sensor and perception issues define."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perception.io import read_cloud
from perception.planes import METHODS
from scripts.cli import main

FIELDS = ("height_cm", "width_cm", "depth_cm", "parallel_deg", "perpendicular_deg")


def _strict(text: str):
    def no_nan(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=no_nan)


@pytest.mark.slow  # one sweep, four stereo views and ten segmentations (~1 min on 2 cores)
def test_scan_writes_clouds_models_and_metrics_per_sensor_and_method(tmp_path):
    assert main(["scan", "--out", str(tmp_path)]) == 0
    for name in ("cloud_lidar.pcd", "cloud_stereo.ply", "range_image.png", "left.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    metrics = _strict((tmp_path / "metrics.json").read_text())
    assert set(metrics) == {f"{s}/{m}" for s in ("lidar", "stereo") for m in METHODS}
    for key, entry in metrics.items():
        for f in FIELDS:
            assert entry[f] is None or len(entry[f]) == 2, (key, f)
        assert entry["steps_found"] <= entry["steps_visible"] + entry["false_steps"], key
        assert entry["runtime_ms"] > 0, key
    lidar = metrics["lidar/scanline"]
    assert lidar["steps_found"] >= 4 and lidar["false_steps"] == 0, lidar
    assert lidar["height_cm"][0] < 1.0, lidar
    # RANSAC's known failure (planes slanted through the step edges): few steps at most.
    assert metrics["lidar/ransac"]["steps_found"] < lidar["steps_found"], metrics["lidar/ransac"]
    sensors = _strict((tmp_path / "sensors.json").read_text())
    merged = sensors["stereo"]["merged"]
    stereo, _ = read_cloud(tmp_path / "cloud_stereo.pcd")
    assert int(np.prod(merged["shape"])) == len(stereo.points)
    assert len(sensors["stereo"]["views"]) == len(sensors["config"]["stereo"]["scan_views_deg"])
    model = _strict((tmp_path / "stair_model.json").read_text())
    assert len(model["treads"]) >= 4


def _synthetic_lidar():
    from perception.synthetic import nodding_lidar_scan, straight_stairs

    return nodding_lidar_scan(
        straight_stairs(num_steps=4), pitches_deg=np.arange(20.0, 60.0, 2.0), step_deg=1.0
    )


def test_scan_perceives_on_the_mission_path_with_the_old_results():
    """scan.py goes through sim.scan_perception.perceive_scan: the same result as its former
    direct perceive() call (the config's stairs and outlines, no registration, no filter)."""
    from perception.pipeline import perceive
    from scripts.scan import _perceive_one
    from sim.config import load_config

    config = load_config(None, [])
    cloud = _synthetic_lidar()
    for method in ("ransac", "line_region"):
        res = _perceive_one(config, "lidar", cloud, method)
        ref = perceive(
            cloud,
            sensor="lidar",
            method=method,
            stairs=config.perception.stairs,
            outline_quantile=config.perception.outline_quantile,
        )
        assert res.source == ref.source == f"lidar/{method}"
        assert res.reason == ref.reason and res.registration is None
        assert (res.model is None) == (ref.model is None), method
        if ref.model is not None:
            assert res.model.to_dict() == ref.model.to_dict(), method  # exact: same path
        assert [p.to_dict() for p in res.segmentation.planes] == [
            p.to_dict() for p in ref.segmentation.planes
        ]


def test_scan_passes_the_configs_scanline_thresholds(monkeypatch):
    """``--set perception.scanline.*`` reaches the lidar's scan-line segmenter in ``scan``
    (the mission's path; the former direct call used the built-in thresholds)."""
    import perception.pipeline
    from perception.planes.base import Segmentation
    from scripts.scan import _perceive_one
    from sim.config import load_config

    seen = []

    def spy(name):
        def segment(cloud, config=None):
            seen.append((name, config))
            return Segmentation(planes=[], labels=np.full(len(cloud.points), -1), method=name)

        return segment

    monkeypatch.setattr(perception.pipeline, "get_segmenter", spy)
    config = load_config(None, ["perception.scanline.run_length=9"])
    res = _perceive_one(config, "lidar", _synthetic_lidar(), "scanline")
    assert res.model is None
    assert seen[0][0] == "scanline" and seen[0][1].run_length == 9
