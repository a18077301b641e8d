"""Climb a staircase in full physics: plan from the measured feet, track, judge the outcome.

:func:`climb` is what the CLI and the mission loop call. It plans footsteps
(:func:`planning.footsteps.plan_footsteps`) on the given stair model — ground truth or
perceived — from the *measured* sole poses, turns them into a timed walk
(:class:`planning.walk.WalkPlan`), and tracks it with the whole-body controller
(:class:`sim.controller.WholeBodyController`) at its control rate, checking for a fall
every control tick. Only gravity, contacts and the robot's own actuators act on it,
unless ``config.disturbance`` asks for a push (:mod:`sim.disturbances`).

Success ("reached the top") is judged on the world's ground truth, not on the model used
for planning: both soles resting on the landing (touching it, every sole corner inside
its polygon), pelvis upright, held for ``hold_s`` of simulated time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from models.geometry import StairModel
from models.validate import check_range
from planning.footsteps import FootstepConfig, plan_footsteps
from planning.walk import WalkConfig, WalkPlan
from sim.controller import ControllerConfig, WholeBodyController
from sim.disturbances import PushConfig, pusher_for
from sim.world import World


@dataclass(frozen=True, kw_only=True)
class ClimbConfig:
    """Everything :func:`climb` needs besides the world and the stair model."""

    footsteps: FootstepConfig = field(default_factory=FootstepConfig)
    """Footstep geometry."""
    walk: WalkConfig = field(default_factory=WalkConfig)
    """Walk timings and heights."""
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    """Whole-body controller gains and rate."""
    hold_s: float = 2.0
    """Time both soles must rest on the landing, upright, to count as the top [s]."""
    settle_s: float = 0.5
    """Balancing after a partial climb (``up_to_tread``) before returning [s]."""
    disturbance: PushConfig | None = None
    """A push on the pelvis (robustness experiments only; see :mod:`sim.disturbances`)."""

    def __post_init__(self):
        for name in ("hold_s", "settle_s"):
            check_range(f"climb.{name}", getattr(self, name), 0, 30, unit="s")


@dataclass(frozen=True, kw_only=True)
class ClimbResult:
    """Outcome of one :func:`climb` call."""

    reached_top: bool
    """Both soles on the landing, upright, for ``hold_s``."""
    fell: bool
    """The robot fell (or the simulation broke); see ``reason``."""
    reason: str
    """Why the climb ended."""
    treads_reached: int
    """Treads (excluding the landing) both feet have stood on, counted from the bottom."""
    num_treads: int
    """Treads in the world's staircase (excluding the landing)."""
    sim_time_s: float
    """Simulated time spent in this call [s]."""
    wall_time_s: float
    """Wall-clock time spent in this call [s]."""
    real_time_factor: float
    """``sim_time_s / wall_time_s``."""


Progress = Callable[[dict], None]


def _run(
    world,
    ctrl,
    target_fn,
    until: float,
    check: Callable[[], bool] | None = None,
    on_tick: Callable[[], None] | None = None,
):
    """Track ``target_fn(t)`` until ``until`` [s]; stop early on a fall or when ``check()``.

    ``on_tick()`` runs after every control period (video capture, viewer sync).
    """
    while world.time < until - 1e-9:
        ctrl.compute(world.data, target_fn(world.time))
        world.step(ctrl.substeps)
        if on_tick is not None:
            on_tick()
        reason = world.failure()
        if reason is not None:
            return reason
        if check is not None and check():
            return None
    return None


def balance(world: World, controller: WholeBodyController, duration_s: float) -> str | None:
    """Stand still (feet where they are) for ``duration_s`` [s], e.g. while scanning.

    Returns:
        The failure reason if the robot fell, else None.
    """
    targets = controller.stand_targets(world.data)
    return _run(world, controller, lambda _t: targets, world.time + duration_s)


