"""Physical disturbances for robustness experiments: a horizontal push on the pelvis.

A push is the one external force this project ever applies besides gravity, contacts and
the robot's own actuators, and only when a run's config has a ``disturbance`` section
(:class:`PushConfig`; default: none). It is written to ``data.xfrc_applied`` of the
pelvis body (a force at the body's centre of mass, no torque) and cleared when the push
ends. :func:`sim.climb.climb` drives it every control period through :class:`Pusher`,
telling it which foot swings so that a push can be timed "during the n-th single-support
phase".

The force is updated once per control period (``1 / controller.rate_hz``): it starts
at the first control tick at or after the onset, and the last period of the push gets
the force scaled to the time left, so the impulse is exactly ``force_n * duration_s``
while the push may last up to one period longer. :attr:`Pusher.events` records the
applied force vector, start, end and impulse.

:func:`largest_push` bisects over the force of a push (fixed duration and direction) for
the largest one a ground-truth climb survives (reaches the top).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from models.errors import ConfigError
from models.validate import check_range

MAX_FORCE = 1e7  # Largest accepted push force [N]; absurd on purpose (instability tests).
_EPS = 1e-9  # Time comparison slack [s].


@dataclass(frozen=True, kw_only=True)
class PushConfig:
    """A horizontal push on the pelvis, at one moment of the run.

    Exactly one trigger is used: ``single_support`` (default: the first single-support
    phase) or ``at_time_s`` (then ``single_support`` must be null).
    """

    force_n: float = 20.0
    """Magnitude of the force [N], in (0, 1e7] (above ~1e3 N only to provoke instability)."""
    duration_s: float = 0.1
    """How long the force acts [s], in (0, 5]; rounded up to whole control periods."""
    direction_deg: float = 90.0
    """Direction in the horizontal plane relative to the pelvis heading at the push onset
    [deg]: 0 forward, 90 to the robot's left, 180 backward, -90 to its right."""
    single_support: int | None = 1
    """Push during the n-th single-support phase of the walk (1-based, counted over the run)."""
    delay_s: float = 0.3
    """Onset after the start of that single-support phase [s]."""
    at_time_s: float | None = None
    """Push at this simulated time instead [s] (the first control tick at or after it)."""

    def __post_init__(self):
        check_range("disturbance.force_n", self.force_n, 0.0, MAX_FORCE, lo_open=True)
        check_range("disturbance.duration_s", self.duration_s, 0.0, 5.0, lo_open=True)
        check_range("disturbance.direction_deg", self.direction_deg, -360.0, 360.0)
        check_range("disturbance.delay_s", self.delay_s, 0.0, 5.0)
        n = self.single_support
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 1000):
            raise ConfigError("disturbance.single_support", n, "an integer in [1, 1000] or null")
        if self.at_time_s is not None:
            check_range("disturbance.at_time_s", self.at_time_s, 0.0, 3600.0)
        if (n is None) == (self.at_time_s is None):
            raise ConfigError(
                "disturbance.at_time_s",
                self.at_time_s,
                "exactly one trigger: either single_support (n-th phase) or at_time_s "
                "(then set disturbance.single_support=null)",
            )


class Pusher:
    """Applies one :class:`PushConfig` to a world; call :meth:`tick` every control period.

    Args:
        world: The :class:`sim.world.World` whose pelvis is pushed.
        config: The push.
    """

    def __init__(self, world, config: PushConfig):
        self.world = world
        self.config = config
        self.body = world.model.body("pelvis").id
        self.phases_seen = 0
        """Single-support phases counted so far."""
        self.events: list[dict] = []
        """Applied pushes: ``{"t_start", "t_end", "swing", "force_world", "impulse"}``
        [s, s, -, N, N s]
        (``impulse`` is only counted when :meth:`tick` is given the period)."""
        self._last_phase_start: float | None = None
        self._t_onset: float | None = None
        self._t_off: float | None = None
        self._done = False

    @property
    def active(self) -> bool:
        """The force is being applied."""
        return self._t_off is not None and not self._done

    def tick(
        self,
        swing: str | None = None,
        phase_start: float | None = None,
        period: float | None = None,
    ) -> None:
        """Update the applied force for the control period that starts now.

        Args:
            swing: The swinging foot of the current walk phase (None: double support).
            phase_start: Start time of the current walk phase [s].
            period: Length of the control period that starts now [s]; when given, the
                last period of the push gets the force scaled to the time left, so the
                impulse is exactly ``force_n * duration_s``.
        """
        if self._done:
            return
        cfg, t = self.config, self.world.time
        if self._t_onset is None:
            if cfg.at_time_s is not None:
                self._t_onset = cfg.at_time_s
            elif swing is not None and phase_start != self._last_phase_start:
                self._last_phase_start = phase_start
                self.phases_seen += 1
                if self.phases_seen == cfg.single_support:
                    start = t if phase_start is None else phase_start
                    self._t_onset = start + cfg.delay_s
        if self._t_onset is None or t < self._t_onset - _EPS:
            return
        xfrc = self.world.data.xfrc_applied
        if self._t_off is None:
            self._t_off = t + cfg.duration_s
            R = self.world.T_world_pelvis[:3, :3]
            yaw = math.atan2(R[1, 0], R[0, 0]) + math.radians(cfg.direction_deg)
            self._force = cfg.force_n * np.array([math.cos(yaw), math.sin(yaw), 0.0])
            self.events.append(
                {
                    "t_start": t,
                    "t_end": None,
                    "swing": swing,
                    "force_world": self._force.tolist(),
                    "impulse": 0.0,
                }
            )
        left = self._t_off - t
        if left <= _EPS:
            xfrc[self.body] = 0.0
            self.events[-1]["t_end"] = t
            self._done = True
            return
        share = 1.0 if period is None or left >= period - _EPS else left / period
        xfrc[self.body, :3] = share * self._force
        xfrc[self.body, 3:] = 0.0
        if period is not None:
            self.events[-1]["impulse"] += share * cfg.force_n * period

    def release(self) -> None:
        """Remove the force now (e.g. when a climb ends during the push)."""
        if self.active:
            self.world.data.xfrc_applied[self.body] = 0.0


_PUSHERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def pusher_for(world, config: PushConfig) -> Pusher:
    """The :class:`Pusher` of ``world`` for ``config``, kept across calls (mission legs).

    The n-th single-support phase counts over the whole run, not per climb call.
    """
    p = _PUSHERS.get(world)
    if p is None or p.config != config:
        p = _PUSHERS[world] = Pusher(world, config)
    return p


def push_outcome(config, push: PushConfig | None, *, model=None) -> dict:
    """One ground-truth climb of ``config``'s scene with ``push``; a JSON-able outcome.

    Args:
        config: A :class:`sim.config.Config` (its ``disturbance`` is replaced by ``push``).
        push: The push (None: undisturbed).
        model: An already compiled ``MjModel`` of ``config.scene_spec`` (saves compiling).
    """
    from sim.climb import climb
    from sim.world import World

    world = World(config.scene_spec, fall=config.fall, model=model)
    cfg = replace(config.climb, disturbance=push)
    result = climb(world, world.stair_model, cfg)
    pusher = _PUSHERS.get(world)
    return {
        "force_n": None if push is None else push.force_n,
        "reached_top": result.reached_top,
        "fell": result.fell,
        "reason": result.reason,
        "treads_reached": result.treads_reached,
        "sim_time_s": round(result.sim_time_s, 3),
        "pushes": [] if pusher is None else pusher.events,
    }


def largest_push(
    config,
    push: PushConfig,
    *,
    lo: float = 0.0,
    hi: float = 400.0,
    iterations: int = 7,
    log: Callable[[dict], None] | None = None,
) -> tuple[float, float, list[dict]]:
    """Bisection over the push force for the largest push a ground-truth climb survives.

    Assumes survival is monotone in the force (a larger push of the same duration and
    direction is never easier). ``hi`` is tried first; if it survives it is returned.

    Args:
        config: The run config (scene, robot, walking, controller).
        push: Duration, direction and trigger of the push (its force is varied).
        lo: A force known to be survived [N] (0: no push).
        hi: A force expected to topple the robot [N].
        iterations: Bisection steps after the ``hi`` probe; the bracket shrinks to
            ``(hi - lo) / 2**iterations``.
        log: Called with each trial's outcome.

    Returns:
        ``(survived, failed, trials)``: the largest force survived, the smallest force
        that failed (``inf`` if none did) [N], and every trial's outcome.
    """
    from models.scene import build_scene

    model = build_scene(config.scene_spec).compile()
    trials = []

    def survives(force: float) -> bool:
        out = push_outcome(config, replace(push, force_n=force), model=model)
        trials.append(out)
        if log is not None:
            log(out)
        return out["reached_top"]

    if survives(hi):
        return hi, math.inf, trials
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if survives(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, trials


def main(argv: list[str] | None = None) -> int:
    """``python -m sim.disturbances``: bisect the largest push survived; prints JSON lines."""
    import argparse
    import json

    from sim.config import load_config

    ap = argparse.ArgumentParser(prog="python -m sim.disturbances", description=main.__doc__)
    ap.add_argument("--config", default=None, help="YAML run config")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--direction-deg", type=float, default=90.0)
    ap.add_argument("--duration-s", type=float, default=0.1)
    ap.add_argument("--hi", type=float, default=400.0, help="force expected to topple [N]")
    ap.add_argument("--iterations", type=int, default=7)
    args = ap.parse_args(argv)
    config = load_config(args.config, args.overrides)
    push = config.disturbance or PushConfig()
    push = replace(push, direction_deg=args.direction_deg, duration_s=args.duration_s)
    ok, bad, _ = largest_push(
        config,
        push,
        hi=args.hi,
        iterations=args.iterations,
        log=lambda out: print(json.dumps(out), flush=True),
    )
    print(json.dumps({"largest_survived_n": ok, "smallest_failed_n": bad, "push": vars(push)}))
    return 0


if __name__ == "__main__":  # run the imported module, so climb() and main share _PUSHERS
    from sim.disturbances import main as _main

    raise SystemExit(_main())


__all__ = ["PushConfig", "Pusher", "largest_push", "push_outcome", "pusher_for"]
