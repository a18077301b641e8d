"""Configuration of the simulated nodding lidar: sensor, sweep and noise settings.

Holds :class:`LidarConfig` (Hokuyo URG-04LX defaults: 240 deg field of view, 0.33 deg step,
10 Hz, 0.02-5.6 m; a sweep from 0.05 to 1.2 rad at 0.08 rad/s keeping lines at least
0.18 deg apart in pitch, Oßwald et al. 2011, data acquisition) and
:class:`LidarNoiseConfig` (range and pose error model), both frozen and validated in
``__post_init__``. The ray casting and sweep live in :mod:`sim.lidar`, the noise model that
these settings drive in :mod:`sim.lidar_noise`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from models.errors import ConfigError
from models.robot import LIDAR_PITCH_RANGE
from models.validate import check_range


@dataclass(frozen=True, kw_only=True)
class LidarNoiseConfig:
    """Range and pose errors of the simulated lidar; a zero switches that part off."""

    range_sigma_near: float = 0.01
    """Range noise std below ``range_sigma_near / range_sigma_rel`` (1 m) [m]."""
    range_sigma_rel: float = 0.01
    """Range noise std as a fraction of the range beyond 1 m [-]."""
    quantum: float = 0.001
    """Range resolution [m]; 0 disables quantisation."""
    max_incidence_deg: float = 80.0
    """Beams hitting a surface more obliquely than this (from its normal) return nothing
    [deg]; 90 disables grazing dropouts."""
    dropout_prob: float = 0.005
    """Probability that a beam returns nothing at random [-]."""
    outlier_prob: float = 0.0
    """Probability that a beam reports a spurious return at a range uniform in the sensor's
    ``[min_range, max_range]``, whatever it hit (a fault model; 0 = none) [-]."""
    mixed_pixel_prob: float = 0.5
    """Probability of a mixed pixel at each depth discontinuity [-]."""
    mixed_pixel_jump: float = 0.10
    """Range jump between neighbouring beams that counts as a discontinuity [m]."""
    encoder_sigma_deg: float = 0.1
    """Std of the nodding-joint angle error, drawn per line [deg]."""
    head_rot_sigma_deg: float = 0.3
    """Std of the head-orientation bias per axis, drawn once per sweep [deg]."""
    head_trans_sigma: float = 0.01
    """Std of the head-position bias per axis, drawn once per sweep [m]."""

    def __post_init__(self):
        p = "lidar.noise."
        check_range(p + "range_sigma_near", self.range_sigma_near, 0.0, 0.5)
        check_range(p + "range_sigma_rel", self.range_sigma_rel, 0.0, 0.5)
        check_range(p + "quantum", self.quantum, 0.0, 0.1)
        check_range(p + "max_incidence_deg", self.max_incidence_deg, 0.0, 90.0, lo_open=True)
        check_range(p + "dropout_prob", self.dropout_prob, 0.0, 1.0)
        check_range(p + "outlier_prob", self.outlier_prob, 0.0, 1.0)
        check_range(p + "mixed_pixel_prob", self.mixed_pixel_prob, 0.0, 1.0)
        check_range(p + "mixed_pixel_jump", self.mixed_pixel_jump, 0.0, 10.0, lo_open=True)
        check_range(p + "encoder_sigma_deg", self.encoder_sigma_deg, 0.0, 5.0)
        check_range(p + "head_rot_sigma_deg", self.head_rot_sigma_deg, 0.0, 10.0)
        check_range(p + "head_trans_sigma", self.head_trans_sigma, 0.0, 0.5)

    def scaled(self, factor: float) -> LidarNoiseConfig:
        """This model with every error multiplied by ``factor`` >= 0 (0 gives :meth:`off`).

        Standard deviations and probabilities scale linearly (probabilities capped at 1);
        the grazing limit moves towards 90 deg (``90 - factor * (90 - max_incidence)``,
        at least 1 deg); the quantum is kept unless ``factor`` is 0.
        """
        check_range("lidar.noise.scale", factor, 0.0, 100.0)
        k = float(factor)
        return LidarNoiseConfig(
            range_sigma_near=self.range_sigma_near * k,
            range_sigma_rel=self.range_sigma_rel * k,
            quantum=self.quantum if k > 0 else 0.0,
            max_incidence_deg=max(90.0 - k * (90.0 - self.max_incidence_deg), 1.0),
            dropout_prob=min(self.dropout_prob * k, 1.0),
            outlier_prob=min(self.outlier_prob * k, 1.0),
            mixed_pixel_prob=min(self.mixed_pixel_prob * k, 1.0),
            mixed_pixel_jump=self.mixed_pixel_jump,
            encoder_sigma_deg=self.encoder_sigma_deg * k,
            head_rot_sigma_deg=self.head_rot_sigma_deg * k,
            head_trans_sigma=self.head_trans_sigma * k,
        )

    @staticmethod
    def off() -> LidarNoiseConfig:
        """A noise-free sensor: exact ranges (no quantisation) and exact poses."""
        return LidarNoiseConfig(
            range_sigma_near=0.0,
            range_sigma_rel=0.0,
            quantum=0.0,
            max_incidence_deg=90.0,
            dropout_prob=0.0,
            mixed_pixel_prob=0.0,
            encoder_sigma_deg=0.0,
            head_rot_sigma_deg=0.0,
            head_trans_sigma=0.0,
        )


@dataclass(frozen=True, kw_only=True)
class LidarConfig:
    """A nodding 2D lidar, by default a Hokuyo URG-04LX sweeping from horizon to feet."""

    fov_deg: float = 240.0
    """Field of view of one scan line, centred on the site's +x [deg]."""
    angular_step_deg: float = 0.33
    """Angle between neighbouring beams [deg]; the beam count is ``round(fov/step) + 1``."""
    scan_rate_hz: float = 10.0
    """Scan lines per second [Hz]."""
    min_range: float = 0.02
    """Closer surfaces return nothing [m]."""
    max_range: float = 5.6
    """Farther surfaces return nothing [m]."""
    pitch_start: float = 0.05
    """Nodding angle of the first line, positive = looking down [rad]."""
    pitch_end: float = 1.2
    """Nodding angle of the last line [rad]."""
    nod_speed: float = 0.08
    """Commanded nodding speed [rad/s]; 0.08 gives ~141 lines (~103k beams) per sweep."""
    min_pitch_step_deg: float = 0.18
    """Lines closer than this in pitch to the previously kept one are dropped
    (Oßwald et al. 2011: 0.18 deg) [deg]."""
    control_dt: float = 0.02
    """Period of ``advance`` calls and actuator command updates; divides 1/scan_rate [s]."""
    settle_time: float = 2.0
    """Longest wait for the joint to reach the start (and end) pitch [s]."""
    settle_tol_deg: float = 0.2
    """The joint has reached a pitch when within this angle of it [deg]."""
    noise: LidarNoiseConfig = field(default_factory=LidarNoiseConfig)
    """Range and pose error model."""

    def __post_init__(self):
        lo, hi = LIDAR_PITCH_RANGE
        check_range("lidar.fov_deg", self.fov_deg, 0.0, 360.0, lo_open=True)
        check_range(
            "lidar.angular_step_deg", self.angular_step_deg, 0.0, self.fov_deg, lo_open=True
        )
        check_range("lidar.scan_rate_hz", self.scan_rate_hz, 0.0, 1000.0, lo_open=True)
        check_range("lidar.min_range", self.min_range, 0.0, 100.0)
        check_range("lidar.max_range", self.max_range, self.min_range, 100.0, lo_open=True)
        check_range("lidar.pitch_start", self.pitch_start, lo, hi)
        check_range("lidar.pitch_end", self.pitch_end, self.pitch_start, hi, lo_open=True)
        check_range("lidar.nod_speed", self.nod_speed, 0.0, 10.0, lo_open=True)
        check_range("lidar.min_pitch_step_deg", self.min_pitch_step_deg, 0.0, 10.0)
        check_range("lidar.control_dt", self.control_dt, 0.0, self.line_period, lo_open=True)
        ratio = self.line_period / self.control_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(
                "lidar.control_dt", self.control_dt, f"must divide the line period {ratio=}"
            )
        check_range("lidar.settle_time", self.settle_time, 0.0, 60.0)
        check_range("lidar.settle_tol_deg", self.settle_tol_deg, 0.0, 10.0, lo_open=True)
        if not isinstance(self.noise, LidarNoiseConfig):
            raise ConfigError("lidar.noise", self.noise, "a LidarNoiseConfig")

    @property
    def num_beams(self) -> int:
        """Beams per scan line (728 for the URG-04LX defaults)."""
        return int(round(self.fov_deg / self.angular_step_deg)) + 1

    @property
    def line_period(self) -> float:
        """Time between scan lines [s]."""
        return 1.0 / self.scan_rate_hz

    def beam_angles(self) -> np.ndarray:
        """Beam angles in the scan plane, ascending from -fov/2 to +fov/2 [rad], shape (B,)."""
        half = math.radians(self.fov_deg) / 2
        return np.linspace(-half, half, self.num_beams)


__all__ = ["LidarConfig", "LidarNoiseConfig"]
