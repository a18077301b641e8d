"""The shared geometric helpers of :mod:`models.geometry` (folded from several modules)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.geometry import counter_clockwise, polygon_area, polygon_signed_area, wrap_angle
from models.staircase import StairSpec, ground_truth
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


def _shoelace_sum(poly: np.ndarray) -> float:
    # The inline sum of the folded copies (staircase._ccw, footsteps.tread_edges, metrics).
    x, y = poly[:, 0], poly[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _random_polygons(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    polys = []
    for _ in range(n):
        k = int(rng.integers(3, 9))
        phi = np.sort(rng.uniform(0.0, 2 * math.pi, k))
        r = rng.uniform(0.1, 2.0, k)
        poly = np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(0, 3, k)])
        poly[:, :2] += rng.uniform(-5.0, 5.0, 2)
        polys.append(poly if rng.random() < 0.5 else poly[::-1])
    return polys


def test_polygon_area_and_orientation_match_the_folded_copies():
    rng = np.random.default_rng(2)
    for poly in _random_polygons(rng, 300):
        s = _shoelace_sum(poly)
        assert polygon_signed_area(poly) == 0.5 * s  # bit-identical
        assert polygon_area(poly) == 0.5 * abs(s)  # tread_pairs' former formula, bit-identical
        assert tread_pairs.polygon_area is polygon_area  # fusion's import is the one helper
        # staircase._ccw: kept when the area is > 0, else reversed (never 0 here)
        np.testing.assert_array_equal(counter_clockwise(poly), poly if s > 0 else poly[::-1])
        assert polygon_signed_area(counter_clockwise(poly)) > 0
        # metrics: the sign of the sum
        assert np.sign(polygon_signed_area(poly)) == np.sign(s)


def test_polygon_area_of_a_rectangle():
    rect = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.5], [0.0, 0.5]])
    np.testing.assert_allclose(polygon_signed_area(rect), 1.0, atol=1e-15)  # [m^2]
    np.testing.assert_allclose(polygon_signed_area(rect[::-1]), -1.0, atol=1e-15)
    np.testing.assert_allclose(polygon_area(rect[::-1]), 1.0, atol=1e-15)
    np.testing.assert_array_equal(counter_clockwise(rect[::-1]), rect[::-1][::-1])
    flat = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # zero area: kept as given
    np.testing.assert_array_equal(counter_clockwise(flat), flat)


@pytest.mark.parametrize("turn", ["left", "right"])
def test_ground_truth_outlines_are_counter_clockwise(turn):
    for t in ground_truth(StairSpec(turn=turn)).surfaces:
        assert polygon_signed_area(t.polygon) > 0, t.index
