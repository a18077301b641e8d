"""Where the mission climbs next, when it rescans or stops, and which foot leads (ours).

The retry/stop policy of :class:`sim.mission.Mission` as functions of the fused model and
the measured soles (no simulator inside):

- :func:`surface_under_feet`: the perceived surface both soles stand on (within
  :data:`SURFACE_TOL` of its height).
- :func:`next_target`: up to ``treads_per_scan`` treads ahead, short of an untrusted tread
  (:func:`sim.trust.distrust`), which is rescanned from two treads below it, the nearest
  stance from which the lidar sees it, at most ``untrusted_rescans`` times per stance;
  then the mission stops with the reason instead of stepping onto it. The exception: the
  next tread, if its only faults are a low confidence or a partial (narrower) outline and
  it fits both neighbours (:func:`sim.trust.vouched_by_neighbours`), is climbed: the
  lidar cannot see the tread right in front of the feet, so rescans would not help.
- :func:`toe_clearances` and :func:`lead_foot`: the next leg leads with the other foot
  when the lead toe stands within ``toe_clearance`` of the riser ahead (measured: legs
  that started with the inner toe 0.7-1.2 cm from the riser fell).

Thresholds are fields of :class:`sim.mission_config.MissionConfig` (the papers have no
such rules: Oßwald et al. 2011, Sec. VII climb every reconstructed step).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, MutableMapping
from dataclasses import dataclass

import numpy as np

from models.geometry import StairModel
from planning.footsteps import FACING_COS, FootstepConfig, sole_corners, tread_edges
from sim.mission_config import MissionConfig
from sim.trust import distrust, vouched_by_neighbours

SURFACE_TOL = 0.05  # A sole is on a perceived tread when within this of its height [m].

Target = int | str | None
"""A tread index, ``"landing"`` for the top, or None (rescan first, or stop)."""


def surface_under_feet(model: StairModel, T_world_left, T_world_right) -> int:
    """Index into ``model.surfaces`` both measured soles stand on (-1: floor / unknown)."""
    best = -1
    for i, t in enumerate(model.surfaces):
        if all(
            abs(T[2, 3] - t.height) < SURFACE_TOL and t.contains_xy(T[:3, 3])
            for T in (T_world_left, T_world_right)
        ):
            best = i
    return best


@dataclass(frozen=True, kw_only=True)
class Choice:
    """The outcome of :func:`next_target`."""

    target: Target
    """Tread index to climb to, ``"landing"``, or None (rescan from here, or stop)."""
    untrusted: int | None = None
    """The untrusted tread that cut the target short (None: none)."""
    stop_reason: str = ""
    """Non-empty when the mission stops here (``target`` is None)."""


def next_target(
    model: StairModel,
    on: int,
    config: MissionConfig,
    rescans: MutableMapping[tuple[int, int], int],
    progress: Callable[[str], None] = lambda msg: None,
) -> Choice:
    """The tread to climb to next from surface ``on``, or a rescan, or a stop.

    Up to ``treads_per_scan`` treads, but an untrusted tread (:func:`sim.trust.distrust`)
    ``k`` is looked at again from two treads below it, the nearest stance from which the
    lidar sees it: a leg ends at ``k - 2``; from ``k - 2`` or ``k - 1`` the robot rescans,
    at most ``untrusted_rescans`` times per stance; then it climbs to ``k - 1`` if it is
    not there yet, and from ``k - 1`` the mission stops with the reason instead of
    stepping onto ``k``. The exception: when ``k`` is the next tread (``on + 1``) and
    :func:`sim.trust.vouched_by_neighbours` (its only faults are a low confidence or a
    partial, narrower outline, and it fits both neighbours), it is climbed without
    rescans, since the lidar cannot see the tread right in front of the feet; the treads
    after it are still checked.

    Args:
        model: The fused perceived model.
        on: Index into ``model.surfaces`` the feet stand on (-1: the floor).
        config: Trust thresholds, ``treads_per_scan`` and ``untrusted_rescans``.
        rescans: Rescans done per (stance, untrusted tread); updated in place.
        progress: Called with one-line status messages.

    Returns:
        The target, the untrusted tread that cut it short, and the stop reason if any.
    """
    n = len(model.treads)
    goal = on + config.treads_per_scan
    for k in range(on + 1, min(goal, n - 1) + 1):
        why = distrust(model, k, config)
        if not why:
            continue
        if k - 2 > on:
            progress(f"tread {k} untrusted ({why}): climbing to tread {k - 2}, rescanning")
            return Choice(target=k - 2, untrusted=k)
        if k == on + 1 and vouched_by_neighbours(model, k, config):
            progress(f"tread {k}: {why}, but it fits both neighbours: climbing onto it")
            continue
        done = rescans.get((on, k), 0)
        if done < config.untrusted_rescans:
            rescans[(on, k)] = done + 1
            progress(
                f"tread {k} untrusted ({why}): rescanning from here "
                f"({done + 1}/{config.untrusted_rescans})"
            )
            return Choice(target=None, untrusted=k)
        if k - 1 > on:
            progress(f"tread {k} still untrusted ({why}): climbing to tread {k - 1}")
            return Choice(target=k - 1, untrusted=k)
        where = "the floor" if on < 0 else f"tread {on}"
        reason = f"stopped on {where}: tread {k} still untrusted after {done} rescans ({why})"
        return Choice(target=None, untrusted=k, stop_reason=reason)
    if model.landing is not None and goal >= n:
        return Choice(target="landing")
    return Choice(target=min(goal, n - 1))


def toe_clearances(
    model: StairModel | None,
    on: int,
    T_world_soles: Mapping[str, np.ndarray],
    footsteps: FootstepConfig,
) -> dict[str, float]:
    """Distance of each measured sole's toe to the back edge of tread ``on`` [m].

    The back edge is the riser ahead: the edges whose inward normal points against the
    sole's forward axis (:data:`planning.footsteps.FACING_COS`, the planner's own edge
    classification, :func:`planning.footsteps.tread_edges`).

    Args:
        model: The fused perceived model (None: no clearances).
        on: Index into ``model.surfaces`` the feet stand on.
        T_world_soles: Measured sole poses by side (``left``, ``right``), 4x4 [m].
        footsteps: Sole length and width [m].

    Returns:
        Per side, the least distance of the sole's corners to those edges [m]; empty on
        the floor, the landing, or when the outline has no edge facing the toes.
    """
    if model is None or on < 0 or on >= len(model.treads):
        return {}
    poly, inward = tread_edges(model.treads[on])
    out = {}
    for side in ("left", "right"):
        T = T_world_soles[side]
        back = inward @ T[:2, 0] < -FACING_COS  # edges the toes face
        if not back.any():
            return {}
        corners = sole_corners(T, footsteps.foot_length, footsteps.foot_width)[:, :2]
        dist = np.einsum("cek,ek->ce", corners[:, None, :] - poly[None], inward)
        out[side] = float(dist[:, back].min())
    return out


def lead_foot(gaps: Mapping[str, float], lead: str, limit: float) -> tuple[str, str]:
    """``lead``, or the other foot when the lead toe is within ``limit`` [m] of the riser
    ahead and the other toe is farther (``gaps``: :func:`toe_clearances`).

    Returns:
        ``(foot, message)``: the foot to lead the next leg with, and a one-line message
        when it is not ``lead`` ('' otherwise).
    """
    other = "right" if lead == "left" else "left"
    if limit > 0 and gaps and gaps[lead] < limit and gaps[other] > gaps[lead]:
        return other, (
            f"{lead} toe {100 * gaps[lead]:.1f} cm from the riser ahead "
            f"({other} {100 * gaps[other]:.1f} cm): leading with the {other} foot"
        )
    return lead, ""


__all__ = [
    "SURFACE_TOL",
    "Choice",
    "lead_foot",
    "next_target",
    "surface_under_feet",
    "toe_clearances",
]
