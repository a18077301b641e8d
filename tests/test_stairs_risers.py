"""The stair model's riser choice by the crease of the tread pair (issue #5,
:mod:`perception.stairs_risers`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_stairs import TOL, front_edge, sample_polygon, sample_riser

from models.errors import ConfigError
from models.staircase import StairSpec, ground_truth
from perception.planes.base import make_plane
from perception.stairs import StairConfig, reconstruct


def _straight():
    return ground_truth(StairSpec(num_steps=6, turn_per_step_deg=0.0))


def _planes(groups):
    pts = np.concatenate(groups)
    planes, off = [], 0
    for g in groups:
        planes.append(make_plane(pts, np.arange(off, off + len(g))))
        off += len(g)
    return planes, pts


def _groups(truth, *, spacing=0.02, riser_spacing=0.01, skip_riser=None):
    """Floor, then per surface its tread and (but for ``skip_riser``) its front riser."""
    floor_xy = np.array([[-1.5, -1.5], [0.0, -1.5], [0.0, 1.5], [-1.5, 1.5]])
    groups = [sample_polygon(floor_xy, 0.0, 2 * spacing)]
    surfaces = truth.surfaces
    for k, t in enumerate(surfaces):
        prev = surfaces[k - 1].height if k > 0 else 0.0
        groups.append(sample_polygon(t.polygon[:, :2], t.height, spacing))
        if k != skip_riser:
            a, b = front_edge(t)
            groups.append(sample_riser(a, b, prev, t.height, riser_spacing))
    return groups


def _two_riser_pieces(truth, k: int):
    """Tread ``k``'s front riser seen as two pieces: a narrow one (40 % of the width)
    along the crease, a wider one (60 %) turned 8 deg about its centre."""
    groups = _groups(truth, skip_riser=k)
    t, below = truth.treads[k], truth.treads[k - 1]
    a, b = front_edge(t)
    aligned = sample_riser(a, a + 0.4 * (b - a), below.height, t.height, 0.01)
    c0, c1 = a + 0.4 * (b - a), b
    mid, half = 0.5 * (c0 + c1), 0.5 * (c1 - c0)
    ang = math.radians(8.0)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    turned = sample_riser(mid - rot @ half, mid + rot @ half, below.height, t.height, 0.01)
    return groups + [aligned, turned]


def test_riser_nearest_the_crease_wins():
    """Of two riser pieces passing every test, the one along the crease (40 % wide) is
    taken over the wider one turned by 8 deg: the tread's yaw is exact (1 mrad); with
    ``riser_crease_deg=None`` (the widest wins) it is off by more than 2 deg."""
    truth = _straight()
    k = 3
    planes, _ = _planes(_two_riser_pieces(truth, k))
    h = truth.treads[k].height
    crease = {round(s.height, 2): s for s in reconstruct(planes).treads}[round(h, 2)]
    widest = {
        round(s.height, 2): s
        for s in reconstruct(planes, StairConfig(riser_crease_deg=None)).treads
    }[round(h, 2)]
    np.testing.assert_allclose(crease.yaw, truth.treads[k].yaw, atol=TOL)
    assert abs(widest.yaw - truth.treads[k].yaw) > math.radians(2.0)


@pytest.mark.parametrize("value", [0.0, -1.0, 90.0, "3", True])
def test_riser_crease_deg_validated(value):
    with pytest.raises(ConfigError, match="riser_crease_deg"):
        StairConfig(riser_crease_deg=value)
