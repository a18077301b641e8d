"""Whole-body torque control of the simulated G1 with placo's ``DynamicsSolver``.

Each control tick the measured MuJoCo state (free-flyer pose and velocity, joint
positions and velocities) is copied into placo's pinocchio model, the task targets of
the current walk-plan instant are set, the QP (task-space inverse dynamics) is solved
and its joint torques, bounded by the URDF efforts, are written to the motor actuators.
Between ticks the torques are held (zero-order hold), so the control rate is a parameter
(:attr:`ControllerConfig.rate_hz`); the solver and its tasks are built once and reused.

Tasks, by weight: a foot in contact has a planar unilateral contact (friction cone
``friction``, centre of pressure within ``cop_scale`` of the sole) and a *hard*
zero-acceleration task on its sole frame (the sole stays where it is measured, so a
slipped foot is not dragged back); a swinging foot tracks the plan (soft, ``foot_*``);
CoM and trunk orientation are soft (``com_*``, ``trunk_*``), and two joint regularisers
hold the legs near the standing posture (weak) and the waist and arms at it (stronger,
so the QP does not swing the arms to balance). If the QP is infeasible with hard
contacts (torque or centre-of-pressure bounds), the tick is solved again with soft
contacts (``contact_weight``). Values were tuned on this simulator: CoM and trunk weight
10, swing foot 1, kp 400/400/900 [1/s^2] with critical damping.

Conventions bridged here: pinocchio quaternions are xyzw and MuJoCo's wxyz; pinocchio's
free-flyer linear velocity is in the base frame, MuJoCo's in the world frame (angular
velocity is in the base frame in both).

Stand mode (:meth:`WholeBodyController.stand_targets`): both feet in contact at their
measured poses, CoM above the middle of the feet, trunk level with the feet's mean yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from models.errors import ConfigError
from models.robot import LEG_JOINTS, SOLE_SIZE, STAND_JOINTS, make_placo_robot
from models.validate import check_range
from planning.walk import WalkTargets

SIDES = ("left", "right")
_ZERO3 = np.zeros(3)


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Gains, weights and rate of the whole-body controller."""

    rate_hz: float = 62.5
    """Control rate [Hz]; the physics step (500 Hz) must be an integer multiple of its period."""
    com_kp: float = 400.0
    """CoM task stiffness [1/s^2] (damping is critical: 2 sqrt(kp))."""
    foot_kp: float = 900.0
    """Swing/stance sole frame task stiffness [1/s^2]."""
    trunk_kp: float = 400.0
    """Trunk orientation task stiffness [1/s^2]."""
    posture_kp: float = 100.0
    """Leg posture regulariser stiffness [1/s^2]."""
    com_weight: float = 10.0
    """Soft weight of the CoM task."""
    foot_weight: float = 1.0
    """Soft weight of the sole frame tasks."""
    trunk_weight: float = 10.0
    """Soft weight of the trunk orientation task."""
    posture_weight: float = 0.01
    """Soft weight of the leg posture task."""
    upper_body_kp: float = 200.0
    """Stiffness of the waist and arm joints task [1/s^2]."""
    upper_body_weight: float = 1.0
    """Soft weight of the waist and arm joints task."""
    cop_scale: float = 0.8
    """Fraction of the sole's length and width the QP may put the centre of pressure in."""
    friction: float = 0.8
    """Friction coefficient assumed by the contacts (sole friction is 1.0)."""
    weight_moments: float = 1e-3
    """Regularisation of contact moments; ~1e-3 stops the feet spinning in yaw on winders."""
    hard_contacts: bool = True
    """Feet in contact get a hard zero-acceleration task (else a soft tracking task)."""
    contact_weight: float = 100.0
    """Soft weight of the zero-acceleration task of a foot in contact (if not hard)."""
    joint_limits: bool = False
    """Add the joint position limits to the QP (MuJoCo enforces them anyway)."""
    touch_force: float = 40.0
    """Sole normal force that counts as touchdown [N] (robot weight ~330 N)."""
    search_speed: float = 0.1
    """Descent speed of a foot the plan puts down that has not touched yet [m/s]."""
    search_depth: float = 0.04
    """Deepest such search below the planned sole height [m]."""
    liftoff_blend_s: float = 0.15
    """Time constant over which a swing forgets its measured lift-off error [s]."""
    torque_limits: bool = True
    """Bound the QP's torques by the URDF efforts."""

    def __post_init__(self):
        for name in (
            "rate_hz",
            "com_kp",
            "foot_kp",
            "trunk_kp",
            "posture_kp",
            "com_weight",
            "foot_weight",
            "trunk_weight",
            "posture_weight",
            "upper_body_kp",
            "upper_body_weight",
            "contact_weight",
            "touch_force",
            "search_speed",
            "search_depth",
            "liftoff_blend_s",
            "friction",
        ):
            check_range(f"controller.{name}", getattr(self, name), 0, math.inf, lo_open=True)
        check_range("controller.rate_hz", self.rate_hz, 50, 500, unit="Hz")
        check_range("controller.cop_scale", self.cop_scale, 0.1, 1.0)
        if not (0.0 <= self.weight_moments < 1.0):
            raise ConfigError("controller.weight_moments", self.weight_moments, "in [0, 1)")


