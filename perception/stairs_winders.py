"""The walking line of winders pooled over their common axis.

An extension of the stair reconstruction of Oßwald et al. 2011 (Humanoids, Sec. VI-B;
:mod:`perception.stairs`), which treats straight flights only. The winders of a spiral
turn about one vertical axis (the newel) and share their inner and outer radii; their
going is defined on the walking line, the circle through the middle of the width (the
chord at that radius, as in :func:`models.staircase.ground_truth`). A single scan often
sees a winder's inner (or outer) end cut off, by the newel or the treads above, while its
neighbours show it: the middle of one tread's own extents then lies off the walking line,
and on a winder the going changes across the width (by ``2 sin(turn / 2)``, 0.31 m per m
at 18 deg), so its depth is off too (4 cm for a 14 cm shift).

For every run of consecutive winders (front and back edges turning by at least
``StairConfig.winder_min_turn_deg``, 4 deg, ours, in one sense), the axis is the
least-squares intersection of all their edge lines, the walking radius the middle of the
union of their edges' radial extents about it, and each winder's depth the distance
between its edge lines where they cross that circle, its centre the chord's midpoint.
A winder whose edges pass farther than ``winder_axis_tolerance`` (10 cm, ours) from the
axis, or whose turn differs from the run's median turn by more than
``winder_turn_tolerance_deg`` (5 deg, ours: a back side from a ragged outline), keeps its
own walking line and takes no part in the axis and radii (unless
``StairConfig.winder_ragged_back``, off by default, turns its front edge about the axis
for its back edge line).

Conventions: world z up; edge lines are ``n . q = c`` in xy, unit ``n`` along the ascent.
"""

from __future__ import annotations

import math

from perception.stairs_config import StairConfig


def _turn(line_f, line_b) -> float:
    """Signed angle from the front edge's normal to the back edge's [rad]."""
    return math.atan2(
        line_f[0] * line_b[1] - line_f[1] * line_b[0],
        line_f[0] * line_b[0] + line_f[1] * line_b[1],
    )


def winder_runs(results: list[dict], cfg: StairConfig, turns=None) -> list[list[int]]:
    """Indices of the runs (length >= 1) of consecutive winders turning in one sense.

    ``results`` hold per tread ``k`` (chain position), ``line_f`` and ``line_b``;
    ``turns``: their front-to-back turns [rad], if known.
    """
    if turns is None:
        turns = [_turn(r["line_f"], r["line_b"]) for r in results]
    min_turn = math.radians(cfg.winder_min_turn_deg)
    runs: list[list[int]] = []
    last_sign, last_k = 0, None
    for i, r in enumerate(results):
        t = turns[i]
        sign = 0 if abs(t) < min_turn else (1 if t > 0 else -1)
        if sign and sign == last_sign and last_k is not None and r["k"] == last_k + 1:
            runs[-1].append(i)
        elif sign:
            runs.append([i])
        last_sign, last_k = sign, r["k"]
    return runs


def _unit(x: float, y: float) -> tuple[float, float]:
    n = math.hypot(x, y) or 1.0
    return x / n, y / n


def _axis(lines) -> tuple[float, float] | None:
    """Least-squares intersection of lines ``(nx, ny, c)``; None when they are parallel."""
    a = b = d = e = f = 0.0
    for nx, ny, c in lines:
        a += nx * nx
        b += nx * ny
        d += ny * ny
        e += nx * c
        f += ny * c
    det = a * d - b * b
    if det < 1e-4:
        return None
    return ((d * e - b * f) / det, (a * f - b * e) / det)


def _on_circle(line, axis, radius, near):
    """The point of ``line`` at ``radius`` from ``axis`` closest to ``near``; None if none."""
    nx, ny, c = line
    h = c - (nx * axis[0] + ny * axis[1])
    if abs(h) >= radius:
        return None
    fx, fy = axis[0] + h * nx, axis[1] + h * ny
    s = math.sqrt(radius * radius - h * h)
    p = (fx - s * ny, fy + s * nx)
    q = (fx + s * ny, fy - s * nx)
    return p if math.dist(p, near) <= math.dist(q, near) else q