def climb(
    world: World,
    stair_model: StairModel,
    config: ClimbConfig | None = None,
    *,
    up_to_tread: int | None = None,
    progress: Progress | None = None,
    controller: WholeBodyController | None = None,
    on_tick: Callable[[], None] | None = None,
) -> ClimbResult:
    """Walk up ``stair_model`` from the robot's measured stance.

    Args:
        world: The simulation (the robot anywhere on the floor or on a tread).
        stair_model: Model to plan on (ground truth or perceived).
        config: Footsteps, walk, controller and success settings.
        up_to_tread: Stop with both feet on this tread (None: go onto the landing).
        progress: Called about once per simulated second with ``{"t", "tread", "phase"}``.
        controller: A controller to reuse (built from ``config.controller`` when None).
        on_tick: Called after every control period (e.g. video capture).

    Returns:
        The outcome; ``reached_top`` is only ever True when the plan went to the landing.

    Raises:
        PlanningError: The model cannot be stepped on.
    """
    cfg = config or ClimbConfig()
    ctrl = controller or WholeBodyController(world.model, cfg.controller)
    wall0, t0 = time.perf_counter(), world.time
    steps = plan_footsteps(
        stair_model,
        world.T_world_foot("left"),
        world.T_world_foot("right"),
        cfg.footsteps,
        up_to_tread=up_to_tread,
    )
    if len(steps) < 3:
        # Already standing on the requested surface: nothing to walk, just hold still.
        steps = steps + [steps[0]]  # step in place with the first foot
    plan = WalkPlan(steps, world.p_world_com, t_start=world.time, config=cfg.walk, robot=ctrl.robot)
    to_landing = steps[-1].surface == len(stair_model.treads) and stair_model.landing is not None
    num_treads = len(world.stair_model.treads)

    next_report = [world.time]
    next_check = [world.time]
    best = [world.highest_tread_reached()]  # highest surface both feet stood on so far

    def targets(t):
        if t >= next_check[0]:  # a few times per step: the check loops over the treads
            next_check[0] += 0.25
            best[0] = max(best[0], world.highest_tread_reached())
        if progress is not None and t >= next_report[0]:
            next_report[0] += 1.0
            ph = plan.phase_at(t)
            progress({"t": t, "tread": best[0], "phase": ph.swing or "double"})
        return plan.targets(t)

    pusher = pusher_for(world, cfg.disturbance) if cfg.disturbance is not None else None
    if pusher is not None:
        user_tick = on_tick

        def push_tick() -> None:
            ph = plan.phase_at(world.time)
            pusher.tick(ph.swing, ph.t_start, ctrl.substeps * world.timestep)

        def on_tick() -> None:
            push_tick()
            if user_tick is not None:
                user_tick()

        push_tick()

    reason = _run(world, ctrl, targets, plan.t_end, on_tick=on_tick)
    reached = False
    if reason is None and to_landing:
        # Hold the final stance; the top counts once the soles stay on the landing hold_s.
        since = [None]

        def held() -> bool:
            if world.on_landing():
                since[0] = world.time if since[0] is None else since[0]
                return world.time - since[0] >= cfg.hold_s
            since[0] = None
            return False

        reason = _run(world, ctrl, targets, world.time + cfg.hold_s + 1.0, held, on_tick)
        reached = reason is None and since[0] is not None and world.time - since[0] >= cfg.hold_s
        if reason is None:
            reason = "reached the top" if reached else "soles not resting on the landing"
    elif reason is None:
        reason = _run(world, ctrl, targets, world.time + cfg.settle_s, on_tick=on_tick)
        if reason is None:
            reason = f"stopped at tread {up_to_tread} as asked"
    if pusher is not None:
        pusher.release()
    fell = world.failure() is not None
    best = max(best[0], world.highest_tread_reached())
    wall = time.perf_counter() - wall0
    sim = world.time - t0
    return ClimbResult(
        reached_top=reached,
        fell=fell,
        reason=reason,
        treads_reached=min(best + 1, num_treads),
        num_treads=num_treads,
        sim_time_s=sim,
        wall_time_s=wall,
        real_time_factor=sim / wall if wall > 0 else math.inf,
    )
