"""Range and pose error model of the simulated nodding lidar (see :mod:`sim.lidar`).

Noise (:class:`sim.lidar_config.LidarNoiseConfig`, each part off-able by setting it to zero),
applied by :func:`apply_range_noise` to the noise-free ranges in this order, all randomness
from the caller's ``numpy.random.Generator``:

1. mixed pixels: where two neighbouring beams of a line differ by more than
   ``mixed_pixel_jump`` the farther one (whose footprint straddles the edge) returns, with
   probability ``mixed_pixel_prob``, a range uniformly between foreground and background;
2. Gaussian range noise with ``sigma(r) = max(range_sigma_near, range_sigma_rel * r)``;
3. quantisation to ``quantum`` (1 mm);
4. grazing dropouts: no return when the angle between the beam and the hit surface's normal
   exceeds ``max_incidence_deg`` (the normal is ``mj_multiRay``'s ``normal`` output, filled
   in the same call as the distances; MuJoCo >= 3.5);
5. random dropouts with probability ``dropout_prob``;
6. outliers: with probability ``outlier_prob`` a beam (returning or not) reports a spurious
   return at a range uniform in ``[min_range, max_range]`` (dust, rain, a reflection: a
   sensor fault, 0 by default).

Pose error (:func:`reported_poses`): the reported pose of each line uses the nodding angle plus
encoder noise (``encoder_sigma_deg`` per line) and a head (torso) pose estimate biased once per
sweep by a small rotation (``head_rot_sigma_deg`` per axis) and translation
(``head_trans_sigma`` per axis), giving point errors of a few cm at 3-5 m.

The settings live in :mod:`sim.lidar_config`; :func:`sim.lidar.run_sweep` casts the noise-free
lines and calls both functions here.
"""

from __future__ import annotations

import math

import numpy as np

from sim.lidar_config import LidarNoiseConfig


def apply_range_noise(
    ranges_true: np.ndarray,
    incidence_deg: np.ndarray,
    noise: LidarNoiseConfig,
    rng: np.random.Generator,
    *,
    range_limits: tuple[float, float] = (0.02, 5.6),
) -> tuple[np.ndarray, np.ndarray]:
    """Measured ranges from noise-free ones (see the module docstring for the model).

    Args:
        ranges_true: (L, B) noise-free ranges, NaN for no return [m].
        incidence_deg: (L, B) incidence angles from the surface normal [deg].
        noise: The error model.
        rng: Source of all randomness (outliers draw from it only when ``outlier_prob``
            > 0, so a fault-free model consumes the same stream as before).
        range_limits: ``(min_range, max_range)`` of the sensor, the interval outliers are
            drawn from [m].

    Returns:
        ``(ranges, mixed)``: (L, B) noisy ranges with NaN for no return, and the mask of
        mixed pixels.
    """
    r0 = np.asarray(ranges_true, float)
    r = r0.copy()
    # 1. Mixed pixels at discontinuities along each line: the farther beam of the pair.
    jump = np.abs(np.diff(r0, axis=1)) > noise.mixed_pixel_jump  # NaN compares False
    pick = jump & (rng.random(jump.shape) < noise.mixed_pixel_prob)
    u = rng.random(jump.shape)
    near = np.fmin(r0[:, :-1], r0[:, 1:])
    far = np.fmax(r0[:, :-1], r0[:, 1:])
    far_is_right = r0[:, 1:] > r0[:, :-1]
    mixed = np.zeros(r0.shape, bool)
    rows, cols = np.nonzero(pick)
    cols = cols + far_is_right[rows, cols]
    r[rows, cols] = near[pick] + u[pick] * (far[pick] - near[pick])
    mixed[rows, cols] = True
    # 2. Gaussian range noise, 3. quantisation.
    sigma = np.maximum(noise.range_sigma_near, noise.range_sigma_rel * r)
    r = r + sigma * rng.standard_normal(r.shape)
    if noise.quantum > 0:
        r = np.round(r / noise.quantum) * noise.quantum
    # 4. Grazing and 5. random dropouts.
    drop = incidence_deg > noise.max_incidence_deg
    drop |= rng.random(r.shape) < noise.dropout_prob
    r[drop] = np.nan
    mixed &= ~drop
    # 6. Outliers: spurious returns at uniformly random ranges.
    if noise.outlier_prob > 0:
        lo, hi = range_limits
        spurious = rng.random(r.shape) < noise.outlier_prob
        r[spurious] = rng.uniform(lo, hi, size=int(spurious.sum()))
        mixed &= ~spurious
    return r, mixed


def _rotvec_to_matrix(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation by |w| [rad] about w."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return np.eye(3)
    k = w / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def reported_poses(
    T_world_lidar_true: np.ndarray,
    T_world_head: np.ndarray,
    T_joint_lidar: np.ndarray,
    noise: LidarNoiseConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses the robot believes: encoder noise on the nodding angle and a head-pose bias.

    ``T_reported = T_world_head · ΔT_bias · T_head_lidar · T_lidar_joint · R_y(δq) · T_joint_lidar``
    with ``δq ~ N(0, encoder_sigma)`` per line and ``ΔT_bias`` drawn once.

    Args:
        T_world_lidar_true: (L, 4, 4) true lidar poses.
        T_world_head: (L, 4, 4) poses of the body carrying the nodding joint (torso).
        T_joint_lidar: (4, 4) lidar site in the nodding joint's (mount body's) frame.
        noise: The error model.
        rng: Source of all randomness.

    Returns:
        ``(T_world_lidar_reported (L, 4, 4), delta_pitch (L,) [rad])``.
    """
    L = len(T_world_lidar_true)
    dq = math.radians(noise.encoder_sigma_deg) * rng.standard_normal(L)
    bias = np.eye(4)
    bias[:3, :3] = _rotvec_to_matrix(
        math.radians(noise.head_rot_sigma_deg) * rng.standard_normal(3)
    )
    bias[:3, 3] = noise.head_trans_sigma * rng.standard_normal(3)
    T_lidar_joint = np.linalg.inv(T_joint_lidar)
    out = np.empty_like(T_world_lidar_true)
    for k in range(L):
        Ry = np.eye(4)
        c, s = math.cos(dq[k]), math.sin(dq[k])
        Ry[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        T_head_lidar = np.linalg.inv(T_world_head[k]) @ T_world_lidar_true[k]
        out[k] = T_world_head[k] @ bias @ T_head_lidar @ T_lidar_joint @ Ry @ T_joint_lidar
    return out, dq


__all__ = ["apply_range_noise", "reported_poses"]
