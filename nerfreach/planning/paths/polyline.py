"""Arc-length parametrised polylines: the route's and the global guide's path."""

from __future__ import annotations

import numpy as np

__all__ = ["arc_lengths", "point_at", "project"]


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """``(K,)`` arc length at each of the ``(K, 3)`` points (empty for no points)."""
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def point_at(points: np.ndarray, lengths: np.ndarray, arc_length) -> np.ndarray:
    """The point at ``arc_length`` along the polyline (clamped to its ends): ``(D,)`` for a
    float, ``(..., D)`` for an array of arc lengths."""
    s = np.clip(np.asarray(arc_length, dtype=float), 0.0, lengths[-1])
    return np.stack([np.interp(s, lengths, points[:, d]) for d in range(points.shape[1])], -1)


def project(points: np.ndarray, lengths: np.ndarray, position: np.ndarray) -> float:
    """Arc length of the polyline point closest to ``position`` (0 for fewer than 2 points)."""
    if len(points) < 2:
        return 0.0
    position = np.asarray(position, dtype=float).reshape(points.shape[1])
    segments = np.diff(points, axis=0)
    squared = np.einsum("ij,ij->i", segments, segments)
    fraction = np.einsum("ij,ij->i", position - points[:-1], segments)
    fraction = np.clip(fraction / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    closest = points[:-1] + fraction[:, None] * segments
    index = int(np.argmin(np.linalg.norm(closest - position, axis=1)))
    return float(lengths[index] + fraction[index] * (lengths[index + 1] - lengths[index]))
