"""One range check for the configs (:func:`models.validate.check_range`), one wording."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.errors import ConfigError
from models.robot import RobotConfig
from models.staircase import StairSpec
from models.validate import check_integer, check_range, is_number
from planning.footsteps import FootstepConfig
from sim.lidar_config import LidarConfig, LidarNoiseConfig


@pytest.mark.parametrize(
    ("value", "kwargs", "ok"),
    [
        (0.0, {}, True),
        (1.0, {}, True),
        (0.0, {"lo_open": True}, False),
        (1.0, {"hi_open": True}, False),
        (0.5, {"lo_open": True, "hi_open": True}, True),
        (-1e-12, {}, False),
        (1 + 1e-12, {}, False),
        (1, {}, True),
        (np.float64(0.25), {}, True),
        (math.nan, {}, False),
        (math.inf, {}, False),
        (True, {}, False),  # a bool is no number, though Python calls it an int
        ("0.5", {}, False),  # a string is rejected with ConfigError, not a TypeError
        (None, {}, False),
    ],
)
def test_check_range(value, kwargs, ok):
    if ok:
        check_range("x.y", value, 0.0, 1.0, **kwargs)
        return
    with pytest.raises(ConfigError) as info:
        check_range("x.y", value, 0.0, 1.0, **kwargs)
    assert info.value.field == "x.y" and info.value.value is value
    lb = "(" if kwargs.get("lo_open") else "["
    rb = ")" if kwargs.get("hi_open") else "]"
    assert info.value.allowed == f"must be a number in {lb}0.0, 1.0{rb}"
    assert isinstance(info.value, ValueError)


def test_unit_is_appended():
    with pytest.raises(ConfigError, match=r"^stairs\.width=3\.0 is invalid: .* \[0\.5, 2\.0\] m$"):
        check_range("stairs.width", 3.0, 0.5, 2.0, unit="m")


def test_no_upper_bound():
    check_range("x.y", 1e300, 0.0, math.inf, lo_open=True)
    for bad in (0.0, math.inf, math.nan, True):
        with pytest.raises(ConfigError) as info:
            check_range("x.y", bad, 0.0, math.inf, lo_open=True)
        assert info.value.allowed == "must be a number > 0.0"
    with pytest.raises(ConfigError, match=r"must be a number >= 0\.0 m$"):
        check_range("x.y", -1.0, 0.0, math.inf, unit="m")


def test_check_integer():
    check_integer("x.n", 3, 1, 3)
    check_integer("x.n", 10**9, 0)
    for bad, hi, allowed in [
        (0, 3, "must be an integer in [1, 3]"),
        (4, 3, "must be an integer in [1, 3]"),
        (2.0, 3, "must be an integer in [1, 3]"),  # a float, even a whole one
        (True, 3, "must be an integer in [1, 3]"),
        (np.int64(2), 3, "must be an integer in [1, 3]"),  # as before: numpy ints are no int
        (0, math.inf, "must be an integer >= 1"),
    ]:
        with pytest.raises(ConfigError) as info:
            check_integer("x.n", bad, 1, hi)
        assert info.value.field == "x.n" and info.value.allowed == allowed


def test_is_number():
    assert is_number(3) and is_number(-0.5) and is_number(np.float64(2.0))
    assert not (is_number(False) or is_number(math.nan) or is_number("1") or is_number(None))


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: StairSpec(rise=0.0),
            "stairs.rise=0.0 is invalid: must be a number in (0.0, 0.25]",
        ),
        (
            lambda: StairSpec(turn_per_step_deg=45.0),
            "stairs.turn_per_step_deg=45.0 is invalid: must be a number in [0.0, 45.0)",
        ),
        (
            lambda: LidarConfig(fov_deg=0.0),
            "lidar.fov_deg=0.0 is invalid: must be a number in (0.0, 360.0]",
        ),
        (
            lambda: LidarNoiseConfig(dropout_prob=1.5),
            "lidar.noise.dropout_prob=1.5 is invalid: must be a number in [0.0, 1.0]",
        ),
        (
            lambda: RobotConfig(foot_friction=0.0),
            "robot.foot_friction=0.0 is invalid: must be a number in [0.05, 3.0]",
        ),
        (
            lambda: FootstepConfig(riser_gap=0.0),
            "footsteps.riser_gap=0.0 is invalid: must be a number > 0.0",
        ),
        (
            lambda: FootstepConfig(side_margin=0.3),
            "footsteps.side_margin=0.3 is invalid: must be a number in [0.0, 0.2] m",
        ),
        (
            lambda: RobotConfig(armature=math.nan),
            "robot.armature=nan is invalid: must be a number in [0.0, 1.0]",
        ),
    ],
)
def test_the_three_configs_share_one_wording(make, message):
    with pytest.raises(ConfigError) as info:
        make()
    assert str(info.value) == message


def test_bools_are_rejected_where_they_used_to_pass():
    # Before the fold StairSpec and RobotConfig took True as 1 (inside [0.5, 2.0] m etc.).
    with pytest.raises(ConfigError, match=r"stairs\.width=True"):
        StairSpec(width=True)
    with pytest.raises(ConfigError, match=r"robot\.torque_limit_scale=True"):
        RobotConfig(torque_limit_scale=True)
    with pytest.raises(ConfigError, match=r"stairs\.rise='0\.1'"):
        StairSpec(rise="0.1")  # a TypeError from the comparison before the fold


def _configs():
    from models.scene import SceneConfig
    from perception.depth_filter import DepthFilterConfig
    from perception.outliers import OutlierConfig
    from perception.registration import RegistrationConfig
    from planning.walk import WalkConfig
    from sim.climb import ClimbConfig
    from sim.controller import ControllerConfig
    from sim.disturbances import PushConfig
    from sim.env import EnvConfig
    from sim.mission_config import MissionConfig
    from sim.stereo import StereoConfig
    from sim.world import FallConfig

    return [
        (lambda: SceneConfig(start_distance=0.1), "scene.start_distance=0.1", "[0.3, 3.0] m"),
        (lambda: WalkConfig(com_height=1.0), "walk.com_height=1.0", "[0.3, 0.8]"),
        (lambda: ClimbConfig(hold_s=-1.0), "climb.hold_s=-1.0", "[0, 30] s"),
        (lambda: ControllerConfig(rate_hz=10.0), "controller.rate_hz=10.0", "[50, 500] Hz"),
        (lambda: ControllerConfig(friction=0.0), "controller.friction=0.0", "> 0"),
        (lambda: PushConfig(force_n=-1.0, at_time_s=1.0), "disturbance.force_n=-1.0", "(0.0, "),
        (lambda: EnvConfig(w_height=-1.0), "env.w_height=-1.0", ">= 0"),
        (lambda: MissionConfig(hold_top_s=True), "mission.hold_top_s=True", "[0, 30] s"),
        (lambda: StereoConfig(hold_s=9.0), "stereo.hold_s=9.0", "[0.0, 5.0] s"),
        (lambda: FallConfig(max_tilt_deg=math.nan), "fall.max_tilt_deg=nan", "[1.0, 90.0]"),
        (lambda: OutlierConfig(distance_floor=2.0), "outliers.distance_floor=2.0", "[0, 1]"),
        (
            lambda: RegistrationConfig(max_tilt_deg=30.0),
            "registration.max_tilt_deg=30.0",
            "(0, 30) deg",
        ),
        (lambda: RegistrationConfig(max_shift=0.0), "registration.max_shift=0.0", "> 0 m"),
        (lambda: DepthFilterConfig(baseline=math.inf), "depth_filter.baseline=inf", "> 0"),
    ]


def test_every_folded_config_check_has_the_one_wording():
    for make, head, interval in _configs():
        with pytest.raises(ConfigError) as info:
            make()
        text = str(info.value)
        assert text.startswith(f"{head} is invalid: must be a number "), text
        assert interval in text, text


def test_every_folded_integer_check_has_the_one_wording():
    from perception.depth_filter import DepthFilterConfig
    from perception.outliers import OutlierConfig
    from perception.registration import RegistrationConfig
    from planning.walk import WalkConfig
    from sim.config import Config
    from sim.mission_config import MissionConfig
    from sim.stereo import StereoConfig

    cases = [
        (lambda: StairSpec(num_steps=2.5), "stairs.num_steps=2.5", "in [2, 30]"),
        (lambda: StairSpec(straight_steps=-1), "stairs.straight_steps=-1", "in [0, 9]"),
        (lambda: MissionConfig(max_scans=0), "mission.max_scans=0", "in [1, 100]"),
        (lambda: OutlierConfig(min_neighbours=0), "outliers.min_neighbours=0", "in [1, 100]"),
        (lambda: DepthFilterConfig(block=True), "depth_filter.block=True", "in [1, 16]"),
        (
            lambda: WalkConfig(single_support_timesteps=1),
            "walk.single_support_timesteps=1",
            "in [2, 100]",
        ),
        (lambda: RegistrationConfig(min_points=2), "registration.min_points=2", ">= 3"),
        (lambda: StereoConfig(width=8), "stereo.width=8", "in [16, 4096]"),
        (lambda: Config(seed=-1), "seed=-1", ">= 0"),
    ]
    for make, head, interval in cases:
        with pytest.raises(ConfigError) as info:
            make()
        assert str(info.value) == f"{head} is invalid: must be an integer {interval}"
