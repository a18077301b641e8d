"""Simulated nodding 2D lidar (Hokuyo URG-04LX on the G1's head): ray casting and sweeps.

A 2D laser scanner on a pitching mount sweeps its scan plane from near the horizon down
towards the feet, as on the laser-equipped Nao of Oßwald, Gutmann, Hornung and Bennewitz
(2011), "From 3D Point Clouds to Climbing Stairs: A Comparison of Plane Segmentation
Approaches for Humanoids" (Humanoids), data acquisition: the head tilts while the scanner
takes lines, each line is stored with the sensor pose at its time, and lines whose pitch
differs by less than 0.18 deg from the previously kept one are dropped
(:attr:`LidarConfig.min_pitch_step_deg`; the value as given in this project's brief, not
re-checked against the paper's text).

Sensor model (defaults: URG-04LX data sheet): 240 deg field of view, 0.33 deg angular step
(728 beams), 10 Hz scan rate, 0.02-5.6 m range, 1 mm resolution, accuracy 10 mm up to 1 m
and 1 % of the range beyond. A sweep from 0.05 to 1.2 rad at 0.08 rad/s lasts 14.4 s and
keeps ~141 lines of 728 beams, i.e. ~103k beams per sweep (the organized cloud's size, on
the order of 100k); on the default scene ~51k of them return (beams past +-90 deg point
backwards and up, side beams run out of range).

Every line is one :func:`mujoco.mj_multiRay` from the ``lidar`` site (its x-y plane is the
scan plane; beam angle ``a`` points along ``(cos a, sin a, 0)`` in the site frame) against
the world geoms only (``geomgroup`` keeps group 0, so the robot's own visual group 2 and
collision group 3 are invisible to the rays). The line is taken at the joint angle actually
reached at that instant (read from ``data``), on a scratch ``MjData`` so the caller's data is
untouched except ``ctrl`` of the ``lidar_pitch`` actuator. A line is instantaneous (the
0.1 s a real scan takes, during which the head turns by ~0.46 deg, is not modelled).

Noise (mixed pixels, Gaussian range noise, quantisation, grazing and random dropouts,
outliers) and pose error (encoder noise, head-pose bias) are modelled in
:mod:`sim.lidar_noise`; the settings (:class:`LidarConfig`, :class:`LidarNoiseConfig`) live
in :mod:`sim.lidar_config`. Both are re-exported here, so ``from sim.lidar import
LidarConfig, apply_range_noise`` keeps working.

Visibility, honestly: the lowest scan plane (1.2 rad) meets the floor ~0.5 m in front of the
lidar, so the floor right at the feet is never seen; the beams behind the head hit the floor
or nothing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from models.errors import ConfigError
from models.robot import GROUP_WORLD
from perception.cloud import PointCloud
from perception.range_image import line_pitch, sweep_to_range_image
from sim.lidar_config import LidarConfig, LidarNoiseConfig
from sim.lidar_noise import apply_range_noise, reported_poses

SITE = "lidar"
JOINT = "lidar_pitch"
ACTUATOR = "lidar_pitch"


@dataclass(frozen=True, eq=False)
class Sweep:
    """One nodding sweep: L scan lines of B beams, sorted by the pitch of the reported pose.

    Missing returns (out of range, dropped) are NaN in :attr:`ranges`.
    """

    ranges: np.ndarray
    """Measured (noisy) ranges, shape (L, B) [m]."""
    ranges_true: np.ndarray
    """Noise-free ranges from the true sensor pose, NaN where nothing is in range, (L, B) [m]."""
    beam_angles: np.ndarray
    """Beam angle in the scan plane, ascending, shape (B,) [rad]."""
    T_world_lidar_true: np.ndarray
    """True pose of the lidar site per line, shape (L, 4, 4)."""
    T_world_lidar: np.ndarray
    """Reported pose per line (with encoder and head-pose errors), shape (L, 4, 4)."""
    pitches: np.ndarray
    """Reported nodding angle per line (encoder reading), shape (L,) [rad]."""
    pitches_true: np.ndarray
    """True nodding angle per line, shape (L,) [rad]."""
    timestamps: np.ndarray
    """Simulated time of each line since the sweep started, shape (L,) [s]."""
    geom_ids: np.ndarray
    """Geom hit by each beam (-1 for none), shape (L, B)."""
    incidence_deg: np.ndarray
    """Angle between beam and hit surface normal, NaN where nothing is hit, (L, B) [deg]."""
    mixed: np.ndarray
    """True where the range is a mixed pixel, shape (L, B)."""
    qpos: np.ndarray
    """Model state (``data.qpos``) at each line, shape (L, nq)."""
    timings: dict = field(default_factory=dict)
    """Wall-clock seconds: ``raycast`` (all lines), ``noise``, ``total`` (incl. physics)."""

    def __len__(self) -> int:
        return len(self.pitches)

    def to_cloud(self, *, pose: str = "reported") -> PointCloud:
        """Organized world-frame cloud: rows = lines sorted by pitch, columns = beams.

        Built by :func:`perception.range_image.sweep_to_range_image`, which sorts rows by
        the pitch of the given poses: for ``"reported"`` that is this sweep's line order;
        for ``"true"`` it is the same unless pose noise swapped neighbouring lines.

        Args:
            pose: ``"reported"`` (what the robot believes) or ``"true"`` (ground truth).
        """
        if pose not in ("reported", "true"):
            raise ConfigError("pose", pose, "'reported' or 'true'")
        T = self.T_world_lidar if pose == "reported" else self.T_world_lidar_true
        r = self.ranges if pose == "reported" else self.ranges_true
        return sweep_to_range_image(r, T, self.beam_angles)


class LineCaster:
    """Casts one scan line from the ``lidar`` site of a model, world geoms only."""

    def __init__(self, model: mujoco.MjModel, config: LidarConfig):
        self.model = model
        self.config = config
        self.site = model.site(SITE).id
        self.beam_angles = config.beam_angles()
        a = self.beam_angles
        self.dirs_site = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
        self.geomgroup = np.zeros(6, np.uint8)
        self.geomgroup[GROUP_WORLD] = 1
        self.scratch = mujoco.MjData(model)
        B = len(a)
        self._geomid = np.zeros(B, np.int32)
        self._dist = np.zeros(B)
        self._normal = np.zeros(3 * B)

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """T_world_lidar (4x4) of ``data``'s current qpos (via the scratch data)."""
        s = self.scratch
        s.qpos[:] = data.qpos
        s.mocap_pos[:] = data.mocap_pos
        s.mocap_quat[:] = data.mocap_quat
        mujoco.mj_kinematics(self.model, s)
        T = np.eye(4)
        T[:3, :3] = s.site_xmat[self.site].reshape(3, 3)
        T[:3, 3] = s.site_xpos[self.site]
        return T

    def cast(self, T_world_lidar: np.ndarray):
        """Ranges (NaN outside [min_range, max_range]), geom ids and incidence [deg], (B,) each.

        Uses the scratch data's kinematics, so call :meth:`pose` first for the same state.
        """
        vec = (T_world_lidar[:3, :3] @ self.dirs_site.T).T
        mujoco.mj_multiRay(
            self.model,
            self.scratch,
            np.ascontiguousarray(T_world_lidar[:3, 3]),
            np.ascontiguousarray(vec).ravel(),
            self.geomgroup,
            1,
            -1,
            self._geomid,
            self._dist,
            self._normal,
            len(vec),
            self.config.max_range,
        )
        r = self._dist.copy()
        gid = self._geomid.copy()
        ok = (gid >= 0) & (r >= self.config.min_range) & (r <= self.config.max_range)
        r[~ok] = np.nan
        gid[~ok] = -1
        normal = self._normal.reshape(-1, 3)
        cos_inc = np.abs(np.einsum("ij,ij->i", normal, vec))
        inc = np.degrees(np.arccos(np.clip(cos_inc, 0.0, 1.0)))
        inc[~ok] = np.nan
        return r, gid, inc


