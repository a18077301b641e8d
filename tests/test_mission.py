"""The closed-loop mission with perceived models only: lidar + scan-line grouping.

The headline test: on the default 10-step spiral the robot scans, reconstructs, fuses,
plans and climbs from its perceived models alone (ground truth only scores the run), and
the final fused model beats the scan-line row of Table I of Oßwald et al. 2011.
"""

import dataclasses
import json

import numpy as np
import pytest

from models.errors import ConfigError
from perception.metrics import TABLE_I
from sim.config import Config
from sim.mission import (
    Mission,
    MissionConfig,
    distrust,
    run_mission,
    trusted,
    vouched_by_neighbours,
)

WALL_CLOCK_KEYS = {"wall_time_s", "real_time_factor", "perception_ms_total"}


def _strip_wall_clock(value):
    """The report without wall-clock fields (``*_ms``, ``wall_time_s``, ...)."""
    if isinstance(value, dict):
        return {
            k: _strip_wall_clock(v)
            for k, v in value.items()
            if k not in WALL_CLOCK_KEYS and not k.endswith("_ms") and k != "runtime_s"
        }
    if isinstance(value, (list, tuple)):
        return [_strip_wall_clock(v) for v in value]
    return value


@pytest.mark.slow
def test_lidar_scanline_mission_reaches_the_top_and_beats_table_i():
    report = run_mission(Config(seed=0))
    assert not report.fell, report.reason
    assert report.reached_top, report.reason
    assert report.treads_reached == report.num_treads
    assert len(report.scans) >= 3, report.scans
    assert all(s["source"] == "lidar/scanline" for s in report.scans)
    err, paper = report.stair_errors, TABLE_I["scanline"]
    for key in ("height_cm", "width_cm", "depth_cm"):
        # Mean absolute error of the final fused model below the paper's mean [cm].
        assert err[key][0] < paper[key][0], (key, err[key], paper[key])
    assert err["false_steps"] == 0, err


@pytest.mark.slow  # two short missions, ~50 s on 2 cores
def test_same_seed_same_report():
    config = Config(seed=3)
    config = dataclasses.replace(config, mission=MissionConfig(max_scans=1))
    a = _strip_wall_clock(run_mission(config).to_dict())
    b = _strip_wall_clock(run_mission(config).to_dict())
    assert a["scans"], a
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)


def _flight(n=5, depth=0.28, width=0.9, rise=0.12, confidence=0.9):
    """A straight flight of ``n`` treads along +x (ground-truth-like, no landing)."""
    from models.geometry import StairModel, Tread

    treads = []
    for k in range(n):
        x0, z = k * depth, (k + 1) * rise
        poly = np.array(
            [
                [x0, -width / 2, z],
                [x0 + depth, -width / 2, z],
                [x0 + depth, width / 2, z],
                [x0, width / 2, z],
            ]
        )
        treads.append(
            Tread(
                index=k,
                center=np.array([x0 + depth / 2, 0.0, z]),
                yaw=0.0,
                rise=rise,
                depth=depth,
                width=width,
                polygon=poly,
                confidence=confidence,
            )
        )
    return StairModel(treads=tuple(treads), landing=None, source="test")


def test_trusted_treads():
    cfg = MissionConfig()
    model = _flight()
    assert all(trusted(model, k, cfg) for k in range(5))
    assert trusted(model, 5, cfg)  # past the treads (the landing): always trusted
    treads = list(model.treads)
    # Confidence below 0.7, width 6 cm > 5 cm off, depth 20 % > 15 % off the others' medians.
    treads[1] = dataclasses.replace(treads[1], confidence=0.5)
    treads[2] = dataclasses.replace(treads[2], width=0.96)
    treads[3] = dataclasses.replace(treads[3], depth=0.28 * 1.2)
    odd = dataclasses.replace(model, treads=tuple(treads))
    assert [trusted(odd, k, cfg) for k in range(5)] == [True, False, False, False, True]
    lax = MissionConfig(min_tread_confidence=0.0, width_tolerance=0.0, depth_tolerance=0.0)
    assert all(trusted(odd, k, lax) for k in range(5))


@pytest.mark.parametrize("name", ["min_tread_confidence", "width_tolerance", "depth_tolerance"])
def test_trust_config_validation(name):
    with pytest.raises(ConfigError, match=name):
        MissionConfig(**{name: -0.1})


@pytest.mark.slow  # one mission each, ~1 min on 2 cores
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_lidar_mission_reaches_the_top_for_other_seeds(seed):
    report = run_mission(Config(seed=seed))
    assert not report.fell, report.reason
    assert report.reached_top, report.reason
    assert report.treads_reached == report.num_treads


