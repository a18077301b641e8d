"""Unitree G1 (29 dof) from example-robot-data, as a MuJoCo spec and as a placo robot.

Both simulators load the same URDF text (:func:`g1_urdf`): the package's
``g1_29dof_rev_1_0.urdf`` plus three massless fixed frames placo's ``HumanoidRobot``
needs — ``left_foot`` / ``right_foot`` at the sole centre of each ``*_ankle_roll_link``
and ``trunk`` on ``pelvis``. Meshes are read from the installed package at run time,
never copied. See ``models/g1/README.md`` for the derivation steps.

MuJoCo additions (:func:`build_robot`): a free joint on the pelvis; a box sole per
foot instead of the URDF's four 5 mm contact spheres; collision geoms that touch the
world but not each other; motor actuators limited to the URDF efforts; joint armature
and damping; and the head sensors — a nodding mount (hinge ``lidar_pitch``, position
actuator ``lidar_pitch``) carrying a Hokuyo URG-04LX-sized lidar with site ``lidar``,
and a fixed stereo pair ``stereo_left`` / ``stereo_right`` (baseline 0.10 m).
"""

from __future__ import annotations

import functools
import math
import re
import sysconfig
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from models.errors import StairclimbError
from models.validate import check_range

URDF_RELPATH = "g1_description/urdf/g1_29dof_rev_1_0.urdf"
SOLE_OFFSET = (0.035, 0.0, -0.035)  # Sole centre in *_ankle_roll_link [m].
SOLE_SIZE = (0.20, 0.08)  # Sole box length x width [m].
SOLE_THICKNESS = 0.02  # [m]

# Geom groups: what the lidar sees (world) versus the robot's own geoms.
GROUP_WORLD = 0
GROUP_ROBOT_VISUAL = 2
GROUP_ROBOT_COLLISION = 3
# Collision bits: robot geoms collide with the world (contype 1) but not with each other.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1

LEG_JOINTS = tuple(
    f"{side}_{j}_joint"
    for side in ("left", "right")
    for j in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
)

# Head sensor mount, in torso_link's frame [m].
LIDAR_MOUNT_POS = (0.075, 0.0, 0.445)
LIDAR_BOX_HALF = (0.025, 0.025, 0.035)  # URG-04LX is 50 x 50 x 70 mm.
LIDAR_MASS = 0.16  # [kg]
LIDAR_PITCH_RANGE = (-0.35, 1.40)  # Nodding range, positive = looking down [rad].
STEREO_POS = (0.085, 0.0, 0.40)  # Midpoint of the stereo pair [m].
STEREO_BASELINE = 0.10  # [m]
STEREO_PITCH_DEG = 40.0  # Downward tilt of the stereo pair [deg].
STEREO_FOVY_DEG = 60.0


def example_robot_data_dir() -> Path:
    """Directory ``.../share/example-robot-data/robots`` of the installed package."""
    candidates = [
        Path(sysconfig.get_paths()[k]) / "cmeel.prefix/share/example-robot-data/robots"
        for k in ("purelib", "platlib", "data")
    ]
    for c in candidates:
        if (c / URDF_RELPATH).is_file():
            return c
    raise StairclimbError(
        "example-robot-data not found (looked in "
        + ", ".join(str(c) for c in candidates)
        + "); install it with `pip install example-robot-data`"
    )


@functools.cache
def g1_urdf() -> str:
    """G1 URDF text with absolute mesh paths and the frames placo needs."""
    robots = example_robot_data_dir()
    text = (robots / URDF_RELPATH).read_text()
    text = text.replace("package://example-robot-data/robots/", f"{robots}/")
    root = ET.fromstring(text)
    sx, sy, sz = SOLE_OFFSET
    for name, parent, xyz in (
        ("left_foot", "left_ankle_roll_link", f"{sx} {sy} {sz}"),
        ("right_foot", "right_ankle_roll_link", f"{sx} {sy} {sz}"),
        ("trunk", "pelvis", "0 0 0"),
    ):
        ET.SubElement(root, "link", name=name)
        joint = ET.SubElement(root, "joint", name=f"{name}_frame", type="fixed")
        ET.SubElement(joint, "origin", xyz=xyz, rpy="0 0 0")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=name)
    return ET.tostring(root, encoding="unicode")


