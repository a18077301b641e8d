"""The full scene: textured floor, staircase and landing, clutter, lights and the G1.

Built with ``mujoco.MjSpec`` (never hand-written XML). The robot spec is the root; the
world geometry is added to its world body. ``<statistic extent>`` and
``<visual><map znear zfar>`` are set explicitly so depth renders do not depend on the
scene's content. The keyframe ``start`` has the robot standing ``start_distance`` in
front of the first riser (sole centres at x = -start_distance), facing up the stairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco

from models.robot import RobotConfig, build_robot, stand_qpos
from models.staircase import StairSpec, add_staircase
from models.validate import check_range

TIMESTEP = 0.002  # Physics step [s].
EXTENT = 6.0  # <statistic extent> [m]
ZNEAR = 0.01  # Near clip as a fraction of extent: 6 cm [-].
ZFAR = 10.0  # Far clip as a multiple of extent: 60 m [-].


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """What goes into the scene besides the staircase and the robot's physics."""

    start_distance: float = 0.7
    """Distance of the robot's sole centres in front of the first riser [m]."""
    clutter: bool = True
    """Boxes on the floor beside the stairs (distractors for perception)."""

    def __post_init__(self):
        check_range("scene.start_distance", self.start_distance, 0.3, 3.0, unit="m")


@dataclass(frozen=True, kw_only=True)
class SceneSpec:
    """Everything needed to build a scene."""

    stairs: StairSpec = field(default_factory=StairSpec)
    robot: RobotConfig = field(default_factory=RobotConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)


def _add_assets(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="floor_tex",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        mark=mujoco.mjtMark.mjMARK_RANDOM,
        random=0.25,
        rgb1=[0.35, 0.38, 0.42],
        rgb2=[0.25, 0.27, 0.3],
        markrgb=[0.9, 0.9, 0.9],
        width=512,
        height=512,
    )
    spec.add_material(name="floor_mat", texrepeat=[8, 8], texuniform=True, reflectance=0.0)
    spec.materials[-1].textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spec.add_texture(
        name="stair_tex",
        type=mujoco.mjtTexture.mjTEXTURE_CUBE,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
        mark=mujoco.mjtMark.mjMARK_RANDOM,
        random=0.35,
        rgb1=[0.62, 0.5, 0.38],
        rgb2=[0.62, 0.5, 0.38],
        markrgb=[0.15, 0.1, 0.08],
        width=256,
        height=256,
    )
    spec.add_material(name="stair_mat", texrepeat=[3, 3], texuniform=True)
    spec.materials[-1].textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "stair_tex"
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.6, 0.75, 0.9],
        rgb2=[0.1, 0.15, 0.25],
        width=256,
        height=256,
    )


def build_scene(scene: SceneSpec | None = None) -> mujoco.MjSpec:
    """Compose floor, staircase, clutter, lights, cameras and the robot into one spec."""
    scene = scene or SceneSpec()
    spec = build_robot(scene.robot)
    spec.modelname = "stairclimb"
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.stat.extent = EXTENT
    spec.stat.center = [1.0, 0.5, 0.8]
    spec.visual.map.znear = ZNEAR
    spec.visual.map.zfar = ZFAR
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.visual.quality.shadowsize = 2048
    spec.visual.quality.offsamples = 0  # no MSAA: on llvmpipe it costs more than shadows
    _add_assets(spec)
    world = spec.worldbody
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        material="floor_mat",
    )
    add_staircase(scene.stairs, spec, material="stair_mat")
    if scene.scene.clutter:
        for k, (x, y, sx, sy, sz) in enumerate(
            [(-0.6, -1.1, 0.2, 0.15, 0.15), (0.4, -1.2, 0.15, 0.3, 0.25)]
        ):
            if scene.stairs.turn == "right":
                y = -y
            world.add_geom(
                name=f"clutter_{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[sx, sy, sz],
                pos=[x, y, sz],
                rgba=[0.3, 0.45, 0.6, 1],
            )
    world.add_light(
        name="sun",
        pos=[0, 0, 6],
        dir=[0.3, 0.2, -1],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.7, 0.7, 0.7],
        specular=[0.1, 0.1, 0.1],
        castshadow=True,
    )
    world.add_light(
        name="fill", pos=[-2, -2, 4], dir=[0.4, 0.4, -0.6], diffuse=[0.35] * 3, castshadow=False
    )
    spec.body("pelvis").add_camera(
        name="chase",
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=[-2.0, -1.8, 2.0],
        xyaxes=[0.671, -0.741, 0, 0.425, 0.385, 0.819],
        fovy=55,
    )
    world.add_camera(
        name="overview", pos=[-2.4, -2.6, 3.0], xyaxes=[0.74, -0.67, 0, 0.38, 0.42, 0.82], fovy=55
    )
    # Start keyframe: compiled once to get the stand posture on the floor.
    model = spec.compile()
    foot_dx = 0.048  # sole centre ahead of the pelvis in the stand posture [m]
    q = stand_qpos(model, (-scene.scene.start_distance - foot_dx, 0.0, 0.0))
    spec.add_key(name="start", qpos=q.tolist(), ctrl=[0.0] * model.nu)
    return spec


def reset_to_start(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Put ``data`` at the keyframe ``start`` (standing before the stairs), kinematics updated."""
    mujoco.mj_resetDataKeyframe(model, data, model.key("start").id)
    mujoco.mj_forward(model, data)


def start_data(model: mujoco.MjModel) -> mujoco.MjData:
    """A new ``MjData`` at the keyframe ``start`` (see :func:`reset_to_start`)."""
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    return data


def compile_scene(scene: SceneSpec | None = None) -> mujoco.MjModel:
    """Compiled model of :func:`build_scene`."""
    return build_scene(scene).compile()