def _keep_lines(pitches: np.ndarray, min_step: float) -> np.ndarray:
    """Indices of lines kept by the minimum-pitch-step rule (first line always kept)."""
    keep = [0]
    for k in range(1, len(pitches)):
        if abs(pitches[k] - pitches[keep[-1]]) >= min_step:
            keep.append(k)
    return np.array(keep, dtype=int)


def run_sweep(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    config: LidarConfig,
    rng: np.random.Generator,
    advance: Callable[[float], None],
) -> Sweep:
    """Nod the lidar from ``pitch_start`` to ``pitch_end`` and record one line per period.

    The ``lidar_pitch`` actuator is first commanded to the start pitch (waiting up to
    ``settle_time``), then along a ramp at ``nod_speed``; ``advance(control_dt)`` is called
    between command updates and must step the physics by that much simulated time (the
    caller keeps the robot balanced meanwhile). Every ``1 / scan_rate_hz`` a line is cast at
    the joint angle reached, until the joint is within ``settle_tol_deg`` of the end pitch
    (or ``settle_time`` after the ramp's end).

    Args:
        model: Scene with the G1's head lidar (site ``lidar``, joint/actuator ``lidar_pitch``).
        data: Its state; only ``ctrl`` of ``lidar_pitch`` is written here.
        config: Sensor and sweep settings.
        rng: Source of all noise.
        advance: ``advance(dt)`` steps the simulation by ``dt`` seconds.

    Returns:
        The sweep, lines sorted by reported pitch.
    """
    t_start = time.perf_counter()
    act = model.actuator(ACTUATOR).id
    qadr = model.jnt_qposadr[model.joint(JOINT).id]
    caster = LineCaster(model, config)
    mount = model.site_bodyid[caster.site]
    head = model.body_parentid[mount]
    tol = math.radians(config.settle_tol_deg)
    dt = config.control_dt
    steps_per_line = int(round(config.line_period / dt))

    data.ctrl[act] = config.pitch_start
    waited = 0.0
    while abs(data.qpos[qadr] - config.pitch_start) > tol and waited < config.settle_time:
        advance(dt)
        waited += dt

    t_ramp = (config.pitch_end - config.pitch_start) / config.nod_speed
    max_lines = int(math.ceil((t_ramp + config.settle_time) / config.line_period)) + 1
    lines = []
    t_cast = 0.0
    t = 0.0
    for _ in range(max_lines):
        t0 = time.perf_counter()
        T = caster.pose(data)
        r, gid, inc = caster.cast(T)
        T_head = np.eye(4)
        T_head[:3, :3] = caster.scratch.xmat[head].reshape(3, 3)
        T_head[:3, 3] = caster.scratch.xpos[head]
        t_cast += time.perf_counter() - t0
        lines.append((t, float(data.qpos[qadr]), T, T_head, r, gid, inc, data.qpos.copy()))
        if t >= t_ramp and abs(data.qpos[qadr] - config.pitch_end) <= tol:
            break
        for _ in range(steps_per_line):
            t += dt
            data.ctrl[act] = min(config.pitch_start + config.nod_speed * t, config.pitch_end)
            advance(dt)

    t0 = time.perf_counter()
    ts, q_true, T_true, T_head, r_true, gids, incs, qpos = (
        np.array(v) for v in zip(*lines, strict=True)
    )
    T_joint_lidar = np.eye(4)
    T_joint_lidar[:3, 3] = model.site_pos[caster.site]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.site_quat[caster.site])
    T_joint_lidar[:3, :3] = rot.reshape(3, 3)
    T_rep, dq = reported_poses(T_true, T_head, T_joint_lidar, config.noise, rng)
    q_rep = q_true + dq
    keep = _keep_lines(q_rep, math.radians(config.min_pitch_step_deg))
    order = keep[np.argsort(line_pitch(T_rep[keep]), kind="stable")]
    ranges, mixed = apply_range_noise(
        r_true[order],
        incs[order],
        config.noise,
        rng,
        range_limits=(config.min_range, config.max_range),
    )
    t_noise = time.perf_counter() - t0
    return Sweep(
        ranges=ranges,
        ranges_true=r_true[order],
        beam_angles=caster.beam_angles.copy(),
        T_world_lidar_true=T_true[order],
        T_world_lidar=T_rep[order],
        pitches=q_rep[order],
        pitches_true=q_true[order],
        timestamps=ts[order],
        geom_ids=gids[order],
        incidence_deg=incs[order],
        mixed=mixed,
        qpos=qpos[order],
        timings={
            "raycast": t_cast,
            "noise": t_noise,
            "total": time.perf_counter() - t_start,
            "lines_cast": len(lines),
        },
    )


