"""Footsteps on a stair model: approach on the floor, step-to gait up the treads, landing.

Given a :class:`models.geometry.StairModel` (ground truth or perceived) and the measured
sole poses, :func:`plan_footsteps` returns the sequence of sole poses a biped walks
through: the two current poses, approach steps on the floor to a stance just before the
first riser, then a *step-to* gait — both feet on every tread, leading with the same
foot — and finally both feet on the landing. Each sole on a tread is yawed along the
tread's direction of ascent, offset ``feet_spacing / 2`` to either side of the walking
line, and placed along the tread where the whole sole (with ``nosing_margin`` from the
nosing in front, ``riser_margin`` from the riser behind and ``side_margin`` from the
tread's ends) lies on the tread; among the admissible placements the middle one is taken.

Poses are frames at the sole centre on the bottom face of the sole (``left_foot`` /
``right_foot``), x forward, z up: ``T_world_sole``. The step-to gait (rather than one
foot per tread) follows a measurement on this simulator: one foot per tread fell at the
third tread, step-to climbed every 10-step staircase tried.

Raises :class:`models.errors.PlanningError` naming the tread and the reason when the
model cannot be stepped on (sole does not fit, turn between treads too sharp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from models.errors import ConfigError, PlanningError
from models.geometry import (
    StairModel,
    Tread,
    counter_clockwise,
    make_transform,
    wrap_angle,
    yaw_to_rotation,
)
from models.robot import SOLE_SIZE
from models.validate import check_range

Side = Literal["left", "right"]


@dataclass(frozen=True, kw_only=True)
class FootstepConfig:
    """Geometry of the footsteps [m, deg]."""

    foot_length: float = SOLE_SIZE[0]
    """Sole length [m]."""
    foot_width: float = SOLE_SIZE[1]
    """Sole width [m]."""
    feet_spacing: float = 0.22
    """Lateral distance between the two sole centres [m]."""
    nosing_margin: float = 0.025
    """Least distance from the sole's toe to the nosing of its tread [m]."""
    riser_margin: float = 0.015
    """Least distance from the sole's heel to the riser behind it [m]."""
    side_margin: float = 0.03
    """Least distance from the sole's sides to the tread's ends [m]."""
    riser_gap: float = 0.06
    """Distance from the toes to the first riser when standing in front of it [m]."""
    approach_step: float = 0.15
    """Largest distance one sole lands ahead of the other on the floor [m]."""
    approach_turn_deg: float = 15.0
    """Largest yaw change of one approach step [deg]."""
    max_shift: float = 0.15
    """Largest sideways shift of a pair of soles off the walking line [m]."""
    landing_setback: float = 0.04
    """Distance from the landing's nosing to the heels (a normal step length) [m]."""
    max_turn_deg: float = 30.0
    """Largest yaw change between consecutive treads the feet can follow [deg]."""
    lead: Side = "left"
    """Foot that steps up first on every tread."""

    def __post_init__(self):
        for name in (
            "foot_length",
            "foot_width",
            "feet_spacing",
            "riser_gap",
            "approach_step",
            "approach_turn_deg",
            "landing_setback",
            "max_turn_deg",
            "max_shift",
        ):
            check_range(f"footsteps.{name}", getattr(self, name), 0.0, math.inf, lo_open=True)
        for name in ("nosing_margin", "riser_margin", "side_margin"):
            check_range(f"footsteps.{name}", getattr(self, name), 0.0, 0.2, unit="m")
        if self.feet_spacing < self.foot_width:
            raise ConfigError(
                "footsteps.feet_spacing", self.feet_spacing, f">= foot_width {self.foot_width} m"
            )
        if self.lead not in ("left", "right"):
            raise ConfigError("footsteps.lead", self.lead, "'left' or 'right'")


@dataclass(frozen=True, kw_only=True)
class Footstep:
    """One sole placement."""

    side: Side
    """Which foot."""
    T_world_sole: np.ndarray
    """Pose of the sole frame (centre of the sole's bottom face), 4x4 [m]."""
    surface: int
    """Index into ``StairModel.surfaces`` (-1 = floor, ``len(treads)`` = landing)."""

    @property
    def yaw(self) -> float:
        """Yaw of the sole [rad]."""
        return math.atan2(self.T_world_sole[1, 0], self.T_world_sole[0, 0])

    @property
    def position(self) -> np.ndarray:
        """Sole centre [m], shape (3,)."""
        return self.T_world_sole[:3, 3].copy()


