"""The bounds behind ``check_clearance`` (``nerfreach.planning.safety.verification``): the
separating-axis lower bound, the exact distance with its gradient, the tangent-plane and gap
bounds between dense samples, and the exact motion at the dense times."""

from __future__ import annotations

import numpy as np

from nerfreach.geometry import Polytope
from nerfreach.geometry.distance import translated_distance

__all__ = [
    "dense_motion",
    "distance_and_gradient",
    "gap_bound",
    "lower_bounds",
    "nearest",
    "tangent_bound",
    "vertex_support",
]


def vertex_support(vertices: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(k,) max over vertices of d^T v for each direction."""
    return (directions @ vertices.T).max(axis=1)


def lower_bounds(
    positions: np.ndarray, body: Polytope, obstacle: Polytope, extra_directions: np.ndarray
) -> np.ndarray:
    """(D,) lower bounds on distance(body + p, obstacle): largest separating-axis gap."""
    # Polytope rows are unit (normalized_halfspaces), so these are unit directions.
    directions = np.vstack(
        [np.asarray(obstacle.A, dtype=float), -np.asarray(body.A, dtype=float), extra_directions]
    )
    offsets = vertex_support(
        np.asarray(obstacle.vertices, dtype=float), directions
    ) + vertex_support(np.asarray(body.vertices, dtype=float), -directions)
    return (positions @ directions.T - offsets).max(axis=1)


def distance_and_gradient(
    body: Polytope, obstacle: Polytope, position: np.ndarray
) -> tuple[float, np.ndarray | None]:
    """The distance of ``body + position`` to ``obstacle`` and its gradient ``(x - y) / d``.

    ``d(p) = dist(p, obstacle ⊕ (−body))`` is convex in the translation p, so ``d(p') >=
    d(p) + g . (p' − p)`` for every p' (None when the sets touch: no gradient, 0 is the
    bound). coal (:func:`nerfreach.geometry.translated_distance`), no polytope per time.
    """
    value, x, y = translated_distance(body, obstacle, position, common_point=False)
    value = max(0.0, float(value))
    if value <= 0.0:
        return 0.0, None
    return value, (x - y) / value


def tangent_bound(value, gradient, velocity, accel_vector, width) -> float:
    """``min over s in [0, width]`` of ``value + g . (velocity s + accel s^2 / 2)``."""
    if gradient is None:
        return value
    alpha = float(gradient @ velocity)
    beta = float(gradient @ accel_vector)
    lowest = min(0.0, alpha * width + beta * width * width / 2.0)
    if beta > 0.0 and 0.0 < -alpha / beta < width:
        lowest = min(lowest, -alpha * alpha / (2.0 * beta))
    return value + lowest


def nearest(samples: np.ndarray, bounds: np.ndarray, evaluate) -> np.ndarray:
    """Exact distance to the nearest obstacle at each of ``samples`` (inf if none)."""
    result = np.full(len(samples), np.inf)
    if bounds.shape[0] == 0:
        return result
    for position, sample in enumerate(samples):
        best = np.inf
        for obstacle_index in np.argsort(bounds[:, sample]):
            if bounds[obstacle_index, sample] >= best:
                break
            best = min(best, evaluate(int(obstacle_index), int(sample)))
        result[position] = best
    return result


def dense_motion(times, velocities, inputs, dense_times, dense_factor: int):
    """Velocities and held accelerations at the dense times: (D, 3), (D, 3)."""
    times = np.asarray(times, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    inputs = np.asarray(inputs, dtype=float)
    count = len(times)
    if count == 1:
        return velocities.copy(), np.zeros((1, 3))
    interval = np.minimum(np.arange(len(dense_times)) // dense_factor, count - 2)
    held = inputs[: count - 1][interval]
    offsets = dense_times - times[interval]
    dense_velocities = velocities[interval] + held * offsets[:, None]
    dense_velocities[-1] = velocities[-1]
    return dense_velocities, held


def gap_bound(d_a, d_b, speed_a, speed_b, accel, width):
    """Lower bound on a 1-Lipschitz-in-position distance over a gap (module docstring)."""
    drift = accel * width * width / 2.0
    return np.maximum(
        np.maximum(d_a - speed_a * width - drift, d_b - speed_b * width - drift),
        (d_a + d_b - np.maximum(speed_a, speed_b) * width) / 2.0,
    )
