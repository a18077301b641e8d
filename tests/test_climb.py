"""Full-physics stair climbing: the G1 walks up from the floor onto the landing.

Real physics only: no fixed or teleported base, no forces other than gravity, contacts
and the robot's own actuators. Success is judged on the world's ground truth.
"""

import dataclasses

import numpy as np
import pytest

from models.geometry import StairModel
from models.scene import SceneSpec
from models.staircase import StairSpec
from sim.climb import ClimbConfig, balance, climb
from sim.controller import WholeBodyController
from sim.world import World

UPRIGHT_DEG = 15.0  # Largest pelvis tilt accepted at the end [deg].


def _assert_on_landing(world: World):
    landing = world.stair_model.landing
    for side in ("left", "right"):
        corners = world.sole_corners(side)
        # Every sole corner over the landing and within 1 cm of its top surface.
        assert all(landing.contains_xy(c) for c in corners), side
        np.testing.assert_allclose(corners[:, 2], landing.height, atol=0.01, err_msg=side)
        assert world._landing_geom in world.sole_contacts(side), side
    assert world.pelvis_tilt_deg() < UPRIGHT_DEG
    assert world.failure() is None


def test_partial_climb_to_first_tread():
    world = World(SceneSpec(stairs=StairSpec()))
    result = climb(world, world.stair_model, up_to_tread=0)
    assert not result.fell, result.reason
    assert not result.reached_top
    assert result.treads_reached == 1
    first = world.stair_model.treads[0]
    for side in ("left", "right"):
        assert all(first.contains_xy(c) for c in world.sole_corners(side)), side
    assert world.pelvis_tilt_deg() < UPRIGHT_DEG


CASES = {
    "default_spiral": StairSpec(),
    "straight": StairSpec(turn_per_step_deg=0.0),
    "right_spiral": StairSpec(turn="right"),
    "rise_0.08": StairSpec(rise=0.08),
    "rise_0.15": StairSpec(rise=0.15),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_climbs_to_the_top(name):
    world = World(SceneSpec(stairs=CASES[name]))
    messages = []
    result = climb(world, world.stair_model, ClimbConfig(), progress=messages.append)
    print(
        f"{name}: reached_top={result.reached_top} reason={result.reason} "
        f"sim={result.sim_time_s:.1f}s wall={result.wall_time_s:.1f}s "
        f"rtf={result.real_time_factor:.2f}"
    )
    assert result.reached_top, result.reason
    assert not result.fell
    assert result.treads_reached == result.num_treads == CASES[name].num_treads
    assert messages and messages[-1]["t"] <= world.time
    _assert_on_landing(world)


@pytest.mark.slow
def test_climbs_in_segments_with_balancing_between():
    """The mission's pattern: climb two treads, stand still (scan), replan from the feet."""
    world = World(SceneSpec(stairs=StairSpec()))
    ctrl = WholeBodyController(world.model)
    result = None
    for up_to in (1, 3, 5, 7, None):
        result = climb(world, world.stair_model, up_to_tread=up_to, controller=ctrl)
        assert not result.fell, (up_to, result.reason)
        if up_to is not None:
            assert result.treads_reached == up_to + 1
            assert balance(world, ctrl, 2.0) is None
    assert result.reached_top, result.reason
    _assert_on_landing(world)


def _perturbed(model: StairModel, rng: np.random.Generator, dz: float, dxy: float, dyaw: float):
    """Every surface shifted by up to dxy, dz [m] and turned by up to dyaw [rad] (a sloppy
    perceived model); the polygon moves with the centre, the yaw error is the model's own."""

    def one(t):
        off = np.array([*rng.uniform(-dxy, dxy, 2), rng.uniform(-dz, dz)])
        yaw = t.yaw + rng.uniform(-dyaw, dyaw)
        return dataclasses.replace(t, center=t.center + off, polygon=t.polygon + off, yaw=yaw)

    return StairModel(
        treads=tuple(one(t) for t in model.treads), landing=one(model.landing), source="perturbed"
    )


@pytest.mark.slow
def test_climbs_on_a_model_with_errors():
    """Planning on a model 2 cm / 2 deg off: touchdown is detected early or searched late."""
    world = World(SceneSpec(stairs=StairSpec()))
    model = _perturbed(world.stair_model, np.random.default_rng(1), 0.02, 0.02, np.radians(2.0))
    result = climb(world, model)
    assert result.reached_top, result.reason
    _assert_on_landing(world)


@pytest.mark.slow
def test_climb_cost_against_physics_only():
    """Wall time of a climb versus stepping the same model through the same motion.

    The actuator commands of the climb are recorded and replayed open loop from the
    same start: MuJoCo is deterministic, so the replay retraces the climb exactly and
    costs only the physics. The ratio is printed, not asserted: a wall-time bound fails
    whenever other processes share the 2 cores (it did, at 3x, beside a benchmark run);
    `stairclimb bench climb` measures it (BENCHMARKS.md).
    """
    import time

    import mujoco

    world = World(SceneSpec(stairs=StairSpec()))
    ctrl = WholeBodyController(world.model)  # built outside the timing (loads the URDF)
    recorded = []
    step = world.step

    def recording_step(n=1):
        recorded.append((n, world.data.ctrl.copy()))
        step(n)

    world.step = recording_step
    result = climb(world, world.stair_model, controller=ctrl)
    assert result.reached_top, result.reason
    final = world.data.qpos.copy()
    world.reset()
    m, d = world.model, world.data
    t0 = time.perf_counter()
    for n, u in recorded:
        d.ctrl[:] = u
        mujoco.mj_step(m, d, nstep=n)
    physics_wall = time.perf_counter() - t0
    # The replay retraces the climb (1e-9).
    np.testing.assert_allclose(d.qpos, final, atol=1e-9)
    ratio = result.wall_time_s / physics_wall
    print(
        f"climb rtf={result.real_time_factor:.2f} ({result.wall_time_s:.2f} s wall), "
        f"physics-only rtf={d.time / physics_wall:.2f} ({physics_wall:.2f} s), ratio={ratio:.2f}"
    )
