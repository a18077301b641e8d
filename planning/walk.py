"""Timed walk plan over footsteps with height changes: placo's LIPM walk, extended for stairs.

placo's ``WalkPatternGenerator`` (Linear Inverted Pendulum, ZMP kept in the support
polygons by a QP over the whole plan) gives the timing of the supports, the CoM's x/y
(with velocity and acceleration) and the trunk yaw. It assumes a flat floor — constant
CoM height, a swing apex at an absolute height, swing x/y moving while the foot is still
low — so two quantities are replaced here:

* **Swing foot**: three quintic segments (zero velocity and acceleration at both ends of
  each): lift vertically to ``max(z0, z1) + foot_clearance``, move x/y (and yaw) at that
  height, descend vertically onto the target. The toe therefore never meets the riser,
  and the sole touches down with zero horizontal velocity.
* **CoM height**: ``com_height`` above the stance sole, blended with quintics (zero slope
  at the key points), from the measured CoM height to above the final stance. By default
  (``com_rise="single"``) the height is held through each double support — with the
  feet one going apart the rear leg cannot reach any higher — and raised on the stance
  leg during the first ``com_rise_ratio`` of the single support; ``"mid_single"`` passes
  instead through the stance height at the middle of every single support (on this
  simulator that stretched the rear leg to its ankle limit and fell at the first tread).
* **Trunk pitch**: ``trunk_pitch`` forward (it moves the upper body's mass ahead of the
  hips, so the CoM can be over the upper foot with the rear leg less stretched), ramped
  in over the first double support and out over the last one.

Timings follow placo's ``HumanoidParameters``: a single support lasts
``single_support_duration``; a double support ``double_support_ratio`` times that and the
first/last ones ``startend_double_support_ratio`` times that (rounded to whole planner
steps of ``single_support_duration / single_support_timesteps``).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from models.errors import ConfigError, PlanningError
from models.geometry import make_transform, yaw_to_rotation
from models.validate import check_integer, check_range
from planning.footsteps import Footstep

SIDES = ("left", "right")


@dataclass(frozen=True, kw_only=True)
class WalkConfig:
    """Timings and heights of the walk [s, m, rad]."""

    single_support_duration: float = 1.0
    """Duration of one single support (one swing) [s]."""
    single_support_timesteps: int = 10
    """LIPM steps per single support (placo's planner resolution)."""
    double_support_ratio: float = 0.5
    """Double support duration as a fraction of the single support."""
    startend_double_support_ratio: float = 1.5
    """First and last double support durations as a fraction of the single support."""
    com_height: float = 0.64
    """CoM height above the stance sole [m] (standing posture: 0.668 m)."""
    com_rise: Literal["mid_single", "single"] = "single"
    """Where the CoM changes height: ``mid_single``: a smooth curve through the stance
    height at the middle of each single support; ``single``: held during double supports
    (the rear leg cannot reach higher) and raised on the stance leg during the first
    ``com_rise_ratio`` of the single support."""
    com_rise_ratio: float = 0.6
    """Fraction of a single support over which the CoM rises (``com_rise="single"``)."""
    foot_clearance: float = 0.05
    """Swing sole height above the higher of its two surfaces while moving x/y [m]."""
    lift_ratio: float = 0.3
    """Fraction of the swing spent lifting vertically."""
    descend_ratio: float = 0.3
    """Fraction of the swing spent descending vertically."""
    trunk_pitch: float = 0.2
    """Forward pitch of the trunk [rad]."""
    zmp_margin: float = 0.02
    """Margin of the ZMP inside the support polygon [m]."""
    foot_length: float = 0.20
    """Sole length for the support polygons [m]."""
    foot_width: float = 0.08
    """Sole width for the support polygons [m]."""
    feet_spacing: float = 0.22
    """Nominal lateral distance of the soles (placo's ``feet_spacing``) [m]."""

    def __post_init__(self):
        for name, lo, hi in (
            ("single_support_duration", 0.1, 5.0),
            ("double_support_ratio", 0.0, 5.0),
            ("startend_double_support_ratio", 0.1, 10.0),
            ("com_height", 0.3, 0.8),
            ("foot_clearance", 0.0, 0.3),
            ("lift_ratio", 0.05, 0.45),
            ("com_rise_ratio", 0.1, 1.0),
            ("descend_ratio", 0.05, 0.45),
            ("trunk_pitch", -0.5, 0.5),
            ("zmp_margin", 0.0, 0.05),
            ("foot_length", 0.05, 0.4),
            ("foot_width", 0.02, 0.2),
            ("feet_spacing", 0.05, 0.5),
        ):
            check_range(f"walk.{name}", getattr(self, name), lo, hi)
        if self.com_rise not in ("mid_single", "single"):
            raise ConfigError("walk.com_rise", self.com_rise, "'mid_single' or 'single'")
        check_integer("walk.single_support_timesteps", self.single_support_timesteps, 2, 100)


@dataclass
class WalkTargets:
    """What a controller tracks at one instant (world frame) [m, rad, s]."""

    T_world_left: np.ndarray
    """Left sole pose (4x4)."""
    T_world_right: np.ndarray
    """Right sole pose (4x4)."""
    p_world_com: np.ndarray
    """CoM position (3,)."""
    R_world_trunk: np.ndarray
    """Trunk orientation (3x3)."""
    left_contact: bool = True
    """Left foot is a support."""
    right_contact: bool = True
    """Right foot is a support."""
    touchdown: str | None = None
    """Side of a swinging foot in its final descent (it may touch down early), else None."""
    v_world_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """CoM velocity (3,) [m/s]."""
    a_world_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """CoM acceleration (3,) [m/s^2]."""
    v_world_left: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Left sole velocity (3,) [m/s]."""
    v_world_right: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Right sole velocity (3,) [m/s]."""


@dataclass(frozen=True)
class Phase:
    """One support phase of the plan."""

    t_start: float
    """Start time [s]."""
    t_end: float
    """End time [s]."""
    swing: str | None
    """Side of the swinging foot, None in double support."""
    T_start: dict
    """Sole poses at the start, per side (4x4)."""
    T_end: dict
    """Sole poses at the end, per side (4x4)."""


def _quintic(u: float) -> tuple[float, float]:
    """Smoothstep 10u^3 - 15u^4 + 6u^5 and its derivative, u clipped to [0, 1]."""
    u = min(1.0, max(0.0, u))
    return u**3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


class WalkPlan:
    """A timed walk over footsteps; :meth:`targets` gives the references at any time.

    Args:
        footsteps: From :func:`planning.footsteps.plan_footsteps` (>= 3, sides alternating).
        p_world_com: Measured CoM at the start [m].
        t_start: Time of the plan's start [s].
        config: Timings and heights.
        robot: A placo ``HumanoidRobot`` to reuse (one is built when None).

    Raises:
        PlanningError: Too few footsteps, or placo could not plan the CoM.
    """

    def __init__(
        self,
        footsteps: list[Footstep],
        p_world_com: np.ndarray,
        *,
        t_start: float = 0.0,
        config: WalkConfig | None = None,
        robot=None,
    ):
        import placo

        from models.robot import make_placo_robot

        cfg = self.config = config or WalkConfig()
        if len(footsteps) < 3:
            raise PlanningError(f"a walk needs at least 3 footsteps, got {len(footsteps)}")
        self.footsteps = list(footsteps)
        robot = robot if robot is not None else make_placo_robot()
        params = placo.HumanoidParameters()
        params.single_support_duration = cfg.single_support_duration
        params.single_support_timesteps = cfg.single_support_timesteps
        params.double_support_ratio = cfg.double_support_ratio
        params.startend_double_support_ratio = cfg.startend_double_support_ratio
        params.walk_com_height = cfg.com_height
        params.walk_foot_height = cfg.foot_clearance
        params.walk_trunk_pitch = 0.0  # applied here, ramped in and out (see targets)
        params.zmp_margin = cfg.zmp_margin
        params.foot_length = cfg.foot_length
        params.foot_width = cfg.foot_width
        params.feet_spacing = cfg.feet_spacing
        self._params = params
        pfs = placo.Footsteps()
        for f in footsteps:
            pf = placo.Footstep(cfg.foot_width, cfg.foot_length)
            pf.side = placo.HumanoidRobot_Side.names[f.side]
            pf.frame = f.T_world_sole
            pfs.append(pf)
        middle = params.has_double_support()
        supports = placo.FootstepsPlanner.make_supports(pfs, t_start, True, middle, True)
        wpg = placo.WalkPatternGenerator(robot, params)
        try:
            self._traj = wpg.plan(supports, np.asarray(p_world_com, float), t_start)
        except RuntimeError as e:
            raise PlanningError(f"placo could not plan the CoM: {e}") from e
        self.t_start = float(t_start)
        self.phases = self._build_phases(params, middle)
        self.t_end = self.phases[-1].t_end
        self._phase_ends = [ph.t_end for ph in self.phases]
        if abs(self.t_end - self._traj.t_end) > 1e-6:
            raise PlanningError(
                f"internal: phase timing {self.t_end} s differs from placo's {self._traj.t_end} s"
            )
        self._com_keys = self._com_key_points(float(p_world_com[2]))

    # ------------------------------------------------------------------ construction
    def _build_phases(self, params, middle: bool) -> list[Phase]:
        fs = self.footsteps
        pose = {f.side: f.T_world_sole for f in fs[:2]}
        t = self.t_start
        phases = []

        def add(duration: float, swing: str | None, target: np.ndarray | None):
            nonlocal t
            start = dict(pose)
            if swing is not None:
                pose[swing] = target
            phases.append(Phase(t, t + duration, swing, start, dict(pose)))
            t += duration

        add(params.startend_double_support_duration(), None, None)
        for k in range(2, len(fs)):
            add(params.single_support_duration, fs[k].side, fs[k].T_world_sole)
            if middle and k < len(fs) - 1:
                add(params.double_support_duration(), None, None)
        add(params.startend_double_support_duration(), None, None)
        return phases

    def _com_key_points(self, z0: float) -> tuple[np.ndarray, np.ndarray]:
        h = self.config.com_height
        ts, zs = [self.t_start], [z0]
        for ph in self.phases:
            if ph.swing is not None:
                stance = "right" if ph.swing == "left" else "left"
                z = ph.T_start[stance][2, 3] + h
                if self.config.com_rise == "mid_single":
                    ts.append(0.5 * (ph.t_start + ph.t_end))
                    zs.append(z)
                else:
                    # Hold through the double support (the rear leg cannot reach higher),
                    # rise on the stance leg early in the single support.
                    ts += [
                        ph.t_start,
                        ph.t_start + self.config.com_rise_ratio * (ph.t_end - ph.t_start),
                    ]
                    zs += [min(zs[-1], z), z]
        last = self.phases[-1].T_end
        ts.append(self.t_end)
        zs.append(0.5 * (last["left"][2, 3] + last["right"][2, 3]) + h)
        return np.array(ts), np.array(zs)

    # ------------------------------------------------------------------ queries
    @property
    def duration(self) -> float:
        """Length of the plan [s]."""
        return self.t_end - self.t_start

    def phase_at(self, t: float) -> Phase:
        """The support phase containing time ``t`` (clamped to the plan)."""
        i = bisect.bisect_right(self._phase_ends, t)
        return self.phases[min(i, len(self.phases) - 1)]

    def swing_pose(self, ph: Phase, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Swing sole pose (4x4) and linear velocity (3,) [m, m/s] at ``t`` within ``ph``."""
        cfg = self.config
        T0, T1 = ph.T_start[ph.swing], ph.T_end[ph.swing]
        p0, p1 = T0[:3, 3], T1[:3, 3]
        y0, y1 = _yaw(T0), _yaw(T1)
        dyaw = (y1 - y0 + math.pi) % (2 * math.pi) - math.pi
        zc = max(p0[2], p1[2]) + cfg.foot_clearance
        dur = ph.t_end - ph.t_start
        s = (t - ph.t_start) / dur
        a, b = cfg.lift_ratio, 1.0 - cfg.descend_ratio
        p, v, yaw = p0.copy(), np.zeros(3), y0
        if s < a:
            q, dq = _quintic(s / a)
            p[2] = p0[2] + (zc - p0[2]) * q
            v[2] = (zc - p0[2]) * dq / (a * dur)
        elif s < b:
            q, dq = _quintic((s - a) / (b - a))
            p[:2] = p0[:2] + (p1[:2] - p0[:2]) * q
            p[2] = zc
            v[:2] = (p1[:2] - p0[:2]) * dq / ((b - a) * dur)
            yaw = y0 + dyaw * q
        else:
            q, dq = _quintic((s - b) / (1.0 - b))
            p[:2] = p1[:2]
            p[2] = zc + (p1[2] - zc) * q
            v[2] = (p1[2] - zc) * dq / ((1.0 - b) * dur)
            yaw = y0 + dyaw
        return make_transform(yaw_to_rotation(yaw), p), v

    def com_z(self, t: float) -> tuple[float, float, float]:
        """CoM height, vertical velocity and acceleration at ``t`` [m, m/s, m/s^2]."""
        ts, zs = self._com_keys
        if t <= ts[0]:
            return float(zs[0]), 0.0, 0.0
        if t >= ts[-1]:
            return float(zs[-1]), 0.0, 0.0
        i = int(np.searchsorted(ts, t, side="right")) - 1
        dt = ts[i + 1] - ts[i]
        u = (t - ts[i]) / dt
        dz = zs[i + 1] - zs[i]
        q = u**3 * (10 - 15 * u + 6 * u * u)
        dq = 30 * u * u * (1 - u) ** 2
        ddq = 60 * u * (1 - u) * (1 - 2 * u)
        return float(zs[i] + dz * q), float(dz * dq / dt), float(dz * ddq / dt**2)

    def _R_world_trunk(self, t: float) -> np.ndarray:
        """placo's trunk yaw with ``trunk_pitch`` ramped in over the first double support
        and out over the last one (a step in the target would jolt the trunk)."""
        R_yaw = np.array(self._traj.get_R_world_trunk(t), float)
        pitch = self.config.trunk_pitch
        if pitch == 0.0:
            return R_yaw
        first, last = self.phases[0], self.phases[-1]
        ramp_in, _ = _quintic((t - first.t_start) / (first.t_end - first.t_start))
        ramp_out, _ = _quintic((last.t_end - t) / (last.t_end - last.t_start))
        a = pitch * min(ramp_in, ramp_out)
        c, s = math.cos(a), math.sin(a)
        return R_yaw @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def targets(self, t: float) -> WalkTargets:
        """References at time ``t`` [s] (clamped to the plan's span)."""
        t = min(max(t, self.t_start), self.t_end - 1e-9)
        ph = self.phase_at(t)
        traj = self._traj
        poses = dict(ph.T_start)
        vels = {s: np.zeros(3) for s in SIDES}
        touchdown = None
        if ph.swing is not None:
            poses[ph.swing], vels[ph.swing] = self.swing_pose(ph, t)
            descent = ph.t_end - self.config.descend_ratio * (ph.t_end - ph.t_start)
            touchdown = ph.swing if t >= descent else None
        p = np.array(traj.get_p_world_CoM(t), float)
        v = np.array(traj.get_v_world_CoM(t), float)
        acc = np.array(traj.get_a_world_CoM(t), float)
        p[2], v[2], acc[2] = self.com_z(t)
        return WalkTargets(
            T_world_left=poses["left"],
            T_world_right=poses["right"],
            p_world_com=p,
            R_world_trunk=self._R_world_trunk(t),
            left_contact=ph.swing != "left",
            right_contact=ph.swing != "right",
            touchdown=touchdown,
            v_world_com=v,
            a_world_com=acc,
            v_world_left=vels["left"],
            v_world_right=vels["right"],
        )
