"""Simulated stereo: SGBM depth accuracy on the staircase, camera model, blank views, config."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering

import math  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from models.errors import ConfigError  # noqa: E402
from models.scene import compile_scene, start_data  # noqa: E402
from models.staircase import StairSpec, ground_truth  # noqa: E402
from sim.stereo import (  # noqa: E402
    StereoConfig,
    StereoRig,
    depth_errors,
    disparity_to_depth,
    focal_length_px,
)


def _pair_xml(wall_material: str, distance: float) -> str:
    """Two cameras 0.1 m apart (right one along the camera's +x) facing a wall."""
    return f"""
    <mujoco>
      <visual><map znear="0.01" zfar="10"/><global offwidth="640" offheight="480"/></visual>
      <statistic extent="5" center="0 0 0"/>
      <asset>
        <texture name="speckle" type="2d" builtin="flat" mark="random" random="0.4"
                 rgb1="0.6 0.5 0.4" markrgb="0.1 0.1 0.1" width="512" height="512"/>
        <material name="textured" texture="speckle" texrepeat="4 4"/>
        <material name="blank" rgba="0.5 0.5 0.5 1" specular="0" shininess="0"/>
      </asset>
      <worldbody>
        <light pos="0 0 3" dir="0 0 -1" directional="true"/>
        <geom name="wall" type="box" size="4 4 0.01" pos="0 0 {-distance}"
              material="{wall_material}"/>
        <body name="rig">
          <camera name="stereo_left" pos="-0.05 0 0" fovy="60"/>
          <camera name="stereo_right" pos="0.05 0 0" fovy="60"/>
        </body>
      </worldbody>
    </mujoco>"""


def _capture(xml: str):
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with StereoRig(model) as rig:
        return rig.capture(data)


@pytest.fixture(scope="module")
def stairs_frame():
    model = compile_scene()
    data = start_data(model)
    with StereoRig(model) as rig:
        frame = rig.capture(data)
        rig.renderer.enable_segmentation_rendering()
        rig.renderer.update_scene(data, camera=rig.left_id)
        seg = rig.renderer.render()[..., 0].copy()  # geom id per pixel (objtype in [..., 1])
        rig.renderer.disable_segmentation_rendering()
    return model, frame, seg


def test_stereo_depth_accuracy_on_staircase(stairs_frame):
    """Within 3 m: median |Z - Z_gt| <= 2 cm on >= 70 % valid pixels (background masked)."""
    _, frame, _ = stairs_frame
    stats = depth_errors(frame, max_depth=3.0)
    assert stats["pixels"] > 0.5 * frame.depth.size
    assert stats["median_abs_error"] <= 0.02, stats
    assert stats["valid_fraction"] >= 0.70, stats
    assert set(frame.timings) == {"render", "sgbm", "total"}
    assert frame.left.shape == frame.right.shape == (480, 640, 3)
    assert frame.left.dtype == np.uint8


def test_ground_truth_depth_puts_floor_at_z0(stairs_frame):
    """Intrinsics + OpenCV camera pose: gt floor pixels back-project onto z = 0 (2 mm)."""
    model, frame, seg = stairs_frame
    cloud = frame.gt_cloud()
    floor = (seg == model.geom("floor").id).ravel() & cloud.valid
    assert floor.sum() > 10_000
    np.testing.assert_allclose(cloud.points[floor, 2], 0.0, atol=2e-3)
    # Stereo cloud agrees with the gt cloud where both exist (median point distance < 2 cm).
    stereo = frame.to_cloud()
    both = stereo.valid & cloud.valid
    d = np.linalg.norm(stereo.points[both] - cloud.points[both], axis=1)
    assert np.median(d) < 0.02
    assert stereo.shape == (480, 640)
    np.testing.assert_array_equal(stereo.T_world_camera, frame.T_world_camera)


def _tread_pixels(frame, tread, tol: float = 0.003, margin: float = 0.03) -> np.ndarray:
    """Left-image pixels whose rendered depth lands on ``tread`` (within ``tol`` [m] of
    its height, ``margin`` [m] inside its outline), (H, W) bool."""
    pts = frame.gt_cloud().points
    on = np.isfinite(pts[:, 2]) & (np.abs(pts[:, 2] - tread.height) < tol)
    idx = np.flatnonzero(on)
    inside = [tread.contains_xy(pts[i], margin) for i in idx]
    mask = np.zeros(len(pts), dtype=bool)
    mask[idx[np.asarray(inside, dtype=bool)]] = True
    return mask.reshape(frame.gt_depth.shape)


def test_tread_disparity_is_unbiased(stairs_frame):
    """Issue #6: on treads 0-4 (1.3-1.9 m) the median SGBM disparity error against the
    rendered depth is within 0.06 px (0.3-0.5 cm of depth; measured +0.01 to +0.04 px),
    and matching the images upside down gives the same disparities within 0.02 px (8-path
    aggregation; OpenCV's 5-path and 3-way modes measured -0.09 to -0.37 px here and the
    opposite sign flipped)."""
    model, frame, _ = stairs_frame
    truth = ground_truth(StairSpec())
    f, b = frame.intrinsics[0], frame.baseline
    with StereoRig(model) as rig:
        flipped = rig.disparity(frame.left[::-1].copy(), frame.right[::-1].copy())[::-1]
    for tread in truth.treads[:5]:
        pix = _tread_pixels(frame, tread) & np.isfinite(frame.disparity) & np.isfinite(flipped)
        assert pix.sum() > 2000, (tread.index, pix.sum())
        true = f * b / frame.gt_depth[pix]
        bias = float(np.median(frame.disparity[pix] - true))
        bias_flipped = float(np.median(flipped[pix] - true))
        np.testing.assert_allclose(bias, 0.0, atol=0.06, err_msg=f"tread {tread.index}")
        np.testing.assert_allclose(bias_flipped, bias, atol=0.02, err_msg=f"tread {tread.index}")


def test_camera_model_matches_model():
    f = focal_length_px(480, 60.0)
    np.testing.assert_allclose(f, 240.0 / math.tan(math.radians(30.0)), rtol=1e-12)
    d = np.array([[10.0, 0.0, np.nan, -1.0]])
    np.testing.assert_allclose(disparity_to_depth(d, f, 0.1), [[f * 0.1 / 10, *[np.nan] * 3]])


def test_textured_wall_depth():
    """A fronto-parallel textured wall at 1.5 m: stereo depth within 1 cm (median)."""
    frame = _capture(_pair_xml("textured", 1.5))
    np.testing.assert_allclose(np.nanmedian(frame.gt_depth), 1.5 - 0.01, atol=1e-3)
    stats = depth_errors(frame, max_depth=3.0)
    assert stats["valid_fraction"] > 0.8, stats
    assert stats["median_abs_error"] < 0.01, stats
    np.testing.assert_allclose(frame.baseline, 0.1, atol=1e-12)
    # The wall at 1.5 m has disparity f B / Z = 27.7 px: the left strip whose match would
    # lie outside the right view (u < d + block / 2) has no depth, the next columns do.
    d = frame.intrinsics[0] * frame.baseline / 1.49
    strip = int(np.floor(d + StereoConfig().block_size // 2)) - 1
    assert np.isnan(frame.disparity[:, :strip]).all()
    assert np.isfinite(frame.disparity[:, strip + 3 : strip + 13]).mean() > 0.9


def test_blank_view_is_handled():
    """A textureless wall: SGBM finds (almost) nothing, without crashing.

    The material has no specular term: a specular highlight alone gives SGBM enough
    shading gradient to match 99 % of the pixels (5 mm error), so it is not blank.
    """
    frame = _capture(_pair_xml("blank", 1.5))
    stats = depth_errors(frame, max_depth=3.0)
    assert stats["pixels"] == frame.depth.size
    assert stats["valid_fraction"] < 0.10, stats
    cloud = frame.to_cloud()
    assert cloud.valid.mean() < 0.10


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"num_disparities": 100}, "stereo.num_disparities"),
        ({"num_disparities": 0}, "stereo.num_disparities"),
        ({"block_size": 4}, "stereo.block_size"),
        ({"p1": 600, "p2": 600}, "stereo.p2"),
        ({"width": 0}, "stereo.width"),
        ({"mode": "fast"}, "stereo.mode"),
        ({"max_depth": -1.0}, "stereo.max_depth"),
        ({"uniqueness_ratio": 1.5}, "stereo.uniqueness_ratio"),
        ({"scan_views_deg": ()}, "stereo.scan_views_deg"),
        ({"scan_views_deg": ((0.0, 0.0), (90.0, 0.0))}, "stereo.scan_views_deg"),
        ({"scan_views_deg": ((0.0, 45.0),)}, "stereo.scan_views_deg"),
        ({"scan_views_deg": ((0.0,),)}, "stereo.scan_views_deg"),
        ({"scan_views_deg": [(0.0, 0.0)]}, "stereo.scan_views_deg"),
        ({"turn_s": 0.0}, "stereo.turn_s"),
        ({"hold_s": -1.0}, "stereo.hold_s"),
        ({"merge_half_angle_deg": 89.0}, "stereo.merge_half_angle_deg"),
    ],
)
def test_bad_config_raises(kwargs, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")) as info:
        StereoConfig(**kwargs)
    assert info.value.field == field


def test_bad_rig_raises():
    model = mujoco.MjModel.from_xml_string(_pair_xml("blank", 1.0))
    with pytest.raises(ConfigError, match=r"stereo\.left_camera"):
        StereoRig(model, StereoConfig(left_camera="nope"))
    with pytest.raises(ConfigError, match=r"stereo\.width"):
        StereoRig(model, StereoConfig(width=1280, height=960))
    swapped = StereoConfig(left_camera="stereo_right", right_camera="stereo_left")
    with pytest.raises(ConfigError, match=r"stereo\.right_camera"):
        StereoRig(model, swapped)
