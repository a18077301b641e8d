"""Parametric spiral staircase: a validated spec, its ground truth, and MuJoCo geoms.

Geometry (world frame, z up). The first riser lies in the plane x = 0 and the flight
starts towards +x, centred on y = 0 (the walking line). ``num_steps`` counts risers: the
first ``num_steps - 1`` lead onto step treads, the last one onto the top landing, so the
landing is ``num_steps * rise`` above the floor. The first ``straight_steps`` treads are
rectangles; the following ones are winders, each turning ``turn_per_step_deg`` about a
vertical axis (the newel) on the inside of the turn. On the walking line (the centre of
the width) every tread, straight or winder, has the same going: for winders the chord of
the walking-line arc, so the walking-line radius is ``R = going / (2 sin(dθ / 2))``.
Each tread is a solid prism from the floor to its top: straight treads and the landing
are boxes, winders convex trapezoidal prisms (chords at the inner and outer radii).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from models.errors import ConfigError
from models.geometry import StairModel, Tread, counter_clockwise
from models.validate import check_integer, check_range

MIN_INNER_RADIUS = 0.10  # Smallest allowed distance of a winder's inner edge from the newel [m].
MAX_TOTAL_TURN_DEG = 300.0  # Beyond this the flight would pass over itself [deg].
FOOT_LENGTH = 0.20  # Sole length of the G1 model; a tread must be at least this deep [m].


@dataclass(frozen=True, kw_only=True)
class StairSpec:
    """A spiral (or straight) staircase; invalid values raise :class:`ConfigError`."""

    num_steps: int = 10
    """Number of risers, including the last one onto the landing."""
    rise: float = 0.12
    """Step height [m]."""
    going: float = 0.28
    """Tread depth measured on the walking line [m]."""
    width: float = 0.9
    """Tread width across the walking line [m]."""
    straight_steps: int = 3
    """Straight treads before the winders."""
    turn_per_step_deg: float = 18.0
    """Turn of each winder tread about the newel [deg]; 0 gives a straight flight."""
    turn: Literal["left", "right"] = "left"
    """Direction of the turn when walking up."""
    landing_depth: float = 1.2
    """Depth of the top landing along the final walking direction [m]."""
    handrails: bool = True
    """Posts and a rail along the outer edge (clutter for perception)."""
    newel: bool = True
    """A central column at the winders' axis (only when the flight turns)."""
    side_wall: bool = False
    """A wall along the inner side of the straight part."""

    def __post_init__(self):
        check_integer("stairs.num_steps", self.num_steps, 2, 30)
        check_range("stairs.rise", self.rise, 0.0, 0.25, lo_open=True)
        check_range("stairs.going", self.going, FOOT_LENGTH, 0.6)
        check_range("stairs.width", self.width, 0.5, 2.0)
        check_integer("stairs.straight_steps", self.straight_steps, 0, self.num_steps - 1)
        check_range("stairs.turn_per_step_deg", self.turn_per_step_deg, 0.0, 45.0, hi_open=True)
        if self.turn not in ("left", "right"):
            raise ConfigError("stairs.turn", self.turn, "'left' or 'right'")
        check_range("stairs.landing_depth", self.landing_depth, 0.5, 3.0)
        if self.num_winders > 0:
            r_in = self.walking_radius - self.width / 2
            if r_in < MIN_INNER_RADIUS:
                raise ConfigError(
                    "stairs.turn_per_step_deg",
                    self.turn_per_step_deg,
                    f"too sharp for width {self.width} m and going {self.going} m: the inner "
                    f"edge would be {r_in:.3f} m from the newel (needs >= {MIN_INNER_RADIUS} m)",
                )
            total = self.num_winders * self.turn_per_step_deg
            if total > MAX_TOTAL_TURN_DEG:
                raise ConfigError(
                    "stairs.turn_per_step_deg",
                    self.turn_per_step_deg,
                    f"total turn {total:.0f} deg exceeds {MAX_TOTAL_TURN_DEG:.0f} deg",
                )

    @property
    def num_treads(self) -> int:
        """Step treads, excluding the landing."""
        return self.num_steps - 1

    @property
    def num_winders(self) -> int:
        """Turning treads after the straight part."""
        if self.turn_per_step_deg == 0:
            return 0
        return max(self.num_treads - self.straight_steps, 0)

    @property
    def sign(self) -> float:
        """+1 for a left (counter-clockwise) turn, -1 for right."""
        return 1.0 if self.turn == "left" else -1.0

    @property
    def walking_radius(self) -> float:
        """Radius of the walking line around the newel [m] (inf for straight flights)."""
        dtheta = math.radians(self.turn_per_step_deg)
        return math.inf if dtheta == 0 else self.going / (2 * math.sin(dtheta / 2))

    @property
    def p_world_newel(self) -> np.ndarray:
        """Axis of the winders (xy) [m]."""
        return np.array([self.straight_steps * self.going, self.sign * self.walking_radius])

    @property
    def total_height(self) -> float:
        """Height of the landing above the floor [m]."""
        return self.num_steps * self.rise