def sole_corners(T_world_sole: np.ndarray, length: float, width: float) -> np.ndarray:
    """The four corners of a sole (4, 3), world frame [m]."""
    hx, hy = length / 2, width / 2
    local = np.array([[hx, hy, 0.0], [hx, -hy, 0.0], [-hx, -hy, 0.0], [-hx, hy, 0.0]])
    return local @ T_world_sole[:3, :3].T + T_world_sole[:3, 3]


FACING_COS = 0.7
"""An edge lies across a sole's forward axis (behind or in front of it, not at its side)
when its inward normal's cosine with that axis exceeds this in magnitude (~45 deg) [-]."""


def tread_edges(tread: Tread) -> tuple[np.ndarray, np.ndarray]:
    """The tread's outline in xy and the inward unit normal of each of its edges.

    Args:
        tread: A tread; its outline is counter-clockwise seen from above (the contract of
            :class:`models.geometry.Tread`; a clockwise one is reversed first).

    Returns:
        ``(poly, normals)``: vertices (K, 2) [m] and, for edge ``i`` from vertex ``i`` to
        ``i + 1``, its inward unit normal (K, 2), to the left of the edge.
    """
    poly = counter_clockwise(np.asarray(tread.polygon, float)[:, :2])
    edges = np.roll(poly, -1, axis=0) - poly
    length = np.maximum(np.linalg.norm(edges, axis=1), 1e-12)  # a repeated vertex: no NaN
    normals = np.column_stack([-edges[:, 1], edges[:, 0]]) / length[:, None]
    return poly, normals


def _edges(tread: Tread, fwd: np.ndarray, cfg: FootstepConfig):
    """Polygon vertices, inward unit normals and per-edge margins for a sole facing ``fwd``.

    An edge whose inward normal points along the sole's forward direction lies behind the
    sole (the riser), one pointing backwards in front of it (the nosing); others are ends
    (:data:`FACING_COS`).
    """
    poly, normals = tread_edges(tread)
    along = normals @ fwd
    margins = np.where(
        along > FACING_COS,
        cfg.riser_margin,
        np.where(along < -FACING_COS, cfg.nosing_margin, cfg.side_margin),
    )
    return poly, normals, margins


def _fits_many(tread: Tread, R: np.ndarray, centres: np.ndarray, cfg: FootstepConfig):
    """For sole centres (N, 3) with rotation R: whole sole inside with margins, (N,) bool."""
    poly, normals, margins = _edges(tread, R[:2, 0], cfg)
    hx, hy = cfg.foot_length / 2, cfg.foot_width / 2
    local = np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy]])
    corners = centres[:, None, :2] + local @ R[:2, :2].T  # (N, 4, 2)
    rel = corners[:, :, None, :] - poly[None, None, :, :]  # (N, 4, E, 2)
    dist = np.einsum("nced,ed->nce", rel, normals)
    return np.all(dist >= margins - 1e-9, axis=(1, 2))


def _fits(tread: Tread, T: np.ndarray, cfg: FootstepConfig) -> bool:
    """Whole sole inside the tread with the configured margins (per edge kind)."""
    return bool(_fits_many(tread, T[:3, :3], T[None, :3, 3], cfg)[0])


def _place_at(tread: Tread, y_local: float, cfg: FootstepConfig) -> np.ndarray | None:
    """Sole pose ``y_local`` [m] left of the walking line, centred in its admissible range."""
    R = yaw_to_rotation(tread.yaw)
    xs = np.arange(-tread.depth, tread.depth + 1e-9, 0.002)
    local = np.column_stack([xs, np.full_like(xs, y_local), np.zeros_like(xs)])
    ok = xs[_fits_many(tread, R, tread.center + local @ R.T, cfg)]
    if len(ok) == 0:
        return None
    p = tread.center + R @ np.array([0.5 * (ok.min() + ok.max()), y_local, 0.0])
    p[2] = tread.height
    return make_transform(R, p)


