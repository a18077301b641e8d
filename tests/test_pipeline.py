"""perception.pipeline: the per-sensor segmenter choice (method "auto")."""

import pytest

from models.errors import ConfigError
from perception.depth_filter import STEREO_METHOD, stereo_segmenter_config
from perception.pipeline import (
    LIDAR_SCANLINE,
    PerceptionConfig,
    resolve_method,
    segmenter_for,
)


def test_auto_resolves_per_sensor():
    assert resolve_method("lidar") == "scanline"
    assert resolve_method("stereo") == STEREO_METHOD == "ncuts"
    assert resolve_method("stereo", "two_point") == "two_point"  # explicit: every sensor
    assert resolve_method("lidar", "ransac") == "ransac"


def test_segmenter_for_lidar_and_stereo():
    lidar = segmenter_for("lidar")
    assert (lidar.method, lidar.config, lidar.depth_filter) == ("scanline", LIDAR_SCANLINE, False)
    assert segmenter_for("lidar", "ncuts").config is None  # the method's defaults
    stereo = segmenter_for("stereo")
    assert stereo.method == "ncuts" and stereo.depth_filter
    assert stereo.config == stereo_segmenter_config("ncuts")
    st_scan = segmenter_for("stereo", "scanline")
    assert st_scan.depth_filter and st_scan.config == stereo_segmenter_config("scanline")
    assert segmenter_for("stereo", "two_point").config is None


def test_perception_config_default_is_auto():
    cfg = PerceptionConfig()
    assert cfg.method == "auto"
    assert cfg.method_for("lidar") == "scanline" and cfg.method_for("stereo") == "ncuts"
    assert cfg.segmenter_config() == LIDAR_SCANLINE  # lidar unless told otherwise
    explicit = PerceptionConfig(method="two_point")
    assert explicit.method_for("stereo") == "two_point" and explicit.segmenter_config() is None
    with pytest.raises(ConfigError, match="perception.method"):
        PerceptionConfig(method="scan_line")


def test_stereo_override_alone_runs_ncuts():
    from sim.config import load_config

    cfg = load_config(None, ["perception.sensor=stereo"])
    assert cfg.perception.method_for(cfg.perception.sensor) == "ncuts"
    cfg = load_config(None, ["perception.sensor=stereo", "perception.method=scanline"])
    assert cfg.perception.method_for("stereo") == "scanline"


def test_label_names_the_resolved_methods():
    assert PerceptionConfig().label() == "lidar/scanline"
    assert PerceptionConfig(sensor="stereo").label() == "stereo/ncuts"
    assert PerceptionConfig(sensor="both").label() == "both/scanline+ncuts"
    assert PerceptionConfig(sensor="both", method="two_point").label() == "both/two_point+two_point"
    assert PerceptionConfig(sensor="ground_truth").label() == "ground_truth"


def test_auto_walking_line_is_resolved_per_sensor():
    from perception.stairs import StairConfig

    pcfg = PerceptionConfig()
    assert pcfg.stairs.walking_line == "auto"
    assert pcfg.stairs_for("lidar").walking_line == "extents"
    assert pcfg.stairs_for("stereo").walking_line == "midpoints"
    fixed = PerceptionConfig(stairs=StairConfig(walking_line="midpoints"))
    assert fixed.stairs_for("lidar") is fixed.stairs
