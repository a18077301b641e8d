"""The simulated world: MuJoCo model and data, stepping, state queries and failure checks.

:class:`World` owns the ``MjModel`` / ``MjData`` compiled from a
:class:`models.scene.SceneSpec` and answers the questions the controller and the
mission ask of the physics: where the feet (sites ``left_foot`` / ``right_foot`` at the
sole centres), the pelvis and the centre of mass are; whether the robot has fallen
(pelvis too low above the surface under it, trunk tilted too far, non-finite state or a
MuJoCo warning); and whether it stands on the top landing (both soles touching the
landing geom with every sole corner inside the landing polygon, trunk upright).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from models.errors import ConfigError
from models.geometry import StairModel, Tread
from models.robot import SOLE_SIZE
from models.scene import SceneSpec, build_scene, reset_to_start
from models.staircase import ground_truth
from models.validate import check_range

SIDES = ("left", "right")


@dataclass(frozen=True, kw_only=True)
class FallConfig:
    """When the robot counts as fallen."""

    min_pelvis_height: float = 0.45
    """Lowest allowed pelvis height above the surface under it [m] (standing: ~0.72 m)."""
    max_tilt_deg: float = 40.0
    """Largest allowed angle between the pelvis z axis and world z [deg]."""
    upright_tilt_deg: float = 15.0
    """Largest pelvis tilt that counts as upright for the "reached the top" test [deg]."""

    def __post_init__(self):
        for name, v, lo, hi in (
            ("min_pelvis_height", self.min_pelvis_height, 0.05, 1.0),
            ("max_tilt_deg", self.max_tilt_deg, 1.0, 90.0),
            ("upright_tilt_deg", self.upright_tilt_deg, 0.5, 90.0),
        ):
            check_range(f"fall.{name}", v, lo, hi)
        if self.upright_tilt_deg > self.max_tilt_deg:
            raise ConfigError(
                "fall.upright_tilt_deg",
                self.upright_tilt_deg,
                f"at most fall.max_tilt_deg={self.max_tilt_deg} (upright cannot count as fallen)",
            )


class World:
    """MuJoCo physics of one scene, reset to the keyframe ``start``.

    Args:
        scene: What to build (default: the default staircase and robot).
        fall: Fall criteria.
        model: An already compiled model of ``scene`` (skips compiling again).
    """

    def __init__(
        self,
        scene: SceneSpec | None = None,
        *,
        fall: FallConfig | None = None,
        model: mujoco.MjModel | None = None,
    ):
        self.scene = scene or SceneSpec()
        self.fall = fall or FallConfig()
        self.model = model if model is not None else build_scene(self.scene).compile()
        # An unstable step must stay visible (and be reported), not silently reset the state.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(self.model)
        self.stair_model: StairModel = ground_truth(self.scene.stairs)
        """Ground truth of the staircase in this scene."""
        m = self.model
        self._site = {s: m.site(f"{s}_foot").id for s in SIDES}
        self._sole = {s: m.geom(f"{s}_sole").id for s in SIDES}
        self._pelvis = m.body("pelvis").id
        self._landing_geom = m.geom("landing").id
        self._surface_geoms = {m.geom("floor").id} | {
            m.geom(f"tread_{t.index}").id for t in self.stair_model.treads
        }
        self._surface_geoms.add(self._landing_geom)
        self._build_surface_tables()
        self.reset()

    def _build_surface_tables(self) -> None:
        """Edge tables of all surfaces, padded to one array, for a vectorized height query."""
        polys = [np.asarray(t.polygon)[:, :2] for t in self.stair_model.surfaces]
        n = max(len(p) for p in polys)
        start = np.zeros((len(polys), n, 2))
        normal = np.zeros((len(polys), n, 2))
        for i, p in enumerate(polys):
            e = np.roll(p, -1, axis=0) - p
            nrm = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
            k = len(p)
            start[i, :k], normal[i, :k] = p, nrm
            start[i, k:], normal[i, k:] = p[-1], nrm[-1]  # repeat an edge as padding
        self._surf_start, self._surf_normal = start, normal
        self._surf_edges = [(start[i].tolist(), normal[i].tolist()) for i in range(len(polys))]
        self._last_surface = -1
        allp = np.concatenate(polys)
        self._surf_bbox = (*allp.min(axis=0).tolist(), *allp.max(axis=0).tolist())
        self._surf_height = np.array([t.height for t in self.stair_model.surfaces])

    # ------------------------------------------------------------------ stepping
    def reset(self) -> None:
        """Back to the keyframe ``start`` (standing on the floor before the stairs)."""
        reset_to_start(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics step [s]."""
        return float(self.model.opt.timestep)

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps with the current ``data.ctrl``."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    # ------------------------------------------------------------------ state queries
    def T_world_foot(self, side: str) -> np.ndarray:
        """Pose of the sole centre site ``<side>_foot`` (4x4, world frame) [m]."""
        i = self._site[side]
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[i].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[i]
        return T

    @property
    def T_world_pelvis(self) -> np.ndarray:
        """Pose of the pelvis body (4x4, world frame) [m]."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self._pelvis].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self._pelvis]
        return T

    @property
    def p_world_com(self) -> np.ndarray:
        """Whole-robot centre of mass in the world frame [m]."""
        return self.data.subtree_com[self._pelvis].copy()

    def pelvis_tilt_deg(self) -> float:
        """Angle between the pelvis z axis and world z [deg]."""
        zz = float(self.data.xmat[self._pelvis][8])
        return math.degrees(math.acos(max(-1.0, min(1.0, zz))))

    def surface_height(self, p_world: np.ndarray) -> float:
        """Height of the highest stair surface containing the xy point, else 0 (floor) [m].

        The surfaces do not overlap in xy, so the last surface found is tried first (a few
        float operations) before all of them are tested at once.
        """
        x, y = float(p_world[0]), float(p_world[1])
        k = self._last_surface
        if k >= 0:
            start, normal = self._surf_edges[k]
            if all(
                (x - sx) * nx + (y - sy) * ny >= 0.0
                for (sx, sy), (nx, ny) in zip(start, normal, strict=True)
            ):
                return float(self._surf_height[k])
        x0, y0, x1, y1 = self._surf_bbox
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return 0.0
        n = self._surf_normal
        dist = (x - self._surf_start[..., 0]) * n[..., 0]
        dist += (y - self._surf_start[..., 1]) * n[..., 1]
        inside = np.flatnonzero(dist.min(axis=1) >= 0.0)
        if len(inside) == 0:
            self._last_surface = -1
            return 0.0
        best = int(inside[np.argmax(self._surf_height[inside])])
        self._last_surface = best
        return float(self._surf_height[best])

    def sole_contacts(self, side: str) -> set[int]:
        """Geom ids touching the sole of ``side``."""
        sole, con = self._sole[side], self.data.contact
        g1, g2 = con.geom1, con.geom2
        return {int(g) for g in g2[g1 == sole]} | {int(g) for g in g1[g2 == sole]}

    def sole_corners(self, side: str) -> np.ndarray:
        """The four bottom corners of the sole box, world frame (4, 3) [m]."""
        T = self.T_world_foot(side)
        hx, hy = SOLE_SIZE[0] / 2, SOLE_SIZE[1] / 2
        local = np.array([[hx, hy, 0], [hx, -hy, 0], [-hx, -hy, 0], [-hx, hy, 0]])
        return local @ T[:3, :3].T + T[:3, 3]

    def foot_on(self, side: str, tread: Tread, *, geom: int | None = None) -> bool:
        """True when the sole touches ``geom`` (if given) and all its corners lie over ``tread``."""
        if geom is not None and geom not in self.sole_contacts(side):
            return False
        corners = self.sole_corners(side)
        on_xy = all(tread.contains_xy(c) for c in corners)
        return on_xy and bool(np.all(np.abs(corners[:, 2] - tread.height) < 0.02))

    def on_landing(self) -> bool:
        """Both soles resting on the landing (contact + inside its polygon) and upright."""
        landing = self.stair_model.landing
        ok = all(self.foot_on(s, landing, geom=self._landing_geom) for s in SIDES)
        return ok and self.pelvis_tilt_deg() <= self.fall.upright_tilt_deg

    def highest_tread_reached(self) -> int:
        """Index of the highest tread both feet stand over (-1: floor; num_treads: landing)."""
        best = -1
        surfaces = self.stair_model.surfaces
        for i, t in enumerate(surfaces):
            if all(self.foot_on(s, t) for s in SIDES):
                best = i
        return best

    def failure(self) -> str | None:
        """Why the robot counts as fallen (or the simulation broke), or None if fine."""
        d = self.data
        warned = [mujoco.mjtWarning(i).name for i, w in enumerate(d.warning) if w.number > 0]
        if not (math.isfinite(d.qpos.sum()) and math.isfinite(d.qvel.sum())):
            extra = f" (MuJoCo warning: {', '.join(warned)})" if warned else ""
            return f"simulation unstable: non-finite state{extra}"
        if warned:
            return "simulation unstable: MuJoCo warning: " + ", ".join(warned)
        p = d.xpos[self._pelvis]
        height = p[2] - self.surface_height(p)
        if height < self.fall.min_pelvis_height:
            return f"pelvis {height:.3f} m above the surface (< {self.fall.min_pelvis_height} m)"
        tilt = self.pelvis_tilt_deg()
        if tilt > self.fall.max_tilt_deg:
            return f"pelvis tilted {tilt:.1f} deg (> {self.fall.max_tilt_deg} deg)"
        return None