def _radial(spec: StairSpec, phi: float) -> np.ndarray:
    """Unit vector from the newel axis towards the walking line at turn angle ``phi``."""
    return np.array([math.sin(phi), -spec.sign * math.cos(phi)])


def _tread_outlines(spec: StairSpec) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """Per surface (treads then landing): (ccw xy outline (K, 2), yaw, walking-line centre xy)."""
    g, w, s = spec.going, spec.width, spec.sign
    out = []
    for i in range(min(spec.straight_steps, spec.num_treads) if spec.num_winders else 0):
        out.append(_rect(np.array([i * g, 0.0]), 0.0, g, w))
    if spec.num_winders == 0:
        for i in range(spec.num_treads):
            out.append(_rect(np.array([i * g, 0.0]), 0.0, g, w))
        x0 = spec.num_treads * g
        out.append(_rect(np.array([x0, 0.0]), 0.0, spec.landing_depth, w))
        return out
    dtheta = math.radians(spec.turn_per_step_deg)
    c = spec.p_world_newel
    R = spec.walking_radius
    r_in, r_out = R - w / 2, R + w / 2
    for j in range(spec.num_winders):
        p0, p1 = j * dtheta, (j + 1) * dtheta
        u0, u1 = _radial(spec, p0), _radial(spec, p1)
        corners = np.array([c + r_in * u0, c + r_out * u0, c + r_out * u1, c + r_in * u1])
        if s < 0:
            corners = corners[::-1]
        centre = c + R * 0.5 * (u0 + u1)
        yaw = s * (p0 + p1) / 2
        out.append((counter_clockwise(corners), yaw, centre))
    phi = spec.num_winders * dtheta
    start = c + R * _radial(spec, phi)
    out.append(_rect(start, s * phi, spec.landing_depth, w))
    return out


def _rect(p_start: np.ndarray, yaw: float, depth: float, width: float):
    """Rectangle starting at walking-line point ``p_start`` and extending ``depth`` along yaw."""
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    corners = np.array(
        [
            p_start - left * width / 2,
            p_start + fwd * depth - left * width / 2,
            p_start + fwd * depth + left * width / 2,
            p_start + left * width / 2,
        ]
    )
    return corners, yaw, p_start + fwd * depth / 2


def ground_truth(spec: StairSpec) -> StairModel:
    """The exact stair model of ``spec``: every tread's pose, rise, going and width."""
    treads = []
    for i, (outline, yaw, centre) in enumerate(_tread_outlines(spec)):
        z = (i + 1) * spec.rise
        is_landing = i == spec.num_treads
        treads.append(
            Tread(
                index=i,
                center=np.array([centre[0], centre[1], z]),
                yaw=float(yaw),
                rise=spec.rise,
                depth=spec.landing_depth if is_landing else spec.going,
                width=spec.width,
                polygon=np.column_stack([outline, np.full(len(outline), z)]),
                is_landing=is_landing,
            )
        )
    return StairModel(treads=tuple(treads[:-1]), landing=treads[-1], source="ground_truth")


