"""The closed-loop mission: scan, perceive, plan, climb about two treads, rescan, repeat.

As the reference humanoid did it (Oßwald et al. 2011, Sec. VII): starting in front of the
staircase the robot stands still and sweeps its head lidar (and captures stereo),
segments planes, reconstructs the stair model and fuses it with the earlier ones, plans
footsteps onto the perceived treads from where its feet actually are, climbs
``treads_per_scan`` treads, stops, and looks again, until it stands on the landing.
Ours: it climbs only onto trusted treads (:func:`sim.trust.distrust`: fused confidence;
width and depth near the other treads' medians; position consistency with the neighbouring
treads: rise, centre-to-centre going and sideways offset, no overlapping outlines). The
lidar never sees the tread right in front of the feet (its lowest scan plane meets the
stairs beyond it), so an untrusted tread is looked at again from two treads below it: a
leg ends two treads short of it, and a tread one or two above the feet is rescanned from
where the robot stands, at most ``untrusted_rescans`` times. If it is still untrusted the
robot climbs no farther than the tread below it and the mission stops with the reason
(``report.json`` ``reason``: which tread, why, after how many rescans) instead of stepping
onto it; only a next tread whose sole faults are a low confidence (never seen with a
riser) or a partial (narrower) outline, and that fits both its neighbours, is climbed
(:func:`sim.trust.vouched_by_neighbours`). And when the measured toe of the leading foot
stands within ``toe_clearance`` of the riser ahead (the previous leg placed it there: soles
land up to ~2 cm off their plan on a winder's inner end), the next leg leads with the other
foot. Each scan is perceived by :func:`sim.scan_perception.perceive_scan` (the gym env's
reset scan too): with ``outlier_filter`` each lidar cloud first goes through
:func:`perception.outliers.remove_outliers` (spurious returns and mixed pixels, the
config's ``outliers`` thresholds), and models are fused with its ``fusion`` tolerances.

The pieces, one concept each: :mod:`sim.mission_config` (the settings),
:mod:`sim.scan_perception` (the scan/perceive step), :mod:`sim.mission_policy` (where to
climb next, when to rescan or stop, which foot leads), :mod:`sim.trust` (which treads are
safe), :mod:`sim.mission_report` (``report.json``); this module runs the loop.

No ground truth enters the loop: planning sees only the fused perceived model, and the
robot's own position on it comes from its measured soles. The sole poses (the robot's own
kinematics, arrays only) also go to perception, which registers each scan on the support
plane (:mod:`perception.registration`, our addition: the paper's robot had step errors of
up to 5 cm from its head-pose estimate) before reconstructing and fusing. The ground
truth is used to *score* (Table I errors of the final model, the world's "reached the top"
judgement) and, with ``perception.sensor=ground_truth``, as the model for comparison runs.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable

import numpy as np

from models.errors import PlanningError
from models.geometry import StairModel
from perception.pipeline import PerceptionResult
from sim.climb import ClimbResult, climb
from sim.controller import WholeBodyController
from sim.mission_config import MissionConfig
from sim.mission_policy import (
    lead_foot,
    next_target,
    surface_under_feet,
    toe_clearances,
)
from sim.mission_report import MissionReport
from sim.scan_perception import perceive_scan
from sim.scanning import Scan, stand_and_scan
from sim.trust import distrust, trusted, vouched_by_neighbours
from sim.world import World


class Mission:
    """One closed-loop run on the scene of ``config`` (see the module docstring).

    Args:
        config: The resolved run config (:class:`sim.config.Config`).
        on_tick: Called after every control period (video capture, viewer sync).
        progress: Called with one-line status messages.
        on_scan: Called as ``on_scan(k, scan, results)`` after the k-th scan is perceived
            (e.g. to save its clouds).
    """

    def __init__(
        self,
        config,
        *,
        on_tick: Callable[[], None] | None = None,
        progress: Callable[[str], None] | None = None,
        on_scan: Callable[[int, Scan, list[PerceptionResult]], None] | None = None,
    ):
        self.config = config
        self.on_scan = on_scan
        self.num_scans = 0
        self.world = World(config.scene_spec, fall=config.fall)
        self.controller = WholeBodyController(self.world.model, config.climb.controller)
        self.rng = np.random.default_rng(config.seed)
        self.on_tick = on_tick
        self.progress = progress or (lambda msg: None)
        self.model: StairModel | None = None
        """The fused perceived model (or the ground truth for ``ground_truth`` runs)."""
        self.last_scan: Scan | None = None
        self.last_results: list[PerceptionResult] = []
        self._rig = None
        self._plan_error = ""
        self._last_target: int | str | None = None
        self._rescans: dict[tuple[int, int], int] = {}
        """Rescans done per (stance, untrusted tread): tread under the feet, tread ahead."""
        self._stop_reason = ""
        """Set by :meth:`_next_target` when an untrusted tread ends the mission."""
        self._untrusted: int | None = None
        """The untrusted tread that cut the latest target short (None: none)."""
        sensor = config.perception.sensor
        if sensor in ("stereo", "both"):
            from sim.stereo import StereoRig

            self._rig = StereoRig(self.world.model, config.stereo)

    def close(self) -> None:
        if self._rig is not None:
            self._rig.close()
            self._rig = None

    # ------------------------------------------------------------------ perception
    def scan_and_perceive(self) -> bool:
        """One stop-and-look; fuses a usable model into :attr:`model`. True if usable.

        The clouds go through :func:`sim.scan_perception.perceive_scan` (the env's reset
        scan does too): the lidar outlier filter when ``mission.outlier_filter``, then
        perception with the sole poses from the robot's own kinematics (no ground truth:
        the support-plane registration levels the scan and puts the surface under the
        feet at their height), then the fusion with ``fusion``'s tolerances.
        """
        cfg = self.config
        sensor = cfg.perception.sensor
        lidar = cfg.lidar if sensor in ("lidar", "both") else None
        scan = stand_and_scan(
            self.world,
            self.controller,
            lidar=lidar,
            stereo=self._rig,
            rng=self.rng,
            on_step=self.on_tick,
        )
        self.last_scan = scan
        soles = np.stack([self.world.T_world_foot(s) for s in ("left", "right")])
        seen = perceive_scan(
            scan.clouds,
            perception=cfg.perception,
            outliers=cfg.outliers if cfg.mission.outlier_filter else None,
            fusion=cfg.fusion,
            T_world_soles=soles,
            previous=self.model,
        )
        self.model = seen.model
        self.last_results = [c.result for c in seen.clouds]
        for c in seen.clouds:
            res = c.result
            self.report.perception_ms_total += res.total_ms
            row = {"time_s": round(scan.time_s, 3), **c.summary()}
            self.report.scans.append(row)
            self.progress(
                f"scan {len(self.report.scans)} t={scan.time_s:6.1f} s {c.sensor}: "
                f"{row['points']} points, {row['planes']} planes, "
                f"{row['treads_seen']} treads in {row['perception_ms']:.0f} ms"
                + (f" ({res.reason})" if res.reason else "")
            )
        self.num_scans += 1
        if self.on_scan is not None:
            self.on_scan(self.num_scans, scan, self.last_results)
        return seen.usable

    # ------------------------------------------------------------------ loop
    def run(self) -> MissionReport:
        cfg, world = self.config, self.world
        mcfg = cfg.mission
        self.report = rep = MissionReport(
            seed=cfg.seed, config=cfg.to_dict(), num_treads=len(world.stair_model.treads)
        )
        wall0 = time.perf_counter()
        try:
            self._loop(mcfg)
        finally:
            rep.wall_time_s = time.perf_counter() - wall0
            rep.sim_time_s = world.time
            rep.real_time_factor = rep.sim_time_s / rep.wall_time_s if rep.wall_time_s else 0.0
            rep.fell = rep.fell or world.failure() is not None
            # The most treads stood on at any stop, not where a fall left the robot.
            now = min(world.highest_tread_reached() + 1, rep.num_treads)
            rep.treads_reached = max([now] + [c["treads_reached"] for c in rep.climbs])
            if self.model is not None and cfg.perception.sensor != "ground_truth":
                rep.score(self.model, world.stair_model)
        return rep

    def _loop(self, mcfg: MissionConfig) -> None:
        world, rep = self.world, self.report
        ground_truth = self.config.perception.sensor == "ground_truth"
        if ground_truth:
            self.model = world.stair_model
        retries = 0
        while True:
            if world.time > mcfg.time_limit_s:
                rep.reason = f"time limit {mcfg.time_limit_s:.0f} s reached"
                return
            if not ground_truth:
                if len(rep.scans) >= mcfg.max_scans * self._sensors_per_scan():
                    rep.reason = f"no top after {mcfg.max_scans} scans"
                    return
                usable = self.scan_and_perceive()
                if world.failure():
                    rep.fell, rep.reason = True, f"fell while scanning: {world.failure()}"
                    return
                if not usable and self.model is None:
                    retries += 1
                    if retries > mcfg.max_retries:
                        reasons = "; ".join(r.reason for r in self.last_results if r.reason)
                        rep.reason = f"no usable stair model after {retries} scans ({reasons})"
                        return
                    continue
            target = self._next_target(mcfg)
            if self._stop_reason:
                rep.reason = self._stop_reason
                return
            if target is None:  # an untrusted tread ahead: look again from here
                continue
            result = self._climb_towards(target)
            if result is None:  # nothing plannable ahead: look again from here
                retries += 1
                if ground_truth or retries > mcfg.max_retries:
                    rep.reason = f"no plannable tread ahead ({self._plan_error})"
                    return
                continue
            retries = 0
            if result.fell or result.reached_top or self._last_target == "landing":
                rep.reached_top, rep.fell = result.reached_top, result.fell
                rep.reason = result.reason
                return

    def _sensors_per_scan(self) -> int:
        return 2 if self.config.perception.sensor == "both" else 1

    def _on(self) -> int:
        w = self.world
        return surface_under_feet(self.model, w.T_world_foot("left"), w.T_world_foot("right"))

    def _next_target(self, mcfg: MissionConfig) -> int | str | None:
        """Tread index to climb to next, ``"landing"`` for the top, or None to rescan first.

        :func:`sim.mission_policy.next_target` (rescans of untrusted treads, the stop,
        the vouched-for exception) from the surface under the feet; ground-truth runs go
        straight for the landing.
        """
        self._untrusted = None
        if self.config.perception.sensor == "ground_truth":
            return "landing"
        choice = next_target(self.model, self._on(), mcfg, self._rescans, self.progress)
        self._untrusted = choice.untrusted
        if choice.stop_reason:
            self._stop_reason = choice.stop_reason
        return choice.target

    def toe_clearances(self) -> dict[str, float]:
        """Distance of each measured sole's toe to the back edge of the perceived tread
        under the feet (the riser ahead) [m]; empty on the floor, the landing, or when
        the outline has no edge facing the toes (:func:`sim.mission_policy.toe_clearances`)."""
        if self.model is None:
            return {}
        soles = {s: self.world.T_world_foot(s) for s in ("left", "right")}
        return toe_clearances(self.model, self._on(), soles, self.config.climb.footsteps)

    def _lead_foot(self) -> str:
        """``footsteps.lead``, or the other foot when the lead toe is within
        ``mission.toe_clearance`` of the riser ahead and the other toe is farther."""
        lead = self.config.climb.footsteps.lead
        limit = self.config.mission.toe_clearance
        gaps = self.toe_clearances() if limit > 0 else {}
        foot, message = lead_foot(gaps, lead, limit)
        if message:
            self.progress(message)
        return foot

    def _climb_towards(self, target: int | str) -> ClimbResult | None:
        """Climb to ``target``, or to the farthest nearer tread the planner accepts.

        A far tread seen only in part may be refused by the footstep planner; the robot
        then climbs as far as it can plan and rescans from there. Returns None when not
        even the next tread can be planned (the reason is kept in ``_plan_error``).
        """
        on = self._on()
        last = len(self.model.treads) - 1 if target == "landing" else int(target)
        candidates = (["landing"] if target == "landing" else []) + list(range(last, on, -1))
        self._plan_error = "the model has no tread above the feet"
        climb_config = self.config.climb
        lead = self._lead_foot()
        if lead != climb_config.footsteps.lead:
            fs = dataclasses.replace(climb_config.footsteps, lead=lead)
            climb_config = dataclasses.replace(climb_config, footsteps=fs)
        for cand in candidates:
            up_to = None if cand == "landing" else cand
            label = "the landing" if up_to is None else f"tread {up_to}"
            try:
                result = climb(
                    self.world,
                    self.model,
                    climb_config,
                    up_to_tread=up_to,
                    controller=self.controller,
                    on_tick=self.on_tick,
                )
            except PlanningError as e:
                self._plan_error = str(e)
                self.progress(f"plan to {label} refused: {e}")
                continue
            self.progress(f"climbed t={self.world.time:6.1f} s towards {label}: {result.reason}")
            self._last_target = cand
            self.report.climbs.append(
                {
                    "target": cand,
                    "lead": lead,
                    "untrusted": self._untrusted,
                    "reason": result.reason,
                    "treads_reached": result.treads_reached,
                    "sim_time_s": round(result.sim_time_s, 3),
                    "wall_time_s": round(result.wall_time_s, 3),
                }
            )
            return result
        return None


def run_mission(config, *, on_tick=None, progress=None) -> MissionReport:
    """Build and run one mission from a resolved config."""
    mission = Mission(config, on_tick=on_tick, progress=progress)
    try:
        return mission.run()
    finally:
        mission.close()


def run_mission_dict(config_dict: dict, seed: int) -> dict:
    """Sweep job: config as a nested dict plus seed in, JSON-able report out (no video)."""
    from models.config_io import from_dict, merge
    from sim.config import Config

    config = from_dict(Config, merge(config_dict, {"seed": int(seed)}))
    return run_mission(config).to_dict()


def default_progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


__all__ = [
    "Mission",
    "MissionConfig",
    "MissionReport",
    "run_mission",
    "run_mission_dict",
    "surface_under_feet",
    "distrust",
    "trusted",
    "vouched_by_neighbours",
]