def place_on_tread(tread: Tread, cfg: FootstepConfig) -> dict[str, np.ndarray]:
    """Both soles on ``tread``: yawed along the ascent, ``feet_spacing`` apart, centred.

    The pair sits on the walking line, or, when a sole does not fit there (the narrow
    inner end of a winder), is shifted sideways by the least multiple of 1 cm up to
    ``max_shift`` [m] that lets both soles fit.

    Raises:
        PlanningError: No shift lets both soles (with margins) fit on the tread.
    """
    half = cfg.feet_spacing / 2
    shifts = [0.0]
    for k in range(1, int(round(cfg.max_shift / 0.01)) + 1):
        shifts += [0.01 * k, -0.01 * k]
    for d in shifts:
        left, right = _place_at(tread, d + half, cfg), _place_at(tread, d - half, cfg)
        if left is not None and right is not None:
            return {"left": left, "right": right}
    need = cfg.foot_length + cfg.nosing_margin + cfg.riser_margin
    raise PlanningError(
        f"tread {tread.index}: a pair of soles ({cfg.foot_length:.3f} m long, "
        f"{cfg.feet_spacing:.3f} m apart) does not fit within {cfg.max_shift:.2f} m of the "
        f"walking line with margins (each sole needs about {need:.3f} m of going; going on "
        f"the walking line is {tread.depth:.3f} m, width {tread.width:.3f} m)"
    )


def _stance(center_xy: np.ndarray, z: float, yaw: float, side: Side, spacing: float) -> np.ndarray:
    R = yaw_to_rotation(yaw)
    y = (spacing / 2) * (1.0 if side == "left" else -1.0)
    p = np.array([center_xy[0], center_xy[1], z]) + R @ np.array([0.0, y, 0.0])
    return make_transform(R, p)


def _flatten(T: np.ndarray) -> np.ndarray:
    yaw = math.atan2(T[1, 0], T[0, 0])
    return make_transform(yaw_to_rotation(yaw), T[:3, 3])


def _surface_of(model: StairModel, T: np.ndarray, tol: float = 0.04) -> int:
    """Index of the surface the sole stands on (-1 = floor)."""
    best = -1
    for i, t in enumerate(model.surfaces):
        if abs(T[2, 3] - t.height) < tol and t.contains_xy(T[:3, 3]):
            best = i
    return best


def _approach(start: dict[str, np.ndarray], first: Tread, cfg: FootstepConfig) -> list[Footstep]:
    """Alternating steps on the floor to a stance ``riser_gap`` in front of the first riser."""
    fwd = np.array([math.cos(first.yaw), math.sin(first.yaw)])
    riser_mid = first.center[:2] - fwd * first.depth / 2
    goal = riser_mid - fwd * (cfg.riser_gap + cfg.foot_length / 2)
    cur = {s: start[s][:3, 3][:2].copy() for s in ("left", "right")}
    mid = 0.5 * (cur["left"] + cur["right"])
    yaw0 = math.atan2(
        start["left"][1, 0] + start["right"][1, 0], start["left"][0, 0] + start["right"][0, 0]
    )
    dist = float(np.linalg.norm(goal - mid))
    dyaw = wrap_angle(first.yaw - yaw0)
    n = max(
        math.ceil(dist / cfg.approach_step - 1e-9),
        math.ceil(abs(math.degrees(dyaw)) / cfg.approach_turn_deg - 1e-9),
    )
    steps: list[Footstep] = []
    if n == 0:
        return steps
    n += 1 - n % 2  # odd, so that the closing step is taken by the non-leading foot
    side: Side = cfg.lead
    for k in range(1, n + 1):
        a = k / n
        c = mid + a * (goal - mid)
        steps.append(
            Footstep(
                side=side,
                T_world_sole=_stance(c, 0.0, yaw0 + a * dyaw, side, cfg.feet_spacing),
                surface=-1,
            )
        )
        side = "right" if side == "left" else "left"
    # Closing step: the other foot joins at the goal stance.
    steps.append(
        Footstep(
            side=side,
            T_world_sole=_stance(goal, 0.0, first.yaw, side, cfg.feet_spacing),
            surface=-1,
        )
    )
    return steps