def joint_efforts() -> dict[str, float]:
    """URDF effort limit per actuated joint [N m]."""
    root = ET.fromstring(g1_urdf())
    out = {}
    for j in root.iter("joint"):
        limit = j.find("limit")
        if j.get("type") == "revolute" and limit is not None:
            out[j.get("name")] = float(limit.get("effort"))
    return out


@dataclass(frozen=True, kw_only=True)
class RobotConfig:
    """Physical parameters of the simulated G1 (also used for disturbance experiments)."""

    armature: float = 0.02
    """Rotor inertia added to every joint [kg m^2]."""
    joint_damping: float = 0.1
    """Viscous damping of every joint [N m s / rad]."""
    foot_friction: float = 1.0
    """Sliding friction coefficient of the soles."""
    torque_limit_scale: float = 1.0
    """Fraction of the URDF effort available to the actuators, in (0, 1]."""
    trunk_mass_scale: float = 1.0
    """Multiplier on the torso's mass (model error experiments), in [0.5, 1.5]."""
    lidar_kp: float = 5.0
    """Position gain of the nodding joint [N m / rad]."""
    lidar_kv: float = 0.3
    """Damping of the nodding joint [N m s / rad]."""

    def __post_init__(self):
        checks = {
            "armature": (self.armature, 0.0, 1.0),
            "joint_damping": (self.joint_damping, 0.0, 50.0),
            "foot_friction": (self.foot_friction, 0.05, 3.0),
            "torque_limit_scale": (self.torque_limit_scale, 0.05, 1.0),
            "trunk_mass_scale": (self.trunk_mass_scale, 0.5, 1.5),
            "lidar_kp": (self.lidar_kp, 0.01, 1000.0),
            "lidar_kv": (self.lidar_kv, 0.0, 100.0),
        }
        for name, (v, lo, hi) in checks.items():
            check_range(f"robot.{name}", v, lo, hi)


def _camera_xyaxes(pitch_down_deg: float) -> list[float]:
    """MuJoCo camera axes looking along body +x tilted down (camera looks along its -z)."""
    a = math.radians(pitch_down_deg)
    return [0.0, -1.0, 0.0, math.sin(a), 0.0, math.cos(a)]


def build_robot(config: RobotConfig | None = None) -> mujoco.MjSpec:
    """MuJoCo spec of the G1 with soles, actuators and head sensors (not yet in a scene)."""
    config = config or RobotConfig()
    robots = example_robot_data_dir()
    tag = (
        f'<mujoco><compiler meshdir="{robots}/g1_description/meshes" '
        'discardvisual="false" fusestatic="false" balanceinertia="true"/></mujoco>'
    )
    text = re.sub(r"(<robot[^>]*>)", r"\1" + tag, g1_urdf(), count=1)
    spec = mujoco.MjSpec.from_string(text)
    spec.body("pelvis").add_freejoint(name="floating_base")

    for geom in list(spec.geoms):
        if geom.contype == 0 and geom.conaffinity == 0:
            geom.group = GROUP_ROBOT_VISUAL
            continue
        if geom.parent.name.endswith("ankle_roll_link"):
            spec.delete(geom)  # replaced by a box sole below
            continue
        geom.group = GROUP_ROBOT_COLLISION
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY

    sx, sy, sz = SOLE_OFFSET
    for side in ("left", "right"):
        spec.body(f"{side}_ankle_roll_link").add_geom(
            name=f"{side}_sole",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[SOLE_SIZE[0] / 2, SOLE_SIZE[1] / 2, SOLE_THICKNESS / 2],
            pos=[sx, sy, sz + SOLE_THICKNESS / 2],
            friction=[config.foot_friction, 0.02, 0.001],
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            group=GROUP_ROBOT_COLLISION,
            rgba=[0.2, 0.2, 0.2, 1],
        )
        spec.body(f"{side}_foot").add_site(name=f"{side}_foot", size=[0.01, 0.01, 0.01])

    if config.trunk_mass_scale != 1.0:
        torso = spec.body("torso_link")
        torso.mass *= config.trunk_mass_scale
        torso.inertia = [v * config.trunk_mass_scale for v in torso.inertia]

    efforts = joint_efforts()
    for joint in spec.joints:
        if joint.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        joint.armature = config.armature
        joint.damping = [config.joint_damping, 0.0, 0.0]
        limit = efforts[joint.name] * config.torque_limit_scale
        spec.add_actuator(
            name=joint.name,
            target=joint.name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrlrange=[-limit, limit],
            ctrllimited=True,
            forcerange=[-limit, limit],
            forcelimited=True,
        )
    _add_head_sensors(spec, config)
    return spec


