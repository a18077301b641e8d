"""Gymnasium environment ``StairClimb-v0``: the G1 climbing the staircase, residual torques.

Each step advances ``control_periods`` ticks of the built-in whole-body controller (which
tracks a walk plan onto the landing) and adds the action to its torques:

    tau = tau_controller + action * residual_scale * tau_max      (action_mode="residual")
    tau = action * tau_max                                          (action_mode="torque")

so the zero action is the built-in climb. The stair model the plan and the observation
use comes from ``perception``: the ground truth (default, fast), or one lidar sweep with
scan-line grouping taken while standing at reset, perceived as the mission perceives its
first scan (:func:`sim.scan_perception.perceive_scan`, the one call path of both: outlier
filter, perception registered on the soles, fusion). The plan is made once per episode;
rescanning during an episode is what ``stairclimb climb`` does and is not part of this
env.

Observation (float64): joint positions (29) and velocities (29), base orientation as a
wxyz quaternion (4) and local angular velocity (3), sole contact flags (2), then the
perceived treads relative to the robot (``max_treads`` rows of dx, dy, dz in the base yaw
frame, yaw difference, depth, width, valid), zero-padded.

Reward (named terms in ``info["reward_terms"]``, summing exactly to the reward):
``progress`` = w_p * increase of the highest surface both soles stand over [m],
``height`` = w_h * increase of the CoM height [m], ``upright`` = w_u * cos(pelvis tilt) * dt,
``effort`` = -w_e * mean((tau / tau_max)^2) * dt.
Terminated on a fall or after holding the landing for ``hold_top_s``; truncated at
``time_limit_s`` of simulated time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import mujoco
import numpy as np

from models.errors import ConfigError, PerceptionError
from models.scene import SceneSpec
from models.validate import check_range
from perception.fusion import FusionConfig
from perception.outliers import OutlierConfig
from planning.footsteps import FootstepConfig, plan_footsteps
from planning.walk import WalkConfig, WalkPlan
from sim.controller import ControllerConfig, WholeBodyController
from sim.world import World

ENV_ID = "StairClimb-v0"
ROW = 7  # Features per perceived tread in the observation.
OBS_BOUND = 1e4  # |observation| bound: positions [m, rad], velocities [m/s, rad/s].


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Settings of :class:`StairClimbEnv`."""

    scene: SceneSpec = SceneSpec()
    perception: Literal["ground_truth", "lidar"] = "ground_truth"
    """Where the stair model comes from (see the module docstring)."""
    outlier_filter: bool = True
    """Lidar reset: remove isolated returns first (as ``mission.outlier_filter``)."""
    outliers: OutlierConfig = OutlierConfig()
    """Lidar reset: thresholds of the outlier filter (as the run config's ``outliers``)."""
    fusion: FusionConfig = FusionConfig()
    """Lidar reset: fusion tolerances (as the run config's ``fusion``; one scan is fused
    into no earlier model, which completes narrow treads and mends shared edges)."""
    action_mode: Literal["residual", "torque"] = "residual"
    residual_scale: float = 0.2
    """Residual torques at |action| = 1, as a fraction of each joint's effort limit."""
    control_periods: int = 5
    """Controller ticks per env step (5 ticks at 250 Hz: 20 ms)."""
    max_treads: int = 16
    """Perceived treads in the observation (padded with zeros)."""
    time_limit_s: float = 90.0
    hold_top_s: float = 2.0
    w_progress: float = 10.0
    w_height: float = 5.0
    w_upright: float = 1.0
    w_effort: float = 0.1

    def __post_init__(self):
        if self.perception not in ("ground_truth", "lidar"):
            raise ConfigError("env.perception", self.perception, "'ground_truth' or 'lidar'")
        if not isinstance(self.outlier_filter, bool):
            raise ConfigError("env.outlier_filter", self.outlier_filter, "true or false")
        if self.action_mode not in ("residual", "torque"):
            raise ConfigError("env.action_mode", self.action_mode, "'residual' or 'torque'")
        if not (isinstance(self.control_periods, int) and 1 <= self.control_periods <= 100):
            raise ConfigError("env.control_periods", self.control_periods, "integer in [1, 100]")
        if not (isinstance(self.max_treads, int) and 1 <= self.max_treads <= 64):
            raise ConfigError("env.max_treads", self.max_treads, "integer in [1, 64]")
        for name in (
            "residual_scale",
            "time_limit_s",
            "hold_top_s",
            "w_progress",
            "w_height",
            "w_upright",
            "w_effort",
        ):
            check_range(f"env.{name}", getattr(self, name), 0, math.inf)


