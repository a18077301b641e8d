"""The one config tree of a run, loadable from YAML and overridable with ``--set KEY=VALUE``.

Each section is the frozen, validated config of the layer that uses it; this module only
assembles them. ``load_config("run.yaml", ["stairs.rise=0.1"])`` returns a :class:`Config`
or raises :class:`~models.errors.ConfigError` naming the bad key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from models.config_io import from_dict, load_yaml, merge, parse_overrides, to_dict
from models.robot import RobotConfig
from models.scene import SceneConfig, SceneSpec
from models.staircase import StairSpec
from models.validate import check_integer
from perception.fusion import FusionConfig
from perception.outliers import OutlierConfig
from perception.pipeline import PerceptionConfig
from planning.footsteps import FootstepConfig
from planning.walk import WalkConfig
from sim.climb import ClimbConfig
from sim.controller import ControllerConfig
from sim.disturbances import PushConfig
from sim.lidar import LidarConfig
from sim.mission_config import MissionConfig
from sim.stereo import StereoConfig
from sim.world import FallConfig


@dataclass(frozen=True, kw_only=True)
class Config:
    """Everything that defines a run."""

    stairs: StairSpec = field(default_factory=StairSpec)
    robot: RobotConfig = field(default_factory=RobotConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    """Thresholds of the lidar outlier filter (on with ``mission.outlier_filter``)."""
    fusion: FusionConfig = field(default_factory=FusionConfig)
    """Tolerances of the fusion of each scan's model into the running one."""
    footsteps: FootstepConfig = field(default_factory=FootstepConfig)
    walking: WalkConfig = field(default_factory=WalkConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    fall: FallConfig = field(default_factory=FallConfig)
    disturbance: PushConfig | None = None
    """A push on the pelvis for robustness experiments (default: none)."""
    seed: int = 0
    """Seed of the run: every random draw (sensor noise, sampling) derives from it."""

    def __post_init__(self):
        from models.errors import ConfigError

        check_integer("seed", self.seed, 0)
        push, ss = self.disturbance, self.walking.single_support_duration
        if push is not None and push.single_support is not None and push.delay_s >= ss:
            raise ConfigError(
                "disturbance.delay_s",
                push.delay_s,
                f"less than walking.single_support_duration={ss} s (the push must start "
                "during the single-support phase)",
            )

    @property
    def scene_spec(self) -> SceneSpec:
        """The part of the config that defines the MuJoCo model."""
        return SceneSpec(stairs=self.stairs, robot=self.robot, scene=self.scene)

    @property
    def climb(self) -> ClimbConfig:
        """The sections :func:`sim.climb.climb` needs."""
        return ClimbConfig(
            footsteps=self.footsteps,
            walk=self.walking,
            controller=self.controller,
            hold_s=self.mission.hold_top_s,
            disturbance=self.disturbance,
        )

    def to_dict(self) -> dict:
        return to_dict(self)


def load_config(path: str | None = None, overrides: list[str] | None = None) -> Config:
    """Config from an optional YAML file plus ``KEY=VALUE`` overrides (YAML-typed values)."""
    data = load_yaml(path) if path else {}
    data = merge(data, parse_overrides(overrides or []))
    return from_dict(Config, data)