def add_staircase(spec: StairSpec, mjspec: mujoco.MjSpec, *, material: str = "") -> None:
    """Add the staircase's geoms (treads, landing, newel, handrails, wall) to the world body.

    Each tread is a solid from z = 0 to its top. Geom names: ``tread_<i>``, ``landing``,
    ``newel``, ``rail_post_<k>``, ``rail_<k>``, ``side_wall``.

    Args:
        spec: The staircase.
        mjspec: Spec to add to (its world body receives the geoms).
        material: Material name for treads and landing (textured for stereo matching).
    """
    world = mjspec.worldbody
    model = ground_truth(spec)
    for t in model.surfaces:
        name = "landing" if t.is_landing else f"tread_{t.index}"
        _add_prism(mjspec, world, name, t.polygon[:, :2], t.height, material)
    top = spec.total_height
    if spec.newel and spec.num_winders > 0:
        r_in = spec.walking_radius - spec.width / 2
        radius = min(0.15, r_in * math.cos(math.radians(spec.turn_per_step_deg) / 2) - 0.01)
        c = spec.p_world_newel
        world.add_geom(
            name="newel",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[radius, (top + 1.0) / 2, 0],
            pos=[c[0], c[1], (top + 1.0) / 2],
            rgba=[0.45, 0.3, 0.2, 1],
        )
    if spec.handrails:
        _add_handrails(spec, model, world)
    if spec.side_wall:
        s = spec.sign
        length = max(spec.straight_steps, 1) * spec.going + 0.7
        world.add_geom(
            name="side_wall",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[length / 2, 0.05, (top + 1.0) / 2],
            pos=[length / 2 - 0.7, s * (spec.width / 2 + 0.05), (top + 1.0) / 2],
            rgba=[0.8, 0.8, 0.75, 1],
        )


def _add_prism(mjspec, body, name: str, outline_xy: np.ndarray, top: float, material: str):
    verts = np.concatenate(
        [
            np.column_stack([outline_xy, np.zeros(len(outline_xy))]),
            np.column_stack([outline_xy, np.full(len(outline_xy), top)]),
        ]
    )
    centre = np.array([*outline_xy.mean(axis=0), top / 2])
    mesh = mjspec.add_mesh(name=f"{name}_mesh")
    mesh.uservert = (verts - centre).ravel().tolist()
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=f"{name}_mesh",
        pos=centre.tolist(),
        material=material,
        rgba=[0.7, 0.7, 0.7, 1],
    )


def _add_handrails(spec: StairSpec, model: StairModel, world) -> None:
    """Posts at the outer edge of every tread and rails joining their tops."""
    inset, height, post_r, rail_r = 0.04, 0.9, 0.02, 0.025
    tops = []
    for t in model.surfaces:
        fwd = np.array([math.cos(t.yaw), math.sin(t.yaw)])
        outward = -spec.sign * np.array([-fwd[1], fwd[0]])  # away from the newel
        if spec.num_winders == 0:
            outward = np.array([0.0, -1.0])
        base = t.center[:2] + outward * (t.width / 2 - inset)
        tops.append(np.array([base[0], base[1], t.height + height]))
    for k, p in enumerate(tops):
        world.add_geom(
            name=f"rail_post_{k}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[post_r, height / 2, 0],
            pos=[p[0], p[1], p[2] - height / 2],
            rgba=[0.25, 0.25, 0.28, 1],
        )
    for k in range(len(tops) - 1):
        world.add_geom(
            name=f"rail_{k}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[*tops[k], *tops[k + 1]],
            size=[rail_r, 0, 0],
            rgba=[0.25, 0.25, 0.28, 1],
        )
