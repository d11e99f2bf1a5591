"""Direction sets for template polytopes and support-function sums."""

from __future__ import annotations

import itertools

import numpy as np

from nerfreach.errors import NerfreachError


def axis_directions(dim: int = 3) -> np.ndarray:
    """The unit vectors along the nonzero points of ``{-1, 0, 1}^dim``.

    In 3-D these are the 26 directions of a cube's 6 faces, 12 edges and 8 corners, in that
    order (2-D: 4 edges then 4 corners of a square).

    Args:
        dim: the space dimension (>= 1).

    Returns:
        (3^dim - 1, dim) unit vectors, ordered by the number of nonzero components.
    """
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
        raise NerfreachError(f"dim must be a positive integer, got {dim!r}")
    vectors = [v for v in itertools.product((-1.0, 0.0, 1.0), repeat=int(dim)) if any(v)]
    vectors.sort(key=lambda v: (sum(1 for c in v if c != 0.0), [-c for c in v]))
    directions = np.array(vectors, dtype=np.float64)
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)


def fibonacci_directions(n: int, dim: int = 3) -> np.ndarray:
    """``n`` quasi-uniform unit vectors: the Fibonacci (golden-angle) sphere in 3-D.

    In 2-D the directions are equally spaced angles on the circle.

    Args:
        n: how many directions (>= 1).
        dim: 2 or 3.

    Returns:
        (n, dim) unit vectors.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise NerfreachError(f"n must be a positive integer, got {n!r}")
    if dim == 2:
        angles = 2.0 * np.pi * np.arange(n) / n
        return np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if dim != 3:
        raise NerfreachError(f"dim must be 2 or 3 for fibonacci_directions, got {dim!r}")
    index = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * index / n
    radius = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    golden_angle = np.pi * (3.0 - np.sqrt(5.0))
    theta = golden_angle * index
    directions = np.stack([radius * np.cos(theta), radius * np.sin(theta), z], axis=1)
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)
