"""The gymnasium env: API checks, reward bookkeeping, determinism, the zero-action climb."""

import warnings

import gymnasium as gym
import numpy as np
import placo  # noqa: F401  (imported before warnings are recorded: pinocchio warns on import)
import pytest
from gymnasium.utils.env_checker import check_env

import sim  # noqa: F401  (registers StairClimb-v0)
from sim.env import EnvConfig, StairClimbEnv


@pytest.fixture(scope="module")
def env():
    e = gym.make("StairClimb-v0", render_mode="rgb_array")
    yield e
    e.close()


def test_check_env_passes_without_warnings(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_reward_is_the_sum_of_its_terms_and_resets_are_deterministic(env):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.2, 0.2, size=(10, env.action_space.shape[0])).astype(np.float32)

    def rollout():
        obs0, _ = env.reset(seed=3)
        out = [obs0]
        for a in actions:
            obs, r, term, trunc, info = env.step(a)
            terms = info["reward_terms"]
            assert set(terms) == {"progress", "height", "upright", "effort"}
            assert r == sum(terms.values())  # exactly: the reward is built as this sum
            out.append(obs)
        return np.array(out)

    a, b = rollout(), rollout()
    np.testing.assert_array_equal(a, b)
    assert env.observation_space.contains(a[-1])


def test_render_modes():
    e = StairClimbEnv(render_mode="depth_array", width=64, height=48)
    e.reset(seed=0)
    depth = e.render()
    assert depth.shape == (48, 64) and np.all(depth > 0)
    e.close()


def test_bad_env_config_is_rejected():
    with pytest.raises(ValueError, match="env.action_mode"):
        EnvConfig(action_mode="position")


@pytest.mark.slow
def test_zero_action_policy_reaches_the_top():
    e = StairClimbEnv()
    e.reset(seed=0)
    zero = np.zeros(e.action_space.shape, np.float32)
    total = 0.0
    while True:
        _, r, terminated, truncated, info = e.step(zero)
        total += r
        if terminated or truncated:
            break
    assert info["reached_top"] and info["failure"] is None, info
    assert info["treads_reached"] == 9
    assert total > 0


@pytest.mark.slow  # one standing lidar sweep in the reset (~10-30 s on 2 cores)
def test_lidar_reset_perceives_like_the_mission():
    """With ``perception="lidar"`` the reset scans and plans on the perceived model,
    perceived as the mission's first scan is (outlier filter, registration, fusion)."""
    from models.staircase import ground_truth
    from perception.metrics import stair_errors

    e = StairClimbEnv(EnvConfig(perception="lidar"))
    try:
        obs, _ = e.reset(seed=0)
        assert e.observation_space.contains(obs)
        err = stair_errors(e._model, ground_truth(e.config.scene.stairs))
    finally:
        e.close()
    assert err["false_steps"] == 0, err
    # The first treads in view from the start pose: 4, as the mission's first scan sees
    # with the outlier filter (report.json scans[0].treads_seen of `stairclimb climb
    # --seed 0`; without the filter this reset scan gave 5).
    assert err["steps_found"] >= 4, err
    assert err["height_cm"][0] < 1.0, err  # registered on the soles, as in the mission


def _faulty_scan(prob=0.03, seed=0):
    """A synthetic nodding-lidar scan of a straight flight (perception.synthetic) with a
    fraction ``prob`` of its returns replaced by spurious ranges, uniform in 0.02-5.6 m."""
    from perception.cloud import PointCloud
    from perception.synthetic import nodding_lidar_scan, straight_stairs
    from sim.scanning import Scan

    cloud = nodding_lidar_scan(straight_stairs())
    rng = np.random.default_rng(seed)
    valid = np.flatnonzero(cloud.valid)
    bad = rng.choice(valid, size=int(prob * len(valid)), replace=False)
    dirs = cloud.points[bad] - cloud.origins[bad]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = cloud.points.copy()
    points[bad] = cloud.origins[bad] + dirs * rng.uniform(0.02, 5.6, size=(len(bad), 1))
    faulty = PointCloud(points=points, shape=cloud.shape, origins=cloud.origins)
    return Scan(time_s=0.0, clouds={"lidar": faulty}), len(bad)


def test_lidar_reset_perceives_through_the_mission_call_path(monkeypatch):
    """The env's reset scan and the mission's scan go through one function
    (sim.scan_perception.perceive_scan): the same scan gives the same fused model, with
    the outlier filter and the fusion and outlier settings of each config."""
    import dataclasses
    import json

    import sim.mission
    import sim.scanning
    from perception.fusion import FusionConfig
    from perception.outliers import OutlierConfig
    from sim.config import Config
    from sim.mission import Mission, MissionConfig, MissionReport

    scan, injected = _faulty_scan()

    def fake_stand_and_scan(*args, **kwargs):
        return scan

    monkeypatch.setattr(sim.scanning, "stand_and_scan", fake_stand_and_scan)
    monkeypatch.setattr(sim.mission, "stand_and_scan", fake_stand_and_scan)
    fusion, outliers = FusionConfig(neighbour_tolerance=0.05), OutlierConfig(min_neighbours=3)
    mission = Mission(Config(seed=0, fusion=fusion, outliers=outliers))
    try:
        for on in (True, False):
            env = StairClimbEnv(
                EnvConfig(perception="lidar", outlier_filter=on, fusion=fusion, outliers=outliers)
            )
            try:
                env_model = env._scan_model()
            finally:
                env.close()
            mission.config = dataclasses.replace(
                mission.config, mission=MissionConfig(outlier_filter=on)
            )
            mission.model, mission.report = None, MissionReport()
            assert mission.scan_and_perceive()
            assert json.dumps(env_model.to_dict()) == json.dumps(mission.model.to_dict())
            removed = mission.report.scans[0]["outliers_removed"]
            if on:  # most spurious returns removed (~4 % land on a surface by chance)
                assert 0.8 * injected <= removed <= 1.2 * injected, (removed, injected)
                assert len(mission.model.treads) == 5  # the flight's 5 treads below the landing
            else:
                assert removed == 0
    finally:
        mission.close()
