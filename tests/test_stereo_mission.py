"""Stereo perception in the loop: the start frame's stair model, a look-around scan, and
the stereo mission.

The headline stereo test (the issue's "the same with stereo"): the mission with
``perception.sensor=stereo`` climbs the default 10-step spiral from perceived stereo models
only. Each scan turns the trunk to (yaw, pitch) = (25, 0), (-25, 0), (0, 25) and (0, 0) deg
and merges the four SGBM frames
(:func:`sim.scanning.look_around`, :func:`perception.depth_filter.merge_views`); the depth
goes through :mod:`perception.depth_filter` (block median, range cut, z^2 noise model) and
normalized cuts, the stereo method.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering


import numpy as np  # noqa: E402
import pytest  # noqa: E402

from models.errors import ConfigError  # noqa: E402
from models.scene import compile_scene, start_data  # noqa: E402
from models.staircase import ground_truth  # noqa: E402
from perception.depth_filter import STEREO_METHOD  # noqa: E402
from perception.metrics import stair_errors  # noqa: E402
from perception.pipeline import perceive  # noqa: E402
from sim.config import load_config  # noqa: E402
from sim.controller import WholeBodyController  # noqa: E402
from sim.mission import run_mission  # noqa: E402
from sim.scanning import stand_and_scan  # noqa: E402
from sim.stereo import StereoRig  # noqa: E402
from sim.world import World  # noqa: E402


def test_start_frame_gives_the_first_treads():
    """From the start pose, one SGBM frame gives the first treads within 2 cm in height."""
    model = compile_scene()
    data = start_data(model)
    with StereoRig(model) as rig:
        frame = rig.capture(data)
    cloud = frame.to_cloud()
    res = perceive(cloud, sensor="stereo", method=STEREO_METHOD)
    assert res.model is not None, res.reason
    assert res.segmentation.labels.shape == (len(cloud),)
    truth = ground_truth(load_config(None, []).scene_spec.stairs)
    err = stair_errors(res.model, truth)
    assert err["steps_found"] >= 4, err
    assert err["false_steps"] == 0, err
    # Mean height error of the matched treads below 2 cm (Table I scale).
    assert err["height_cm"][0] < 2.0, err


@pytest.mark.slow  # 3.9 s simulated with the whole-body QP, 4 frames: ~25-45 s on 2 cores
def test_look_around_scan_keeps_the_feet_and_widens_the_view():
    """One scan with the default trunk views: four frames, the feet stay put, the robot
    stays upright and faces along its feet again, and the merged image is wider and taller
    than one frame and gives the first treads."""
    config = load_config(None, ["perception.sensor=stereo"])
    world = World(config.scene_spec, fall=config.fall)
    controller = WholeBodyController(world.model, config.climb.controller)
    feet0 = np.stack([world.T_world_foot(s) for s in ("left", "right")])
    with StereoRig(world.model, config.stereo) as rig:
        scan = stand_and_scan(
            world, controller, lidar=None, stereo=rig, rng=np.random.default_rng(0)
        )
    assert world.failure() is None
    assert len(scan.stereo_views) == len(config.stereo.scan_views_deg) == 4
    feet1 = np.stack([world.T_world_foot(s) for s in ("left", "right")])
    # Soles slide < 1 cm while the trunk turns by +-25 deg and pitches by 25 deg.
    np.testing.assert_allclose(feet1[:, :3, 3], feet0[:, :3, 3], atol=0.01)
    # Each view's optical axis is turned from the reference (last) one as asked, within
    # 2 deg: yaw about world z, and the 40 deg rig tilt plus the trunk pitch.
    axes = [f.T_world_camera[:3, 2] for f in scan.stereo_views]
    yaws = [np.degrees(np.arctan2(a[1], a[0])) for a in axes]
    tilts = [np.degrees(np.arcsin(-a[2])) for a in axes]
    np.testing.assert_allclose(
        [yaws[0] - yaws[3], yaws[1] - yaws[3], tilts[2] - tilts[3]], [25.0, -25.0, 25.0], atol=2.0
    )
    cloud = scan.clouds["stereo"]
    assert cloud.shape[1] > 2 * config.stereo.width, cloud.shape
    assert cloud.shape[0] > 1.5 * config.stereo.height, cloud.shape
    np.testing.assert_allclose(cloud.T_world_camera, scan.stereo.T_world_camera)
    truth = ground_truth(config.scene_spec.stairs)
    merged = perceive(cloud, sensor="stereo", method=STEREO_METHOD)
    assert merged.model is not None, merged.reason
    err_m = stair_errors(merged.model, truth)
    # One frame gives >= 4 treads from here (test above); the merged image 6 (measured).
    assert err_m["steps_found"] >= 5, err_m
    assert err_m["false_steps"] == 0, err_m
    assert err_m["height_cm"][0] < 2.0, err_m


@pytest.mark.slow  # one mission, ~3-5 min on 2 cores (3 renders + SGBM per scan)
def test_stereo_mission_reaches_the_top():
    try:
        config = load_config(
            None, ["perception.sensor=stereo", f"perception.method={STEREO_METHOD}"]
        )
    except ConfigError as e:  # pragma: no cover - config layout changed
        pytest.fail(str(e))
    report = run_mission(config)
    assert len(report.scans) >= 3, report.scans
    assert all(s["source"] == f"stereo/{STEREO_METHOD}" for s in report.scans)
    # Perception time per scan is reported (report.json "perception_ms"; 3-5 s for the
    # merged ~755 x 1454 image with one other job on the 2 cores), not asserted here.
    assert all(s["perception_ms"] > 0 for s in report.scans)
    assert not report.fell, report.reason
    assert report.reached_top, report.reason
    assert report.treads_reached == report.num_treads
    err = report.stair_errors
    assert err["false_steps"] == 0, err
    # Against Table I's scan-line row (Oßwald et al. 2011): all five rows below it. Height
    # was 0.425 cm (equal to the paper's 0.42) with the 3-way SGBM mode (commit 2918488);
    # with 8-path aggregation and the 1-channel penalties (sim.stereo, issue #6) 0.12 cm
    # measured (seed 0; right-turning spiral 0.16 cm), so the bound is 0.25 cm.
    for key, paper in (
        ("width_cm", 3.40),
        ("depth_cm", 1.17),
        ("parallel_deg", 2.22),
        ("perpendicular_deg", 4.97),
    ):
        assert err[key][0] < paper, (key, err)
    assert err["height_cm"][0] < 0.25, err
