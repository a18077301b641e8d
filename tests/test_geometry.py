"""The shared geometric helpers of :mod:`models.geometry` (folded from several modules)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.geometry import wrap_angle
from perception import tread_pairs


def _wrap_reference(angle: float) -> float:
    # The formula each of the folded copies used (footsteps._wrap, metrics._wrap, tread_pairs).
    return (angle + math.pi) % (2 * math.pi) - math.pi


def test_wrap_angle_matches_the_folded_copies_exactly():
    rng = np.random.default_rng(5)
    angles = np.concatenate([rng.uniform(-20.0, 20.0, 2000), [0.0, math.pi, -math.pi, 1e-300]])
    for a in angles:
        a = float(a)
        assert wrap_angle(a) == _wrap_reference(a), a  # bit-identical, no tolerance
        assert wrap_angle(a) == tread_pairs.wrap_angle(a), a


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [(0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (1.5 * math.pi, -0.5 * math.pi)],
)
def test_wrap_angle_range(angle, wrapped):
    np.testing.assert_allclose(wrap_angle(angle), wrapped, atol=1e-12)  # [rad]
    assert -math.pi <= wrap_angle(angle) < math.pi