def _moved(model, k, *, along=0.0, across=0.0, dz=0.0, **fields):
    """``model`` with tread ``k`` moved by ``along`` / ``across`` its ascent and ``dz`` [m]."""
    t = model.treads[k]
    c, s = np.cos(t.yaw), np.sin(t.yaw)
    d = np.array([c * along - s * across, s * along + c * across, dz])
    treads = list(model.treads)
    treads[k] = dataclasses.replace(t, center=t.center + d, polygon=t.polygon + d, **fields)
    return dataclasses.replace(model, treads=tuple(treads))


@pytest.mark.parametrize(
    ("move", "words"),
    [
        ({"across": 0.15}, "+0.150 m across"),  # displaced along the tread (sideways)
        ({"along": 0.09}, "0.370 m along"),  # jumped forward (overlapping tread 3 by 32 %)
        ({"dz": 0.03}, "rise 0.150 m"),  # 3 cm too high: 1.7 times the 1.8 cm tolerance
    ],
)
def test_position_consistency(move, words):
    """A displaced tread is distrusted with the reason; its neighbours still fit their
    other neighbours and stay trusted."""
    cfg = MissionConfig()
    bad = _moved(_flight(), 2, **move)
    why = distrust(bad, 2, cfg)
    assert words in why, why
    for k in (0, 1, 3, 4):
        if "rise" in words and k == 3:  # the rise above a raised tread is short too
            continue
        assert trusted(bad, k, cfg), (k, distrust(bad, k, cfg))
    # Within the tolerances (4 cm across, 1 cm up): trusted.
    assert trusted(_moved(_flight(), 2, dz=0.01), 2, cfg)
    assert trusted(_moved(_flight(), 2, across=0.04, dz=0.01), 2, cfg)
    lax = MissionConfig(rise_tolerance=0.0, position_tolerance=0.0, max_overlap=0.0)
    assert trusted(bad, 2, lax)


def test_overlapping_outline_is_distrusted():
    """An outline reaching 15 cm into the next tread (its centre 7.5 cm forward, within the
    8 cm tolerance; depth check off): overlap 54 %, both treads distrusted."""
    model = _moved(_flight(), 2, along=0.075)
    t = model.treads[2]
    poly = t.polygon.copy()
    poly[[0, 3], 0] -= 0.075  # front edge back where it was...
    poly[[1, 2], 0] += 0.075  # ...back edge 15 cm into tread 3: 0.43 m deep
    treads = list(model.treads)
    treads[2] = dataclasses.replace(t, polygon=poly, depth=0.43)
    odd = dataclasses.replace(model, treads=tuple(treads))
    cfg = MissionConfig(depth_tolerance=0.0)
    for k in (2, 3):
        assert "tread 2 and tread 3 outlines overlap by 54 %" in distrust(odd, k, cfg)
    assert trusted(odd, 1, cfg) and trusted(odd, 4, cfg)


def test_low_confidence_tread_vouched_by_neighbours():
    """Only its confidence is low (or it is narrower) and it fits both neighbours:
    vouched for; displaced, wider, or under a tread of the wrong shape: not."""
    cfg = MissionConfig()
    low = _moved(_flight(), 2, confidence=0.5)
    assert distrust(low, 2, cfg).startswith("confidence 0.50")
    assert vouched_by_neighbours(low, 2, cfg)
    assert not vouched_by_neighbours(_moved(low, 2, across=0.15), 2, cfg)
    assert vouched_by_neighbours(_moved(low, 3, confidence=0.5), 2, cfg)  # same above
    assert not vouched_by_neighbours(_moved(low, 3, depth=0.4), 2, cfg)  # tread 3 merged
    # A partial view (8 cm narrower, its centre 4 cm off the walking line) is vouched for
    # too; a merged outline (8 cm wider) is not.
    narrow = _moved(_flight(), 2, across=0.04, width=0.82)
    assert distrust(narrow, 2, cfg).startswith("width 0.820 m")
    assert vouched_by_neighbours(narrow, 2, cfg)
    assert not vouched_by_neighbours(_moved(_flight(), 2, width=0.98), 2, cfg)
    # 12 cm narrower and 10 cm off the walking line: within 8 cm plus half the 12 cm.
    cut = _moved(_flight(), 2, across=0.10, width=0.78)
    assert distrust(cut, 2, cfg).startswith("width") and vouched_by_neighbours(cut, 2, cfg)
    assert not vouched_by_neighbours(_moved(_flight(), 2, across=0.15, width=0.78), 2, cfg)


