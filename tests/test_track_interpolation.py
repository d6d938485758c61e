"""Tests of the linear interpolation on a line of nodes (railcosim_fmus.track_ground.elements), the
soil
surface probe of the track FMU and of both reference solvers."""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_fmus.track_ground.elements import linear_interpolation, locate_on_line

# non-uniform nodes, as a graded mesh would have
NODES = np.array([0.0, 0.325, 0.65, 1.3, 2.6, 2.925])


def test_weights_sum_to_one_and_stay_in_the_element():
    x = np.linspace(0.0, NODES[-1], 97)
    nodes, weights = linear_interpolation(NODES, x)
    assert nodes.shape == weights.shape == (97, 2)
    # (1 - xi) + xi: one rounding of 1 - xi, so within one ulp of 1
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, rtol=0, atol=2.3e-16)
    assert np.all((weights >= 0.0) & (weights <= 1.0))
    assert np.all(nodes[:, 1] == nodes[:, 0] + 1)
    assert np.all((NODES[nodes[:, 0]] <= x) & (x <= NODES[nodes[:, 1]]))


def test_exact_at_the_nodes():
    nodes, weights = linear_interpolation(NODES, NODES)
    # an inner node belongs to the element on its right, with all its weight
    np.testing.assert_array_equal(nodes[:-1, 0], np.arange(NODES.size - 1))
    np.testing.assert_array_equal(weights[:-1], [[1.0, 0.0]] * (NODES.size - 1))
    # the last node is clipped into the last element, with all the weight on itself
    np.testing.assert_array_equal(nodes[-1], [NODES.size - 2, NODES.size - 1])
    np.testing.assert_array_equal(weights[-1], [0.0, 1.0])


def test_reproduces_a_linear_field():
    field = 3.0e-5 - 2.0e-6 * NODES  # m, a tilted surface
    x = np.array([0.0, 0.1, 0.5, 1.0, 2.0, 2.9, NODES[-1]])
    nodes, weights = linear_interpolation(NODES, x)
    # a few roundings of numbers of size 3e-5
    np.testing.assert_allclose((weights * field[nodes]).sum(axis=1), 3.0e-5 - 2.0e-6 * x,
                               rtol=1e-14)


def test_scalar_position_gives_two_nodes():
    nodes, weights = linear_interpolation(NODES, 1.95)
    np.testing.assert_array_equal(nodes, [3, 4])
    np.testing.assert_allclose(weights, [0.5, 0.5], rtol=1e-15)


@pytest.mark.parametrize("x", [-1e-9, NODES[-1] + 1e-9, np.nan])
def test_positions_off_the_nodes_are_refused(x):
    with pytest.raises(ValueError, match="x = .* m: must lie on the nodes"):
        linear_interpolation(NODES, x)


def test_fewer_than_two_nodes_are_refused():
    with pytest.raises(ValueError, match="at least two nodes"):
        linear_interpolation(np.array([1.0]), 1.0)


def test_locate_on_line_clips_the_element():
    element, xi = locate_on_line(NODES, np.array([0.0, 0.65, NODES[-1]]))
    np.testing.assert_array_equal(element, [0, 2, NODES.size - 2])
    np.testing.assert_array_equal(xi, [0.0, 0.0, 1.0])