def plan_footsteps(
    model: StairModel,
    T_world_left: np.ndarray,
    T_world_right: np.ndarray,
    config: FootstepConfig | None = None,
    *,
    up_to_tread: int | None = None,
) -> list[Footstep]:
    """Footsteps from the measured feet up the stairs (step-to gait) onto the landing.

    Args:
        model: Stair model; its treads are stepped on in order.
        T_world_left: Measured left sole pose (4x4) [m].
        T_world_right: Measured right sole pose (4x4) [m].
        config: Footstep geometry.
        up_to_tread: Stop with both feet on this tread index (``len(model.treads)`` or more,
            or None: the landing, if the model has one).

    Returns:
        Footsteps, the first two being the current (flattened) soles, the one that moves
        first coming first; sides alternate; the last two form the final stance.

    Raises:
        PlanningError: A tread cannot be stepped on, or the model has no treads.
    """
    cfg = config or FootstepConfig()
    surfaces = list(model.surfaces)
    if not surfaces:
        raise PlanningError("the stair model has no treads")
    last = len(surfaces) - 1 if up_to_tread is None else min(up_to_tread, len(surfaces) - 1)
    start = {"left": _flatten(T_world_left), "right": _flatten(T_world_right)}
    on = min(_surface_of(model, start["left"]), _surface_of(model, start["right"]))
    first_mover: Side = cfg.lead
    other: Side = "right" if first_mover == "left" else "left"
    steps = [
        Footstep(side=first_mover, T_world_sole=start[first_mover], surface=on),
        Footstep(side=other, T_world_sole=start[other], surface=on),
    ]
    if on == -1:
        steps += _approach(start, surfaces[0], cfg)
    prev_yaw = surfaces[on].yaw if on >= 0 else surfaces[0].yaw
    for i in range(on + 1, last + 1):
        t = surfaces[i]
        turn = math.degrees(abs(wrap_angle(t.yaw - prev_yaw)))
        if turn > cfg.max_turn_deg:
            raise PlanningError(
                f"tread {t.index}: turns {turn:.1f} deg from the previous one "
                f"(the feet follow at most {cfg.max_turn_deg:.1f} deg)"
            )
        prev_yaw = t.yaw
        if t.is_landing:
            walking_xy = 0.5 * (steps[-1].position[:2] + steps[-2].position[:2])
            pair = place_on_landing(t, cfg, walking_xy)
        else:
            pair = place_on_tread(t, cfg)
        for side in (cfg.lead, "right" if cfg.lead == "left" else "left"):
            steps.append(Footstep(side=side, T_world_sole=pair[side], surface=i))
    # Sides must alternate for the walk generator; a step-to gait always does.
    for a, b in zip(steps, steps[1:], strict=False):
        if a.side == b.side:
            raise PlanningError("internal: consecutive footsteps on the same side")
    return steps


def place_on_landing(
    landing: Tread, cfg: FootstepConfig, walking_xy: np.ndarray
) -> dict[str, np.ndarray]:
    """Both soles on the landing: heels ``landing_setback`` past its nosing, on the flight's line.

    The pair is centred where the line of ascent through ``walking_xy`` (the middle of the
    last pair of soles: on the last tread's walking line unless that pair was shifted to
    fit a winder's inner end) crosses the landing, not on the
    landing's centre: a spiral's landing is wider than the flight and its centre lies off
    the walking line, so stepping to it means a last step sideways (measured on this
    simulator: with a landing seen whole, 18 cm inwards, the robot fell on that step).
    When a sole does not fit there, the pair moves towards the landing's centre in 1 cm
    steps.

    Args:
        landing: The landing.
        cfg: Footstep geometry.
        walking_xy: Middle of the previous pair of soles, (2,) [m].

    Raises:
        PlanningError: No lateral position lets both soles (with margins) fit.
    """
    R = yaw_to_rotation(landing.yaw)
    x = -landing.depth / 2 + cfg.landing_setback + cfg.foot_length / 2
    y_walk = float((np.asarray(walking_xy, float) - landing.center[:2]) @ R[:2, 1])
    half = cfg.feet_spacing / 2
    n = int(math.ceil(abs(y_walk) / 0.01))
    for y in [y_walk - math.copysign(0.01 * k, y_walk) for k in range(n)] + [0.0]:
        pair = {}
        for side, sign in (("left", 1.0), ("right", -1.0)):
            p = landing.center + R @ np.array([x, y + sign * half, 0.0])
            p[2] = landing.height
            pair[side] = make_transform(R, p)
        if all(_fits(landing, T, cfg) for T in pair.values()):
            return pair
    raise PlanningError(
        f"tread {landing.index} (landing): a pair of soles does not fit between the flight's "
        f"walking line ({y_walk:+.3f} m from the landing's centre) and its centre"
    )