def _add_head_sensors(spec: mujoco.MjSpec, config: RobotConfig) -> None:
    torso = spec.body("torso_link")
    mount = torso.add_body(name="lidar_mount", pos=list(LIDAR_MOUNT_POS))
    mount.add_joint(
        name="lidar_pitch",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0, 1, 0],
        range=list(LIDAR_PITCH_RANGE),
        limited=True,
        armature=1e-4,
        damping=[config.lidar_kv, 0.0, 0.0],
    )
    mount.add_geom(
        name="lidar_body",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(LIDAR_BOX_HALF),
        mass=LIDAR_MASS,
        contype=0,
        conaffinity=0,
        group=GROUP_ROBOT_VISUAL,
        rgba=[0.1, 0.1, 0.12, 1],
    )
    # Scan plane = the site's x-y plane; beams leave the front face of the box.
    mount.add_site(name="lidar", pos=[LIDAR_BOX_HALF[0], 0, 0], size=[0.005, 0.005, 0.005])
    spec.add_actuator(
        name="lidar_pitch",
        target="lidar_pitch",
        trntype=mujoco.mjtTrn.mjTRN_JOINT,
        gaintype=mujoco.mjtGain.mjGAIN_FIXED,
        gainprm=[config.lidar_kp] + [0] * 9,
        biastype=mujoco.mjtBias.mjBIAS_AFFINE,
        biasprm=[0, -config.lidar_kp, 0] + [0] * 7,
        ctrlrange=list(LIDAR_PITCH_RANGE),
        ctrllimited=True,
    )
    x, _, z = STEREO_POS
    for name, y in (("stereo_left", STEREO_BASELINE / 2), ("stereo_right", -STEREO_BASELINE / 2)):
        torso.add_camera(
            name=name,
            pos=[x, y, z],
            xyaxes=_camera_xyaxes(STEREO_PITCH_DEG),
            fovy=STEREO_FOVY_DEG,
        )


# placo warns about frames it looks up by name that the G1 does not have; neither is used
# here (feet spacing is set explicitly in the walk parameters, the head camera is not placo's).
_HARMLESS_PLACO_WARNINGS = (
    "Can't find trunk frames in the model",
    "Can't find head frames in the model",
)


def make_placo_robot():
    """placo ``HumanoidRobot`` on the same URDF (with frames left_foot, right_foot, trunk).

    placo prints two warnings from C++ while loading (see ``_HARMLESS_PLACO_WARNINGS``);
    they are filtered out, anything else it prints is passed through to stderr.
    """
    import os
    import sys
    import tempfile

    import placo

    robots = example_robot_data_dir()
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile(mode="w+b") as captured:
        saved = os.dup(1), os.dup(2)
        try:
            os.dup2(captured.fileno(), 1)
            os.dup2(captured.fileno(), 2)
            robot = placo.HumanoidRobot(
                str(robots / "g1_description/urdf"), placo.Flags.ignore_collisions, g1_urdf()
            )
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        captured.seek(0)
        for line in captured.read().decode(errors="replace").splitlines():
            if line.strip() and not any(w in line for w in _HARMLESS_PLACO_WARNINGS):
                print(line, file=sys.stderr)
    return robot


STAND_JOINTS: dict[str, float] = {
    "left_hip_pitch_joint": -0.35,
    "left_knee_joint": 0.7,
    "left_ankle_pitch_joint": -0.35,
    "right_hip_pitch_joint": -0.35,
    "right_knee_joint": 0.7,
    "right_ankle_pitch_joint": -0.35,
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
    "left_elbow_joint": 0.6,
    "right_elbow_joint": 0.6,
}
"""A knees-bent standing posture [rad]; unlisted joints are 0."""


def stand_qpos(model: mujoco.MjModel, base_xy_yaw=(0.0, 0.0, 0.0)) -> np.ndarray:
    """qpos with the stand posture and the soles resting on z = 0 at the given base xy/yaw."""
    data = mujoco.MjData(model)
    q = model.qpos0.copy()
    for name, value in STAND_JOINTS.items():
        q[model.joint(name).qposadr[0]] = value
    x, y, yaw = base_xy_yaw
    adr = model.joint("floating_base").qposadr[0]
    q[adr : adr + 3] = [x, y, 0.0]
    q[adr + 3 : adr + 7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    sole_bottom = data.site("left_foot").xpos[2]
    q[adr + 2] = -sole_bottom
    return q