def stepping_advance(model: mujoco.MjModel, data: mujoco.MjData) -> Callable[[float], None]:
    """An ``advance`` that only runs ``mj_step`` (no balance control): for sensor tests.

    With gravity off (``model.opt.gravity[:] = 0``) the robot floats in place while the
    head nods.
    """

    def advance(dt: float) -> None:
        for _ in range(max(1, int(round(dt / model.opt.timestep)))):
            mujoco.mj_step(model, data)

    return advance


def benchmark(seed: int = 0) -> dict:
    """Time one default sweep on the default scene (gravity off, base floating); prints it.

    Returns:
        The sweep's timings plus ``to_cloud`` [s], ``lines`` and ``points`` (valid returns).
    """
    from models.scene import compile_scene, start_data

    model = compile_scene()
    model.opt.gravity[:] = 0
    data = start_data(model)
    sweep = run_sweep(
        model, data, LidarConfig(), np.random.default_rng(seed), stepping_advance(model, data)
    )
    t0 = time.perf_counter()
    cloud = sweep.to_cloud()
    out = dict(sweep.timings)
    out["to_cloud"] = time.perf_counter() - t0
    out["lines"] = len(sweep)
    out["beams"] = sweep.ranges.size
    out["points"] = int(cloud.valid.sum())
    print(
        f"lidar sweep: {out['lines']} lines x {sweep.ranges.shape[1]} beams = {out['beams']} "
        f"beams, {out['points']} returns; raycast {out['raycast'] * 1e3:.1f} ms "
        f"({out['raycast'] / out['lines_cast'] * 1e3:.3f} ms/line), noise "
        f"{out['noise'] * 1e3:.1f} ms, to_cloud {out['to_cloud'] * 1e3:.1f} ms, total incl. "
        f"physics {out['total']:.2f} s"
    )
    return out


if __name__ == "__main__":
    benchmark()


__all__ = [
    "ACTUATOR",
    "JOINT",
    "SITE",
    "LidarConfig",
    "LidarNoiseConfig",
    "LineCaster",
    "Sweep",
    "apply_range_noise",
    "benchmark",
    "reported_poses",
    "run_sweep",
    "stepping_advance",
]
