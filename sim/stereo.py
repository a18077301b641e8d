"""Simulated stereo pair on the G1's torso: MuJoCo renders, OpenCV SGBM depth, ground truth.

The cameras ``stereo_left`` / ``stereo_right`` (``models.robot``: baseline 0.10 m, fovy 60 deg,
tilted 40 deg down) share one orientation and are displaced along the camera x axis, so
the rendered pair is already rectified. Left and right RGB images are rendered with
:class:`mujoco.Renderer` (headless: set ``MUJOCO_GL=egl`` before importing mujoco), the
disparity is computed by semi-global matching (Hirschmüller 2008, "Stereo Processing by
Semiglobal Matching and Mutual Information", IEEE TPAMI 30(2), Sec. 3; OpenCV's
``StereoSGBM``) and converted to planar depth

    Z = f B / d,   f = 0.5 H / tan(fovy / 2)  [px],

with principal point at the image centre ``((W - 1) / 2, (H - 1) / 2)`` (pixel centres at
integer coordinates, OpenCV convention). Ground-truth planar depth is the linearised depth
buffer of the left camera; the background renders at the far plane (``zfar * extent``,
60 m for the default scene) and is masked to NaN.

SGBM settings: full 8-path aggregation (OpenCV ``MODE_HH``; Hirschmüller 2008, Sec. 3.1,
asks for at least 8 paths), smoothness penalties ``P1 = 8 * blockSize^2`` and
``P2 = 32 * blockSize^2`` for disparity changes of 1 and > 1 px between neighbours (OpenCV's
suggestion for 1-channel input: matching runs on grayscale), block 5 px, uniqueness ratio
10 %, speckle window 100 px with range 2, left-right check 1 px, 112 disparities (depths
down to 0.37 m: the robot's hands at the image bottom are at ~0.42 m). The images are
padded on the left by ``num_disparities`` columns before matching (``pad_left``) so the
left border strip, which SGBM cannot match, lies in the padding; matches whose block then
reaches into the padding (``u - d - blockSize / 2 < 0``: the point is outside the right
view) are dropped, since they were made against the replicated border column.

Why these two choices (measured against the rendered depth, start pose, issue #6): OpenCV's
single-pass modes (``sgbm``: 5 paths, ``3way``) aggregate only paths coming from above and
the sides. On a tread or the floor the disparity grows row by row downwards, so paths from
above pull it towards the smaller disparities of the rows above: ``3way`` gave -0.09 to
-0.16 px on treads 0-5 (depth 0.5-1.0 cm too far at 1.3-2 m), ``sgbm`` -0.26 to -0.37 px,
and both change sign when the images are flipped upside down; ``hh`` gives +0.02 to
+0.04 px and is flip-invariant. The camera model is not the cause: SGBM on a right image
synthesised from the left one with the rendered right depth and ``Z = f B / d`` shows the
same bias. With the 3-channel penalties (3x larger) the strong smoothing rounds the
creases into a ramp across each tread (its front 3-9 mm low, its back 8-14 mm high,
normals tilted 1-3 deg forward, which the support-plane registration then turned into a
scan tilt); with the 1-channel ones the treads are flat within ~2-4 mm except the last
few cm at the crease. Cost: ~250 ms CPU per 640 x 480 frame for ``hh`` against ~85 ms for
``3way`` (``time.process_time``, median of 3); disparity error 1.4826 MAD 0.17 px against
0.26 px.

Sensor fault (``blank_view``, off by default): one view is replaced by a uniform grey
image before matching (a covered, failed or fully saturated camera, or a scene without
texture), so SGBM finds almost no unique matches and the depth map is nearly all NaN.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import cv2
import mujoco
import numpy as np

from models.errors import ConfigError
from models.validate import check_integer, check_range
from perception.cloud import PointCloud
from perception.range_image import depth_to_cloud

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
}
_BACKGROUND_FRACTION = 0.999  # gt depth >= this fraction of the far plane is background [-]


@dataclass(frozen=True, kw_only=True)
class StereoConfig:
    """Image size, cameras and SGBM parameters of the simulated stereo pair."""

    width: int = 640
    """Image width [px]."""
    height: int = 480
    """Image height [px]."""
    left_camera: str = "stereo_left"
    """MuJoCo camera of the left (reference) image."""
    right_camera: str = "stereo_right"
    """MuJoCo camera of the right image."""
    min_disparity: int = 0
    """Smallest disparity searched [px]."""
    num_disparities: int = 112
    """Disparity search range, a positive multiple of 16 [px]."""
    block_size: int = 5
    """Matching block size, odd, in [1, 11] [px]."""
    p1: int = 8 * 5**2
    """SGBM penalty for disparity changes of 1 px between neighbours (OpenCV's 8 cn b^2
    for cn = 1 channel, block b = 5)."""
    p2: int = 32 * 5**2
    """SGBM penalty for larger disparity changes; must exceed ``p1``."""
    uniqueness_ratio: int = 10
    """Best match must beat the second best by this margin [%]."""
    speckle_window_size: int = 100
    """Largest disparity blob treated as a speckle and removed [px]; 0 disables."""
    speckle_range: int = 2
    """Disparity variation within a connected blob [px]."""
    disp12_max_diff: int = 1
    """Left-right consistency tolerance [px]; -1 disables the check."""
    mode: Literal["sgbm", "hh", "3way"] = "hh"
    """OpenCV SGBM variant: ``hh`` aggregates 8 paths (two passes); ``sgbm`` (5 paths) and
    ``3way`` use only paths from above and the sides, which biases the disparity of
    ground-like surfaces low by 0.1-0.4 px (module docstring)."""
    pad_left: bool = True
    """Pad the images on the left so the border strip of width num_disparities is matched."""
    max_depth: float = 10.0
    """Stereo depths beyond this are dropped (disparity < 4.2 px at the default) [m]."""
    blank_view: Literal["none", "left", "right"] = "none"
    """Fault model: replace this view by a uniform grey (128) image before matching."""
    scan_views_deg: tuple[tuple[float, float], ...] = (
        (25.0, 0.0),
        (-25.0, 0.0),
        (0.0, 25.0),
        (0.0, 0.0),
    )
    """Trunk (yaw, pitch) at which one scan captures a frame, in order: yaw relative to the
    feet (positive: left), pitch forward / down from level; the last is the reference view
    of the merged image (:func:`sim.scanning.look_around`; ``((0.0, 0.0),)``: one frame, no
    turning) [deg]. Measured (seed 0, both turn directions of the default spiral): with
    a 25 deg pitched view both reach the top; with 20 deg the right-turning one falls on
    the last leg (the tread in front of the feet 4.4 deg off in yaw), with 30 deg the
    left-turning one on the tread 5-7 leg (tread 7 6.6 cm off)."""
    turn_s: float = 0.6
    """Duration of one trunk turn between two views [s]."""
    hold_s: float = 0.3
    """Time the trunk is held at a view's yaw before the capture [s]."""
    merge_half_angle_deg: float = 65.0
    """Largest angle of the merged image's border from the reference view's axis [deg]."""

    def __post_init__(self):
        check_integer("stereo.width", self.width, 16, 4096)
        check_integer("stereo.height", self.height, 16, 4096)
        for name in ("left_camera", "right_camera"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ConfigError(f"stereo.{name}", getattr(self, name), "a camera name")
        check_integer("stereo.min_disparity", self.min_disparity, -256, 256)
        check_integer("stereo.num_disparities", self.num_disparities, 16, 1024)
        if self.num_disparities % 16:
            raise ConfigError("stereo.num_disparities", self.num_disparities, "a multiple of 16")
        check_integer("stereo.block_size", self.block_size, 1, 11)
        if self.block_size % 2 == 0:
            raise ConfigError("stereo.block_size", self.block_size, "odd")
        check_integer("stereo.p1", self.p1, 0, 10**6)
        check_integer("stereo.p2", self.p2, self.p1 + 1, 10**6)
        check_integer("stereo.uniqueness_ratio", self.uniqueness_ratio, 0, 100)
        check_integer("stereo.speckle_window_size", self.speckle_window_size, 0, 10**5)
        check_integer("stereo.speckle_range", self.speckle_range, 0, 256)
        check_integer("stereo.disp12_max_diff", self.disp12_max_diff, -1, 256)
        if self.mode not in _MODES:
            raise ConfigError("stereo.mode", self.mode, f"one of {sorted(_MODES)}")
        if not isinstance(self.pad_left, bool):
            raise ConfigError("stereo.pad_left", self.pad_left, "a bool")
        check_range("stereo.max_depth", self.max_depth, 0, math.inf, lo_open=True, unit="m")
        if self.blank_view not in ("none", "left", "right"):
            raise ConfigError("stereo.blank_view", self.blank_view, "'none', 'left' or 'right'")
        views = self.scan_views_deg

        def _num(x, lo, hi):
            return isinstance(x, (int, float)) and not isinstance(x, bool) and lo <= x <= hi

        if (
            not isinstance(views, tuple)
            or not views
            or not all(
                isinstance(v, tuple) and len(v) == 2 and _num(v[0], -60, 60) and _num(v[1], -10, 30)
                for v in views
            )
        ):
            raise ConfigError(
                "stereo.scan_views_deg",
                views,
                "a non-empty tuple of (yaw in [-60, 60], pitch in [-10, 30]) deg pairs",
            )
        for name, lo, hi in (("turn_s", 0.05, 5.0), ("hold_s", 0.0, 5.0)):
            check_range(f"stereo.{name}", getattr(self, name), lo, hi, unit="s")
        check_range("stereo.merge_half_angle_deg", self.merge_half_angle_deg, 30, 80, unit="deg")


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """One stereo capture; images are row 0 = top, NaN marks pixels without depth."""

    left: np.ndarray
    """Left RGB image, (H, W, 3) uint8."""
    right: np.ndarray
    """Right RGB image, (H, W, 3) uint8."""
    disparity: np.ndarray
    """Left-image disparity, (H, W) float32 [px]; NaN where SGBM found no match."""
    depth: np.ndarray
    """Stereo planar depth Z = f B / d, (H, W) float64 [m]; NaN where invalid."""
    gt_depth: np.ndarray
    """Rendered planar depth of the left camera, (H, W) float64 [m]; NaN for background."""
    intrinsics: tuple[float, float, float, float]
    """(fx, fy, cx, cy) of both cameras [px]."""
    baseline: float
    """Distance between the camera centres [m]."""
    T_world_camera: np.ndarray
    """Left camera pose, 4x4 (OpenCV frame: z forward, x right, y down)."""
    timings: dict = field(default_factory=dict)
    """Wall-clock seconds: ``render`` (3 renders), ``sgbm``, ``total``."""

    def to_cloud(self, *, max_depth: float | None = None) -> PointCloud:
        """Organized world-frame cloud of the stereo depth (NaN rows where invalid)."""
        return depth_to_cloud(self.depth, self.intrinsics, self.T_world_camera, max_depth)

    def gt_cloud(self, *, max_depth: float | None = None) -> PointCloud:
        """Organized world-frame cloud of the ground-truth depth."""
        return depth_to_cloud(self.gt_depth, self.intrinsics, self.T_world_camera, max_depth)


def focal_length_px(height: int, fovy_deg: float) -> float:
    """Pinhole focal length of a MuJoCo camera: ``0.5 H / tan(fovy / 2)`` [px]."""
    return 0.5 * height / math.tan(math.radians(fovy_deg) / 2)


def disparity_to_depth(disparity: np.ndarray, focal_px: float, baseline: float) -> np.ndarray:
    """Planar depth ``Z = f B / d`` [m]; NaN where the disparity is NaN or not positive."""
    d = np.asarray(disparity, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, focal_px * baseline / d, np.nan)


def mujoco_to_opencv_camera(pos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """4x4 T_world_camera in OpenCV axes from a MuJoCo camera (looks along -z, y up)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat, float).reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = pos
    return T


class StereoRig:
    """Renders the model's stereo pair and computes SGBM depth.

    Args:
        model: Model with the two cameras of ``config``.
        config: Image and matcher settings.

    Raises:
        ConfigError: Unknown camera, an image larger than the model's offscreen buffer, or
            cameras that do not form a rectified pair (different fovy or orientation).
    """

    def __init__(self, model: mujoco.MjModel, config: StereoConfig | None = None):
        self.model = model
        self.config = config = config or StereoConfig()
        ids = []
        for name in ("left_camera", "right_camera"):
            cam = getattr(config, name)
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam)
            if cid < 0:
                names = [model.camera(i).name for i in range(model.ncam)]
                raise ConfigError(f"stereo.{name}", cam, f"one of the model's cameras {names}")
            ids.append(cid)
        self.left_id, self.right_id = ids
        gl = model.vis.global_
        if config.width > gl.offwidth or config.height > gl.offheight:
            raise ConfigError(
                "stereo.width",
                (config.width, config.height),
                f"at most the model's offscreen size {gl.offwidth}x{gl.offheight}",
            )
        fovy = model.cam_fovy[ids]
        same_body = model.cam_bodyid[ids[0]] == model.cam_bodyid[ids[1]]
        same_rot = np.allclose(model.cam_quat[ids[0]], model.cam_quat[ids[1]], atol=1e-9)
        if not (same_body and same_rot and abs(fovy[0] - fovy[1]) < 1e-9):
            raise ConfigError(
                "stereo.right_camera", config.right_camera, "rectified with the left camera"
            )
        # Right camera in the left camera's (MuJoCo) frame: must lie along +x.
        R_body_cam = np.zeros(9)
        mujoco.mju_quat2Mat(R_body_cam, model.cam_quat[ids[0]])
        offset = R_body_cam.reshape(3, 3).T @ (model.cam_pos[ids[1]] - model.cam_pos[ids[0]])
        self.baseline = float(np.linalg.norm(offset))
        if offset[0] <= 0 or abs(offset[0] - self.baseline) > 1e-9:
            raise ConfigError(
                "stereo.right_camera", config.right_camera, "displaced along the left camera's x"
            )
        self.fovy_deg = float(fovy[0])
        f = focal_length_px(config.height, self.fovy_deg)
        self.intrinsics = (f, f, (config.width - 1) / 2, (config.height - 1) / 2)
        self.far = float(model.vis.map.zfar * model.stat.extent)
        self.renderer = mujoco.Renderer(model, config.height, config.width)
        c = config
        self.matcher = cv2.StereoSGBM_create(
            minDisparity=c.min_disparity,
            numDisparities=c.num_disparities,
            blockSize=c.block_size,
            P1=c.p1,
            P2=c.p2,
            disp12MaxDiff=c.disp12_max_diff,
            uniquenessRatio=c.uniqueness_ratio,
            speckleWindowSize=c.speckle_window_size,
            speckleRange=c.speckle_range,
            mode=_MODES[c.mode],
        )

    def close(self) -> None:
        """Free the renderer's GL context."""
        self.renderer.close()

    def __enter__(self) -> StereoRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _render(self, data: mujoco.MjData, camera: int, *, depth: bool = False) -> np.ndarray:
        r = self.renderer
        if depth:
            r.enable_depth_rendering()
        try:
            r.update_scene(data, camera=camera)
            return r.render().copy()
        finally:
            if depth:
                r.disable_depth_rendering()

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """SGBM disparity of the left image, (H, W) float32 [px], NaN where unmatched."""
        gl = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
        gr = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
        pad = self.config.num_disparities + self.config.min_disparity if self.config.pad_left else 0
        pad = max(pad, 0)
        if pad:
            gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
            gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        raw = self.matcher.compute(gl, gr)[:, pad:]
        disp = raw.astype(np.float32) / 16.0  # fixed point, 4 fractional bits
        disp[raw < (self.config.min_disparity * 16)] = np.nan  # unmatched: minDisparity - 1
        # A match whose block reaches into the left padding (u - d - block / 2 < 0) was
        # made against replicated border pixels: the right camera does not see that point.
        u = np.arange(disp.shape[1], dtype=np.float32)[None, :]
        with np.errstate(invalid="ignore"):
            disp[u - disp - self.config.block_size // 2 < 0] = np.nan
        return disp

    def capture(self, data: mujoco.MjData) -> StereoFrame:
        """Render both cameras at ``data``'s current kinematics and compute depth.

        Call after ``mj_forward`` / ``mj_step`` so ``data``'s poses are up to date.
        """
        t0 = time.perf_counter()
        left = self._render(data, self.left_id)
        right = self._render(data, self.right_id)
        gt = self._render(data, self.left_id, depth=True).astype(np.float64)
        t1 = time.perf_counter()
        gt[gt >= _BACKGROUND_FRACTION * self.far] = np.nan
        if self.config.blank_view == "left":
            left = np.full_like(left, 128)
        elif self.config.blank_view == "right":
            right = np.full_like(right, 128)
        disp = self.disparity(left, right)
        depth = disparity_to_depth(disp, self.intrinsics[0], self.baseline)
        depth[depth > self.config.max_depth] = np.nan
        t2 = time.perf_counter()
        T = mujoco_to_opencv_camera(data.cam_xpos[self.left_id], data.cam_xmat[self.left_id])
        return StereoFrame(
            left=left,
            right=right,
            disparity=disp,
            depth=depth,
            gt_depth=gt,
            intrinsics=self.intrinsics,
            baseline=self.baseline,
            T_world_camera=T,
            timings={"render": t1 - t0, "sgbm": t2 - t1, "total": time.perf_counter() - t0},
        )


def depth_errors(frame: StereoFrame, max_depth: float = 3.0) -> dict:
    """Stereo depth against ground truth on non-background pixels with gt depth <= max_depth.

    Returns:
        ``median_abs_error`` [m] over valid pixels, ``valid_fraction`` of the region, and
        ``pixels`` (region size).
    """
    region = np.isfinite(frame.gt_depth) & (frame.gt_depth <= max_depth)
    valid = region & np.isfinite(frame.depth)
    err = np.abs(frame.depth[valid] - frame.gt_depth[valid])
    return {
        "median_abs_error": float(np.median(err)) if err.size else math.nan,
        "valid_fraction": float(valid.sum() / max(region.sum(), 1)),
        "pixels": int(region.sum()),
    }


def benchmark(repeats: int = 5) -> dict:
    """Time stereo frames on the default scene from the start pose; prints the numbers.

    Returns:
        Median ``render``, ``sgbm`` and ``total`` seconds over ``repeats`` frames (after
        one warm-up frame), plus :func:`depth_errors` of the last frame.
    """
    from models.scene import compile_scene, start_data

    model = compile_scene()
    data = start_data(model)
    with StereoRig(model) as rig:
        rig.capture(data)
        frames = [rig.capture(data) for _ in range(repeats)]
    out = {k: float(np.median([f.timings[k] for f in frames])) for k in frames[0].timings}
    out.update(depth_errors(frames[-1]))
    print(
        f"stereo frame {rig.config.width}x{rig.config.height}: render (2 RGB + 1 depth) "
        f"{out['render'] * 1e3:.0f} ms, SGBM + depth {out['sgbm'] * 1e3:.0f} ms, total "
        f"{out['total'] * 1e3:.0f} ms (median of {repeats}); within 3 m: median |error| "
        f"{out['median_abs_error'] * 100:.2f} cm, valid {out['valid_fraction'] * 100:.1f} %"
    )
    return out


if __name__ == "__main__":
    benchmark()