def _quat_wxyz_to_R(q: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


class WholeBodyController:
    """placo inverse dynamics on the measured MuJoCo state, torques into the motors.

    Args:
        model: The compiled scene (actuators named like the joints).
        config: Gains, weights and rate.
    """

    def __init__(self, model: mujoco.MjModel, config: ControllerConfig | None = None):
        import placo

        self.config = cfg = config or ControllerConfig()
        self.period = 1.0 / cfg.rate_hz
        ratio = self.period / model.opt.timestep
        if abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(
                "controller.rate_hz",
                cfg.rate_hz,
                f"period must be a multiple of {model.opt.timestep} s",
            )
        self.substeps = int(round(ratio))
        """Physics steps per control tick."""
        self.robot = robot = make_placo_robot()
        names = list(robot.joint_names())
        base = model.joint("floating_base")
        self._qadr_base, self._vadr_base = int(base.qposadr[0]), int(base.dofadr[0])
        self._mj_q = np.array([model.joint(n).qposadr[0] for n in names])
        self._mj_v = np.array([model.joint(n).dofadr[0] for n in names])
        self._pin_q = np.array([robot.get_joint_offset(n) for n in names])
        self._pin_v = np.array([robot.get_joint_v_offset(n) for n in names])
        self._act = np.array([model.actuator(n).id for n in names])
        self._q = np.zeros(robot.model.nq)
        self._qd = np.zeros(robot.model.nv)
        for n in names:
            robot.set_rotor_inertia(n, float(model.dof_armature[model.joint(n).dofadr[0]]))

        self.solver = solver = placo.DynamicsSolver(robot)
        solver.dt = self.period
        solver.mask_fbase(False)
        solver.enable_torque_limits(cfg.torque_limits)
        solver.enable_joint_limits(cfg.joint_limits)
        eye = np.eye(4)
        self._feet = {}
        self._contacts = {}
        for side in SIDES:
            task = solver.add_frame_task(f"{side}_foot", eye)
            task.configure(f"{side}_foot", "soft", cfg.foot_weight, cfg.foot_weight)
            for t in (task.position(), task.orientation()):
                t.kp = cfg.foot_kp
                t.kd = 2 * math.sqrt(cfg.foot_kp)
            contact = solver.add_planar_contact(task)
            contact.length = cfg.cop_scale * SOLE_SIZE[0]
            contact.width = cfg.cop_scale * SOLE_SIZE[1]
            contact.mu = cfg.friction
            contact.weight_moments = cfg.weight_moments
            self._feet[side], self._contacts[side] = task, contact
        self._in_contact = {s: True for s in SIDES}
        self._liftoff = {s: None for s in SIDES}
        self._search = {s: 0.0 for s in SIDES}
        self._landed = {s: False for s in SIDES}
        self._sole = {s: model.geom(f"{s}_sole").id for s in SIDES}
        self._model = model
        self._wrench = np.zeros(6)
        self._hard = cfg.hard_contacts
        for side in SIDES:
            self._configure_foot(side)
        self.soft_retries = 0
        """Ticks whose QP was infeasible with hard contacts and was solved with soft ones."""
        self._com = solver.add_com_task(np.zeros(3))
        self._com.configure("com", "soft", cfg.com_weight)
        self._com.kp, self._com.kd = cfg.com_kp, 2 * math.sqrt(cfg.com_kp)
        self._trunk = solver.add_orientation_task("trunk", np.eye(3))
        self._trunk.configure("trunk", "soft", cfg.trunk_weight)
        self._trunk.kp, self._trunk.kd = cfg.trunk_kp, 2 * math.sqrt(cfg.trunk_kp)
        self._posture = solver.add_joints_task()
        legs = [n for n in names if n in LEG_JOINTS]
        self._posture.set_joints({n: STAND_JOINTS.get(n, 0.0) for n in legs})
        self._posture.configure("posture", "soft", cfg.posture_weight)
        self._posture.kp, self._posture.kd = cfg.posture_kp, 2 * math.sqrt(cfg.posture_kp)
        self._upper = solver.add_joints_task()
        upper = [n for n in names if n not in LEG_JOINTS]
        self._upper.set_joints({n: STAND_JOINTS.get(n, 0.0) for n in upper})
        self._upper.configure("upper_body", "soft", cfg.upper_body_weight)
        self._upper.kp, self._upper.kd = cfg.upper_body_kp, 2 * math.sqrt(cfg.upper_body_kp)
        solver.damping = float(model.dof_damping[self._mj_v].mean())
        self.last_tau = np.zeros(len(names))
        """Actuator torques of the last tick [N m], in placo's joint order."""
        self.failures = 0
        """Ticks whose QP failed (the previous torques were then kept)."""

    def _T_meas(self, side: str) -> np.ndarray:
        return self.robot.get_T_world_frame(f"{side}_foot")

    def sole_force(self, data: mujoco.MjData, side: str) -> float:
        """Total normal contact force on the sole of ``side`` [N]."""
        sole, total = self._sole[side], 0.0
        con = data.contact
        for k in np.flatnonzero((con.geom1 == sole) | (con.geom2 == sole)):
            mujoco.mj_contactForce(self._model, data, int(k), self._wrench)
            total += self._wrench[0]
        return total

    def _contact_state(self, data, side: str, planned: bool, may_touch: bool, T: np.ndarray):
        """Contact switching by the plan, corrected by the measured touchdown.

        Early touchdown (the surface is higher than planned): a foot in its final descent
        that carries ``touch_force`` stops descending (its target is held at the measured
        height, so it does not push the body up) until the plan puts it down. Late
        touchdown (lower than planned): a foot the plan puts down that carries no load keeps
        descending at ``search_speed``, up to ``search_depth`` below the plan, and becomes
        a support when it touches. A support is never declared for an unloaded foot except
        when the search gives up.
        """
        cfg = self.config
        if planned and self._in_contact[side]:
            return True, T
        if not planned:
            self._search[side] = 0.0
            if may_touch and (self._landed[side] or self.sole_force(data, side) > cfg.touch_force):
                self._landed[side] = True
                T = T.copy()
                T[2, 3] = max(T[2, 3], self._T_meas(side)[2, 3])
            else:
                self._landed[side] = False
            return False, T
        if self._landed[side] or self.sole_force(data, side) > cfg.touch_force:
            self._landed[side], self._search[side] = False, 0.0
            return True, T
        if self._search[side] >= cfg.search_depth:
            return True, T  # give up searching: trust the plan
        self._search[side] += cfg.search_speed * self.period
        T = T.copy()
        T[2, 3] -= self._search[side]
        return False, T

    def _configure_foot(self, side: str) -> None:
        task, cfg = self._feet[side], self.config
        if self._in_contact[side] and self._hard:
            task.configure(f"{side}_foot", "hard", 1.0, 1.0)
        elif self._in_contact[side]:
            task.configure(f"{side}_foot", "soft", cfg.contact_weight, cfg.contact_weight)
        else:
            task.configure(f"{side}_foot", "soft", cfg.foot_weight, cfg.foot_weight)

    # ------------------------------------------------------------------ state
    def read_state(self, data: mujoco.MjData) -> None:
        """Copy the measured MuJoCo state into placo's model and update its kinematics."""
        qa, va = self._qadr_base, self._vadr_base
        q, qd = self._q, self._qd
        q[0:3] = data.qpos[qa : qa + 3]
        w, x, y, z = data.qpos[qa + 3 : qa + 7]
        q[3:7] = (x, y, z, w)
        R = _quat_wxyz_to_R(data.qpos[qa + 3 : qa + 7])
        qd[0:3] = R.T @ data.qvel[va : va + 3]
        qd[3:6] = data.qvel[va + 3 : va + 6]
        q[self._pin_q] = data.qpos[self._mj_q]
        qd[self._pin_v] = data.qvel[self._mj_v]
        self.robot.state.q = q
        self.robot.state.qd = qd
        self.robot.update_kinematics()

    def stand_targets(self, data: mujoco.MjData, com_height: float | None = None) -> WalkTargets:
        """Balance in place: feet where they are (flattened), CoM above their midpoint.

        Args:
            data: Measured state.
            com_height: CoM height above the mean sole height [m] (default: current).
        """
        self.read_state(data)
        T_l = _flatten(self.robot.get_T_world_frame("left_foot"))
        T_r = _flatten(self.robot.get_T_world_frame("right_foot"))
        mid = 0.5 * (T_l[:3, 3] + T_r[:3, 3])
        com = self.robot.com_world().copy()
        z = com[2] if com_height is None else mid[2] + com_height
        yaw = _mean_yaw(T_l, T_r)
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        return WalkTargets(
            T_world_left=T_l,
            T_world_right=T_r,
            p_world_com=np.array([mid[0], mid[1], z]),
            R_world_trunk=R,
        )

    # ------------------------------------------------------------------ control
    def compute(self, data: mujoco.MjData, targets: WalkTargets) -> np.ndarray:
        """One control tick: read the state, solve the QP, write ``data.ctrl``.

        Returns:
            The joint torques written to the motor actuators [N m].
        """
        self.read_state(data)
        for side, T, v, on in (
            ("left", targets.T_world_left, targets.v_world_left, targets.left_contact),
            ("right", targets.T_world_right, targets.v_world_right, targets.right_contact),
        ):
            task = self._feet[side]
            on, T = self._contact_state(data, side, bool(on), targets.touchdown == side, T)
            if on != self._in_contact[side]:
                self._in_contact[side] = on
                self._contacts[side].active = on
                self._configure_foot(side)
                if not on:  # lift-off: start the swing from where the sole really is
                    self._liftoff[side] = self._T_meas(side)[:3, 3] - T[:3, 3]
            if on:
                # Contact: no acceleration of the sole (damping only), wherever it is.
                task.T_world_frame = self.robot.get_T_world_frame(f"{side}_foot")
                task.position().dtarget_world = _ZERO3
            else:
                off = self._liftoff[side]
                if off is not None:
                    # Blend the measured lift-off error out of the swing (time constant).
                    off *= math.exp(-self.period / self.config.liftoff_blend_s)
                    T = T.copy()
                    T[:3, 3] += off
                task.T_world_frame = T
                task.position().dtarget_world = v
        self._com.target_world = targets.p_world_com
        self._com.dtarget_world = targets.v_world_com
        self._com.ddtarget_world = targets.a_world_com
        self._trunk.R_world_frame = targets.R_world_trunk
        result = self.solver.solve(False)
        if not result.success and self._hard:
            # Infeasible with hard contacts (torque or CoP bounds): retry with soft ones.
            self._hard = False
            for side in SIDES:
                self._configure_foot(side)
            result = self.solver.solve(False)
            self._hard = self.config.hard_contacts
            for side in SIDES:
                self._configure_foot(side)
            self.soft_retries += 1
        if result.success:
            tau = np.asarray(result.tau)[self._pin_v]
            self.last_tau = tau
        else:
            self.failures += 1
            tau = self.last_tau
        data.ctrl[self._act] = tau
        return tau


def _flatten(T: np.ndarray) -> np.ndarray:
    """Keep position and yaw, zero roll and pitch."""
    yaw = math.atan2(T[1, 0], T[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.eye(4)
    out[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    out[:3, 3] = T[:3, 3]
    return out


def _mean_yaw(T_a: np.ndarray, T_b: np.ndarray) -> float:
    xa, xb = T_a[:3, 0], T_b[:3, 0]
    x = xa + xb
    return math.atan2(x[1], x[0])
