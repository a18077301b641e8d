"""Strips of a larger plane handed back to it (:mod:`perception.planes.two_point_strips`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from models.errors import ConfigError
from perception.planes.two_point_config import TwoPointConfig
from perception.planes.two_point_refine import point_voxels
from perception.planes.two_point_strips import hand_back_strips


def _scene(rng, beyond=False):
    """A wall x = 0 (1000 points, noise-free, y in [0, 30] cm, z in [0, 12] cm), a strip of
    its foot as a group of its own (200 points, x uniform in +-3 mm, y in [0, 30] cm or,
    with ``beyond``, [20, 40] cm, z in [0.1, 3] mm: its own fit is horizontal, rms 0.9 mm),
    and a 10 cm wide face at 60 deg to the wall, 5-15 cm in front of it (200 points,
    noise-free)."""
    wall = np.column_stack(
        [np.zeros(1000), rng.uniform(0.0, 0.3, 1000), rng.uniform(0.0, 0.12, 1000)]
    )
    y0 = 0.2 if beyond else 0.0
    strip = np.column_stack(
        [
            rng.uniform(-0.003, 0.003, 200),
            rng.uniform(y0, y0 + 0.3 - 0.1 * beyond, 200),
            rng.uniform(0.0001, 0.003, 200),
        ]
    )
    s, t = rng.uniform(0.0, 0.1, 200), rng.uniform(0.0, 0.3, 200)
    c, d = np.cos(np.radians(60.0)), np.sin(np.radians(60.0))
    face = np.column_stack([0.05 + d * s, t, 0.06 + c * s])  # normal at 60 deg to x
    points = np.vstack([wall, strip, face])
    groups = [np.arange(1000), np.arange(1000, 1200), np.arange(1200, 1400)]
    return points - points.mean(axis=0), groups


def test_strip_points_beyond_their_plane_join_no_plane():
    # The strip runs 10 cm past the wall's end (y in [20, 40] cm, the wall's [0, 30] cm):
    # only its points inside the wall's extent join the wall, the others no plane.
    points, groups = _scene(np.random.default_rng(3), beyond=True)
    config = TwoPointConfig()
    out = hand_back_strips(points, groups, config, point_voxels(points, config))
    assert len(out) == 2, [len(g) for g in out]
    wall = out[0]
    added = wall[1000:]
    assert len(added) > 50, len(added)
    y = points[:, 1]
    y_wall = y[groups[0]]
    np.testing.assert_array_less(y[added], y_wall.max() + 1e-12)  # none past the wall's end
    past = groups[1][y[groups[1]] > y_wall.max()]
    assert len(past) > 50 and not np.isin(past, np.concatenate(out)).any()


def test_strip_goes_back_to_its_plane_and_faces_stay():
    points, groups = _scene(np.random.default_rng(0))
    config = TwoPointConfig()
    out = hand_back_strips(points, groups, config, point_voxels(points, config))
    assert len(out) == 2, [len(g) for g in out]
    wall, face = out
    np.testing.assert_array_equal(face, groups[2])  # the face at an angle is untouched
    # The strip points within 3 rms (trim_sigmas x the fit's sqrt(lambda_min), ~2.6 mm) of
    # the wall join it, the rest none:
    # x uniform in +-3 mm, so about 87 % of the 200 (the wall keeps all its own).
    np.testing.assert_array_equal(wall[:1000], groups[0])
    joined = len(wall) - 1000
    assert 150 <= joined <= 200, joined
    assert np.all(wall[1000:] >= 1000) and np.all(wall[1000:] < 1200)
    np.testing.assert_array_less(np.abs(points[wall[1000:], 0] - points[0, 0]), 0.003 + 1e-12)


def test_strip_rule_off_and_host_ratio():
    points, groups = _scene(np.random.default_rng(1))
    voxels = point_voxels(points, TwoPointConfig())
    off = hand_back_strips(points, groups, TwoPointConfig(strip_fraction=None), voxels)
    assert off is groups
    # The wall holds 5x the strip's points: not enough for a host ratio of 6.
    big = dataclasses.replace(TwoPointConfig(), strip_host_ratio=6.0)
    assert hand_back_strips(points, groups, big, voxels) is groups


@pytest.mark.parametrize("value", [0.0, 1.5, True, "0.5"])
def test_strip_fraction_validated(value):
    with pytest.raises(ConfigError, match="strip_fraction"):
        TwoPointConfig(strip_fraction=value)


def test_strip_host_ratio_validated():
    with pytest.raises(ConfigError, match="strip_host_ratio"):
        TwoPointConfig(strip_host_ratio=0.5)
    with pytest.raises(ConfigError, match="strip_host_ratio"):
        TwoPointConfig(strip_host_ratio=1.0)  # two equal planes could host each other