class StairClimbEnv(gym.Env):
    """See the module docstring."""

    metadata = {"render_modes": ["rgb_array", "depth_array"], "render_fps": 50}

    def __init__(
        self,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
        camera: str = "chase",
    ):
        self.config = cfg = config or EnvConfig()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", render_mode, f"one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.world = World(cfg.scene)
        self.controller = WholeBodyController(self.world.model, ControllerConfig())
        m = self.world.model
        self._act = self.controller._act
        self._tau_max = m.actuator_ctrlrange[self._act, 1].copy()
        self._qadr = self.controller._mj_q
        self._vadr = self.controller._mj_v
        self._soles = (m.geom("left_sole").id, m.geom("right_sole").id)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self._dt)))
        n = len(self._act)
        obs_dim = 2 * n + 4 + 3 + 2 + ROW * cfg.max_treads
        # Finite bounds, loose enough for any state short of a broken simulation.
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (obs_dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (n,), np.float32)
        self._renderer = None
        self._size = (height, width)
        self._camera = camera
        self._plan = None
        self._model = None
        self._treads_obs = np.zeros(ROW * cfg.max_treads)

    @property
    def _dt(self) -> float:
        return self.config.control_periods * self.controller.period

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        w = self.world
        w.reset()
        self.controller.last_tau[:] = 0.0
        if self.config.perception == "lidar":
            self._model = self._scan_model()
        else:
            self._model = w.stair_model
        steps = plan_footsteps(
            self._model, w.T_world_foot("left"), w.T_world_foot("right"), FootstepConfig()
        )
        self._plan = WalkPlan(
            steps, w.p_world_com, t_start=w.time, config=WalkConfig(), robot=self.controller.robot
        )
        self._t0 = w.time
        self._best_surface = self._surface_height()
        self._com_z = float(w.p_world_com[2])
        self._top_since = None
        return self._observation(), self._info({})

    def step(self, action):
        cfg, w = self.config, self.world
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        effort = 0.0
        for _ in range(cfg.control_periods):
            if cfg.action_mode == "residual":
                tau = self.controller.compute(w.data, self._plan.targets(w.time))
                tau = tau + a * cfg.residual_scale * self._tau_max
            else:
                tau = a * self._tau_max
            tau = np.clip(tau, -self._tau_max, self._tau_max)
            w.data.ctrl[self._act] = tau
            w.step(self.controller.substeps)
            effort += float(np.mean((tau / self._tau_max) ** 2))
            if w.failure() is not None:
                break
        dt = self._dt
        surface = self._surface_height()
        com_z = float(w.p_world_com[2])
        terms = {
            "progress": cfg.w_progress * max(0.0, surface - self._best_surface),
            "height": cfg.w_height * (com_z - self._com_z),
            "upright": cfg.w_upright * math.cos(math.radians(w.pelvis_tilt_deg())) * dt,
            "effort": -cfg.w_effort * effort / cfg.control_periods * dt,
        }
        self._best_surface = max(self._best_surface, surface)
        self._com_z = com_z
        reward = float(sum(terms.values()))
        failure = w.failure()
        reached = False
        if failure is None and w.on_landing():
            self._top_since = w.time if self._top_since is None else self._top_since
            reached = w.time - self._top_since >= cfg.hold_top_s
        else:
            self._top_since = None
        terminated = failure is not None or reached
        truncated = not terminated and (w.time - self._t0) >= cfg.time_limit_s
        info = self._info(terms, failure=failure, reached_top=reached)
        return self._observation(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.world.model, *self._size)
        if self.render_mode == "depth_array":
            self._renderer.enable_depth_rendering()
        else:
            self._renderer.disable_depth_rendering()
        from sim.video import hull_scene_option

        self._renderer.update_scene(
            self.world.data, camera=self._camera, scene_option=hull_scene_option()
        )
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ pieces
    def _scan_model(self):
        """The stair model of one standing lidar sweep, perceived as the mission's first
        scan is (:func:`sim.scan_perception.perceive_scan`; default perception settings)."""
        from perception.pipeline import PerceptionConfig  # imported on use: cheap gym.make
        from sim.lidar import LidarConfig
        from sim.scan_perception import perceive_scan
        from sim.scanning import stand_and_scan

        cfg = self.config
        scan = stand_and_scan(
            self.world, self.controller, lidar=LidarConfig(), stereo=None, rng=self.np_random
        )
        soles = np.stack([self.world.T_world_foot(s) for s in ("left", "right")])
        seen = perceive_scan(
            scan.clouds,
            perception=PerceptionConfig(),
            outliers=cfg.outliers if cfg.outlier_filter else None,
            fusion=cfg.fusion,
            T_world_soles=soles,
            previous=None,
        )
        if not seen.usable:
            reasons = "; ".join(c.result.reason for c in seen.clouds if c.result.reason)
            raise PerceptionError(f"the reset scan gave no stair model: {reasons}")
        return seen.model

    def _surface_height(self) -> float:
        w = self.world
        i = w.highest_tread_reached()
        return w.stair_model.surfaces[i].height if i >= 0 else 0.0

    def _contacts(self) -> np.ndarray:
        d = self.world.data
        flags = np.zeros(2)
        for k in range(d.ncon):
            c = d.contact[k]
            for j, g in enumerate(self._soles):
                if g in (c.geom1, c.geom2):
                    flags[j] = 1.0
        return flags

    def _observation(self) -> np.ndarray:
        d, w = self.world.data, self.world
        base = w.model.joint("floating_base")
        qa, va = base.qposadr[0], base.dofadr[0]
        T = w.T_world_pelvis
        yaw = math.atan2(T[1, 0], T[0, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        rows = np.zeros((self.config.max_treads, ROW))
        for k, t in enumerate(self._model.surfaces[: self.config.max_treads]):
            dx, dy, dz = t.center - T[:3, 3]
            dyaw = math.atan2(math.sin(t.yaw - yaw), math.cos(t.yaw - yaw))
            rows[k] = (c * dx + s * dy, -s * dx + c * dy, dz, dyaw, t.depth, t.width, 1.0)
        return np.concatenate(
            [
                d.qpos[self._qadr],
                d.qvel[self._vadr],
                d.qpos[qa + 3 : qa + 7],
                d.qvel[va + 3 : va + 6],
                self._contacts(),
                rows.ravel(),
            ]
        ).astype(np.float64)

    def _info(self, terms: dict, **extra: Any) -> dict:
        w = self.world
        return {
            "reward_terms": dict(terms),
            "sim_time_s": w.time,
            "treads_reached": min(w.highest_tread_reached() + 1, len(w.stair_model.treads)),
            **extra,
        }


def register_envs() -> None:
    """Register ``StairClimb-v0`` with gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="sim.env:StairClimbEnv",
            max_episode_steps=None,
            disable_env_checker=False,
        )


register_envs()