class _Stub(Mission):
    """A mission without a world: only the tread-choice logic (:meth:`_next_target`)."""

    def __init__(self, model, on):
        self.config, self.model, self.on = Config(seed=0), model, on
        self.messages = []
        self.progress = self.messages.append
        self._rescans, self._stop_reason, self._untrusted = {}, "", None

    def _on(self):
        return self.on


def test_untrusted_next_treads_are_rescanned_then_stop_with_a_reason():
    cfg = MissionConfig()
    bad = _moved(_flight(n=6), 2, across=0.15)
    # From tread 0, tread 2 is the second ahead (visible): two rescans, then tread 1 only.
    m = _Stub(bad, on=0)
    assert [m._next_target(cfg) for _ in range(3)] == [None, None, 1]
    assert not m._stop_reason and "rescanning from here (2/2)" in m.messages[1]
    # From tread 1 it is the next one: two rescans, then stop with the reason.
    m.on = 1
    assert [m._next_target(cfg) for _ in range(3)] == [None, None, None]
    assert m._stop_reason.startswith("stopped on tread 1: tread 2 still untrusted after 2")
    assert "across" in m._stop_reason
    # A low-confidence next tread that fits both neighbours is climbed without rescans.
    m = _Stub(_moved(_flight(n=6), 2, confidence=0.5), on=1)
    assert m._next_target(cfg) == 3 and not m._stop_reason
    # No rescans allowed: stop at once.
    m = _Stub(bad, on=1)
    assert m._next_target(MissionConfig(untrusted_rescans=0)) is None and m._stop_reason


def test_height_kink_is_distrusted():
    """As in a measured run with a 1 deg head-pose error: tread 1 1.0 cm high, tread 2
    2.6 cm high, tread 3 1.1 cm low. The rise below tread 2 (0.136 m) is within 1.9 cm
    (15 % of the 0.125 m median) of the median, but tread 2 is 2.65 cm above the mean of
    its neighbours' heights (> 1.9 cm); tread 3's rise (0.083 m) fails by itself."""
    cfg = MissionConfig()
    model = _moved(_moved(_moved(_flight(n=6), 1, dz=0.01), 2, dz=0.026), 3, dz=-0.011)
    assert distrust(model, 2, cfg).startswith("height +2.")  # 2.65 cm
    assert distrust(model, 3, cfg).startswith("rise 0.083 m")
    assert trusted(model, 1, cfg)  # 0.0075 m below its neighbours' mean
    assert trusted(model, 2, MissionConfig(rise_tolerance=0.0))


class _Feet:
    """Measured soles for :class:`_Stub` (yaw 0, on a tread of :func:`_flight`)."""

    def __init__(self, **x_toe):
        self.poses = {}
        length = Config().climb.footsteps.foot_length
        for side, x in x_toe.items():
            T = np.eye(4)
            T[:3, 3] = [x - length / 2, 0.11 if side == "left" else -0.11, 0.36]
            self.poses[side] = T

    def T_world_foot(self, side):
        return self.poses[side]


def test_lead_foot_switches_when_its_toe_is_at_the_riser():
    """Tread 2 of the flight spans x in [0.56, 0.84]: a left toe 0.5 cm from its back edge
    (right toe 3 cm) makes the right foot lead; 2 cm is clear of the 1.5 cm limit."""
    m = _Stub(_flight(), on=2)
    m.world = _Feet(left=0.835, right=0.81)
    np.testing.assert_allclose(
        [m.toe_clearances()["left"], m.toe_clearances()["right"]], [0.005, 0.03], atol=1e-9
    )
    assert m._lead_foot() == "right" and "leading with the right foot" in m.messages[-1]
    m.world = _Feet(left=0.82, right=0.81)
    assert m._lead_foot() == "left"
    m.world = _Feet(left=0.835, right=0.839)  # the other toe is closer still: no switch
    assert m._lead_foot() == "left"


def test_top_tread_is_checked_against_the_tread_below():
    """The pair with the landing has no centre check, so the tread under the landing is
    judged by the tread below alone (an unchecked pair vouches for nothing)."""
    cfg = MissionConfig()
    flight = _flight(6)
    top = flight.treads[-1]
    landing = dataclasses.replace(top, index=5, is_landing=True, depth=1.0)
    model = dataclasses.replace(flight, treads=flight.treads[:-1], landing=landing)
    assert trusted(model, 4, cfg), distrust(model, 4, cfg)
    why = distrust(_moved(model, 4, across=0.15), 4, cfg)
    assert "+0.150 m across" in why, why


