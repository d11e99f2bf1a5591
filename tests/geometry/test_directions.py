"""Direction sets."""

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import axis_directions, fibonacci_directions


def test_axis_directions_are_the_26_cube_directions_in_order():
    directions = axis_directions()
    assert directions.shape == (26, 3)
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    nonzero = np.count_nonzero(np.abs(directions) > 1e-12, axis=1)
    assert nonzero.tolist() == [1] * 6 + [2] * 12 + [3] * 8
    assert len({tuple(np.round(d, 12)) for d in directions}) == 26
    assert np.allclose(directions.sum(axis=0), 0.0)  # symmetric set
    assert axis_directions(2).shape == (8, 2)


def test_fibonacci_directions_are_unit_and_spread():
    directions = fibonacci_directions(200)
    assert directions.shape == (200, 3)
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    cosines = directions @ directions.T
    np.fill_diagonal(cosines, -1.0)
    nearest = np.arccos(np.clip(cosines.max(axis=1), -1.0, 1.0))
    # Quasi-uniform: nearest-neighbour angles within a factor ~2 of the ideal spacing.
    ideal = np.sqrt(4.0 * np.pi / 200)
    assert nearest.min() > 0.5 * ideal and nearest.max() < 1.5 * ideal
    assert np.linalg.norm(directions.mean(axis=0)) < 0.02
    circle = fibonacci_directions(6, dim=2)
    assert np.allclose(np.linalg.norm(circle, axis=1), 1.0)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_direction_errors(bad):
    with pytest.raises(NerfreachError, match="n must be a positive integer"):
        fibonacci_directions(bad)
    with pytest.raises(NerfreachError, match="dim"):
        fibonacci_directions(10, dim=4)
    with pytest.raises(NerfreachError, match="dim must be a positive integer"):
        axis_directions(0)
