"""Footstep planner: soles inside their treads, step-to gait, refusals."""

import dataclasses
import math

import numpy as np
import pytest

from models.errors import ConfigError, PlanningError
from models.geometry import make_transform, yaw_to_rotation
from models.staircase import StairSpec, ground_truth
from planning.footsteps import FootstepConfig, place_on_landing, plan_footsteps, sole_corners


def _start(x=-0.7, y=0.0, yaw=0.0, spacing=0.237):
    R = yaw_to_rotation(yaw)
    left = make_transform(R, np.array([x, y, 0.0]) + R @ [0, spacing / 2, 0])
    right = make_transform(R, np.array([x, y, 0.0]) + R @ [0, -spacing / 2, 0])
    return left, right


SPECS = {
    "spiral_left": StairSpec(),
    "spiral_right": StairSpec(turn="right"),
    "straight": StairSpec(turn_per_step_deg=0.0),
    "steep": StairSpec(rise=0.15, turn_per_step_deg=20.0),
}


@pytest.mark.parametrize("name", SPECS)
def test_soles_inside_treads_with_margins(name):
    spec = SPECS[name]
    model = ground_truth(spec)
    cfg = FootstepConfig()
    steps = plan_footsteps(model, *_start(), cfg)
    surfaces = model.surfaces
    on_stairs = [s for s in steps if s.surface >= 0]
    # Step-to: two footsteps (left and right) on every tread and on the landing.
    assert len(on_stairs) == 2 * len(surfaces)
    for i, t in enumerate(surfaces):
        pair = [s for s in on_stairs if s.surface == i]
        assert sorted(s.side for s in pair) == ["left", "right"]
        for s in pair:
            # Sole height equals the tread top (1e-9 m), yaw along the ascent (1e-9 rad).
            np.testing.assert_allclose(s.position[2], t.height, atol=1e-9)
            np.testing.assert_allclose(math.remainder(s.yaw - t.yaw, 2 * math.pi), 0.0, atol=1e-9)
            for c in sole_corners(s.T_world_sole, cfg.foot_length, cfg.foot_width):
                # Every corner inside the tread, at least the smallest margin from its edges.
                margin = min(cfg.nosing_margin, cfg.riser_margin, cfg.side_margin) - 1e-6
                assert t.contains_xy(c, margin=margin), (name, i, s.side, c)
        left = next(s for s in pair if s.side == "left")
        right = next(s for s in pair if s.side == "right")
        # The left sole is on the left of the right one, feet_spacing apart (1 mm).
        lateral = yaw_to_rotation(t.yaw).T @ (left.position - right.position)
        np.testing.assert_allclose(lateral[1], cfg.feet_spacing, atol=1e-3)
    # Sides alternate, as placo's support builder needs.
    assert all(a.side != b.side for a, b in zip(steps, steps[1:], strict=False))
    # Approach ends in a stance before the first riser: toes riser_gap away (1 mm).
    floor = [s for s in steps if s.surface == -1]
    for s in floor[-2:]:
        toe = s.position[0] + cfg.foot_length / 2
        np.testing.assert_allclose(toe, -cfg.riser_gap, atol=1e-3)


def test_approach_steps_bounded():
    model = ground_truth(StairSpec())
    cfg = FootstepConfig()
    steps = plan_footsteps(model, *_start(x=-1.5, y=0.1, yaw=0.3), cfg)
    floor = [s for s in steps if s.surface == -1]
    prev = {s.side: s for s in floor[:2]}
    for s in floor[2:]:
        other = prev["right" if s.side == "left" else "left"]
        # A landing sole is at most ~2 approach steps (+ spacing) from the other sole.
        assert np.linalg.norm(s.position[:2] - other.position[:2]) < 2 * cfg.approach_step + 0.25
        prev[s.side] = s