def pool_walking_line(results: list[dict], cfg: StairConfig) -> None:
    """Move the depth, walking-line point and centre of each winder onto the walking
    line of its run (module docstring), in place.

    Each result holds ``k``, ``line_f``, ``line_b`` (normals along the ascent), the edges
    ``f`` and ``b`` (end points), the ascent ``u``; ``p_f`` and ``depth`` are replaced.
    """
    turns = [_turn(r["line_f"], r["line_b"]) for r in results]  # once per tread
    for run in winder_runs(results, cfg, turns):
        rs = [(results[i], turns[i]) for i in run]
        seen = [(r, t) for r, t in rs if not r.get("partial")]
        if not seen:
            continue
        turn = sorted(t for _, t in seen)[len(seen) // 2]
        # Winders turning unlike the run (an edge from a ragged outline) keep their own.
        tol = math.radians(cfg.winder_turn_tolerance_deg)
        seen = [r for r, t in seen if abs(t - turn) <= tol]
        rs = [r for r, _ in rs]
        axis = _axis([ln for r in seen for ln in (r["line_f"][:3], r["line_b"][:3])])
        if axis is None:
            continue
        ends = [p for r in seen for p in (*r["f"], *r["b"])]
        radii = [math.dist(p, axis) for p in ends]
        radius = 0.5 * (min(radii) + max(radii))
        in_seen = {id(r) for r in seen}  # identity, as ``r is q`` (the records are dicts)
        ragged = []
        if cfg.winder_ragged_back:
            # A back side from the outline turning unlike the run (a ragged far boundary):
            # the front edge turned by the run's turn about the axis.
            ragged = [
                r
                for r in rs
                if not r.get("partial")
                and r.get("back_riser") is None
                and id(r) not in in_seen
                and abs(r["line_f"][2] - r["line_f"][0] * axis[0] - r["line_f"][1] * axis[1])
                <= cfg.winder_axis_tolerance  # the turned back edge keeps this distance
            ]
        for r in ragged:
            nx, ny, c = r["line_f"]
            cs, sn = math.cos(turn), math.sin(turn)
            bx, by = cs * nx - sn * ny, sn * nx + cs * ny
            h = c - (nx * axis[0] + ny * axis[1])
            r["line_b"] = (bx, by, bx * axis[0] + by * axis[1] + h)
            r["u"] = _unit(nx + bx, ny + by)
            r["ragged_back"] = True
        keep = [r for r in rs if r.get("partial") or r.get("ragged_back")]
        for r in keep + [r for r in rs if id(r) in in_seen]:
            if r.get("partial"):
                # Front out of view: the back edge turned back by the run's turn about the
                # axis (the distance of a line from the axis is kept).
                nx, ny, c = r["line_b"]
                cs, sn = math.cos(-turn), math.sin(-turn)
                fx, fy = cs * nx - sn * ny, sn * nx + cs * ny
                h = c - (nx * axis[0] + ny * axis[1])
                r["line_f"] = (fx, fy, fx * axis[0] + fy * axis[1] + h)
                r["u"] = _unit(fx + nx, fy + ny)
            lf, lb = r["line_f"], r["line_b"]
            off = max(  # two arguments, not a generator: the same first-maximum rule
                abs(lf[2] - lf[0] * axis[0] - lf[1] * axis[1]),
                abs(lb[2] - lb[0] * axis[0] - lb[1] * axis[1]),
            )
            if off > cfg.winder_axis_tolerance:
                continue
            (f0, f1), (b0, b1) = r["f"], r["b"]
            p_f = _on_circle(r["line_f"], axis, radius, ((f0[0] + f1[0]) / 2, (f0[1] + f1[1]) / 2))
            p_b = _on_circle(r["line_b"], axis, radius, ((b0[0] + b1[0]) / 2, (b0[1] + b1[1]) / 2))
            if p_f is None or p_b is None:
                continue
            ux, uy = r["u"]
            r["p_f"] = p_f
            r["depth"] = (p_b[0] - p_f[0]) * ux + (p_b[1] - p_f[1]) * uy


__all__ = ["pool_walking_line", "winder_runs"]