def test_toe_clearances_do_not_depend_on_the_outline_orientation():
    """planning.footsteps.tread_edges orients the outline: a clockwise copy of the tread
    gives the same clearances (1e-9 m) as the counter-clockwise one."""
    flight = _flight()
    treads = list(flight.treads)
    treads[2] = dataclasses.replace(treads[2], polygon=treads[2].polygon[::-1].copy())
    for model in (flight, dataclasses.replace(flight, treads=tuple(treads))):
        m = _Stub(model, on=2)
        m.world = _Feet(left=0.835, right=0.81)
        gaps = m.toe_clearances()
        np.testing.assert_allclose([gaps["left"], gaps["right"]], [0.005, 0.03], atol=1e-9)


def test_fusion_and_outlier_sections_reach_the_perception_step(monkeypatch):
    """``--set fusion.*`` / ``outliers.*`` reach the mission's perception call
    (sim.scan_perception.perceive_scan); ``mission.outlier_filter=false`` passes None."""
    import sim.mission
    from sim.config import load_config
    from sim.mission_report import MissionReport
    from sim.scanning import Scan

    calls, real = [], sim.mission.perceive_scan

    def spy(clouds, **kwargs):
        calls.append(kwargs)
        return real(clouds, **kwargs)

    monkeypatch.setattr(sim.mission, "perceive_scan", spy)
    monkeypatch.setattr(sim.mission, "stand_and_scan", lambda *a, **k: Scan(time_s=0.0))
    sets = ["fusion.neighbour_tolerance=0.05", "outliers.min_neighbours=3"]
    config = load_config(None, sets)
    assert config.fusion.neighbour_tolerance == 0.05 and config.outliers.min_neighbours == 3
    mission = Mission(config)
    try:
        mission.report = MissionReport()
        assert not mission.scan_and_perceive()  # no clouds: nothing usable
        mission.config = load_config(None, [*sets, "mission.outlier_filter=false"])
        mission.scan_and_perceive()
    finally:
        mission.close()
    assert calls[0]["fusion"] is config.fusion and calls[0]["outliers"] is config.outliers
    assert calls[1]["fusion"].neighbour_tolerance == 0.05 and calls[1]["outliers"] is None
    assert calls[0]["T_world_soles"].shape == (2, 4, 4)


def test_next_target_choice_names_the_untrusted_tread():
    """sim.mission_policy.next_target without a mission: the target, the tread that cut
    it short and the stop reason; the vouched-for next tread is climbed, the one after it
    still checked."""
    from sim.mission_policy import next_target

    cfg = MissionConfig()
    bad = _moved(_flight(n=6), 3, across=0.15)
    rescans = {}
    # Three treads a leg from tread 0: tread 3 is looked at again from tread 1.
    first = next_target(bad, 0, MissionConfig(treads_per_scan=3), rescans)
    assert (first.target, first.untrusted, first.stop_reason) == (1, 3, "")
    assert rescans == {}
    rescans[(2, 3)] = cfg.untrusted_rescans  # rescanned enough from tread 2
    stop = next_target(bad, 2, cfg, rescans)
    assert stop.target is None and stop.untrusted == 3
    assert stop.stop_reason.startswith("stopped on tread 2: tread 3 still untrusted after 2")
    # Tread 1 low on confidence but fitting both neighbours is climbed; tread 2 (the
    # goal, trusted) is the target.
    low = _moved(_flight(n=6), 1, confidence=0.5)
    messages = []
    vouched = next_target(low, 0, cfg, {}, messages.append)
    assert (vouched.target, vouched.untrusted) == (2, None)
    assert "fits both neighbours" in messages[0]


def test_cut_tread_with_the_flight_width_prior_is_judged_by_its_seen_width():
    """Issue #5 (review): a tread 12 cm narrower in view (its centre 10 cm off the walking
    line) whose width the stair model set to the flight's (``width_seen`` 0.78 m) is judged
    as the partial view it is: distrusted by its seen width and vouched for by its
    neighbours, as without the prior (before, the prior's 0.9 m left no across allowance
    and the tread counted as displaced)."""
    cfg = MissionConfig()
    prior = _moved(_flight(), 2, across=0.10, width_seen=0.78)
    assert distrust(prior, 2, cfg).startswith("width 0.780 m")
    assert vouched_by_neighbours(prior, 2, cfg)