def test_up_to_tread_and_replan_from_tread():
    model = ground_truth(StairSpec())
    steps = plan_footsteps(model, *_start(), up_to_tread=1)
    assert steps[-1].surface == 1 and steps[-2].surface == 1
    # Replanning from the feet on tread 1 continues at tread 2.
    again = plan_footsteps(model, steps[-2].T_world_sole, steps[-1].T_world_sole)
    assert again[0].surface == 1 and again[2].surface == 2
    assert again[-1].surface == len(model.treads)


def test_refuses_shallow_tread():
    model = ground_truth(StairSpec(going=0.22, turn_per_step_deg=0.0))
    with pytest.raises(PlanningError, match="tread 0: a pair of soles"):
        plan_footsteps(model, *_start())


def test_refuses_sharp_turn():
    model = ground_truth(StairSpec(turn_per_step_deg=18.0))
    with pytest.raises(PlanningError, match=r"tread 4: turns 18\.0 deg"):
        plan_footsteps(model, *_start(), FootstepConfig(max_turn_deg=15.0))


def test_refuses_narrow_winder():
    # 40 deg winders on a 0.28 m going: the inner end of the tread is too short.
    model = ground_truth(StairSpec(turn_per_step_deg=40.0, width=0.6, straight_steps=3))
    with pytest.raises(PlanningError, match="tread 3"):
        plan_footsteps(model, *_start(), FootstepConfig(max_turn_deg=45.0))


def test_config_validated():
    with pytest.raises(ConfigError, match="footsteps.feet_spacing"):
        FootstepConfig(feet_spacing=0.05)
    with pytest.raises(ConfigError, match="footsteps.lead"):
        FootstepConfig(lead="middle")


@pytest.mark.parametrize("shift", [0.18, -0.18])
def test_landing_soles_stay_on_the_flights_walking_line(shift):
    """A landing seen wider, its centre 18 cm to one side of the walking line: the last pair
    still lands straight ahead of the pair on the last tread (no sideways last step)."""
    model = ground_truth(StairSpec())
    land = model.landing
    R = yaw_to_rotation(land.yaw)
    center = land.center + R @ np.array([0.0, shift, 0.0])
    hx, hy = land.depth / 2, land.width / 2 + abs(shift)
    corners = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
    wide = dataclasses.replace(land, center=center, width=2 * hy, polygon=center + corners @ R.T)
    moved = dataclasses.replace(model, landing=wide)
    for m in (model, moved):
        steps = plan_footsteps(m, *_start())
        top = len(m.surfaces) - 1
        last = [s.position for s in steps if s.surface == top - 1]
        on_landing = [s for s in steps if s.surface == top]
        assert len(last) == 2 and len(on_landing) == 2
        lateral = np.mean([s.position for s in on_landing], axis=0) - np.mean(last, axis=0)
        assert abs(float(lateral[:2] @ R[:2, 1])) < 0.01  # on the walking line [m]
        for s in on_landing:
            cfg = FootstepConfig()
            corners_xy = sole_corners(s.T_world_sole, cfg.foot_length, cfg.foot_width)
            assert all(m.landing.contains_xy(c) for c in corners_xy)


def test_landing_pair_moves_towards_the_centre_when_the_line_misses_it():
    """Walking line 0.3 m outside a 0.9 m landing: the pair is put where both soles fit."""
    model = ground_truth(StairSpec())
    land = model.landing
    R = yaw_to_rotation(land.yaw)
    walking_xy = (land.center + R @ np.array([0.0, 0.3, 0.0]))[:2]
    pair = place_on_landing(land, FootstepConfig(), walking_xy)
    cfg = FootstepConfig()
    lateral = [float((pair[s][:3, 3] - land.center) @ R[:, 1]) for s in ("left", "right")]
    limit = land.width / 2 - cfg.side_margin - cfg.foot_width / 2
    assert max(abs(v) for v in lateral) <= limit + 1e-9
    assert max(lateral) > limit - 0.011  # as near the walking line as fits (1 cm steps)
