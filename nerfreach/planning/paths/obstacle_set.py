"""The C-space obstacles as one table for the route search, and the exact segment test
(DESIGN §6b; ``nerfreach.planning.paths.route``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope

__all__ = [
    "ObstacleSet",
    "segment_hits",
]


class ObstacleSet:
    """C-space obstacles stacked for vectorised queries: rows, offsets and bounding boxes.

    Args:
        obstacles: the polytopes C_i (unit rows, as :class:`Polytope` keeps them).
        inflation: every offset is increased by this (``{A x <= b + inflation}``).
    """

    def __init__(self, obstacles: Sequence[Polytope], inflation: float = 0.0) -> None:
        self.count = len(obstacles)
        self.inflation = float(inflation)
        if self.count == 0:
            self.A = np.zeros((0, 3))
            self.b = np.zeros(0)
            self.owner = np.zeros(0, dtype=int)
            self.facet_counts = np.zeros(0, dtype=int)
            self.starts = np.zeros(0, dtype=int)
            self.lower = np.zeros((0, 3))
            self.upper = np.zeros((0, 3))
            return
        for index, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, Polytope) or obstacle.dim != 3:
                raise NerfreachError(
                    f"cspace_obstacles[{index}]: expected a 3-D Polytope, got {obstacle!r}"
                )
        self.A = np.vstack([obstacle.A for obstacle in obstacles])
        self.b = np.concatenate([obstacle.b for obstacle in obstacles]) + self.inflation
        counts = np.array([obstacle.num_facets for obstacle in obstacles])
        self.owner = np.repeat(np.arange(self.count), counts)
        self.facet_counts = counts
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.lower = np.array([obstacle.vertices.min(axis=0) for obstacle in obstacles])
        self.upper = np.array([obstacle.vertices.max(axis=0) for obstacle in obstacles])
        self.lower -= self.inflation
        self.upper += self.inflation
        self._rows = [slice(int(s), int(s + c)) for s, c in zip(self.starts, counts, strict=True)]

    def inflated(self, margin: float) -> ObstacleSet:
        """The same obstacles with every offset increased by ``margin`` more."""
        other = object.__new__(ObstacleSet)
        other.__dict__.update(self.__dict__)
        other.inflation = self.inflation + float(margin)
        other.b = self.b + float(margin)
        other.lower = self.lower - float(margin)
        other.upper = self.upper + float(margin)
        return other

    def rows(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """``(A_i, b_i + inflation)`` of obstacle ``index``."""
        rows = self._rows[index]
        return self.A[rows], self.b[rows]

    def near_box(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Indices of the obstacles whose bounding box meets the box [lower, upper]."""
        if self.count == 0:
            return np.zeros(0, dtype=int)
        overlap = np.all((self.lower <= upper) & (self.upper >= lower), axis=1)
        return np.flatnonzero(overlap)

    def contains(self, point: np.ndarray) -> bool:
        """Whether ``point`` lies in some (inflated) obstacle, boundary included."""
        if self.count == 0:
            return False
        near = self.near_box(point, point)
        for index in near:
            A, b = self.rows(int(index))
            if np.all(A @ point <= b):
                return True
        return False


def segment_hits(obstacles: ObstacleSet, start: np.ndarray, end: np.ndarray) -> bool:
    """Whether the closed segment [start, end] meets some (inflated) obstacle, exactly.

    Cyrus–Beck clipping: the segment ``p + t d``, ``t ∈ [0, 1]``, meets ``{A x <= b}``
    iff the interval ``{t ∈ [0, 1] : t (a_j·d) <= b_j − a_j·p  for all j}`` is nonempty.
    Touching counts as meeting. Only obstacles whose bounding box meets the segment's are
    clipped.
    """
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    near = obstacles.near_box(np.minimum(start, end), np.maximum(start, end))
    if len(near) == 0:
        return False
    direction = end - start
    rows = np.concatenate(
        [
            np.arange(obstacles.starts[i], obstacles.starts[i] + c)
            for i, c in zip(near, obstacles.facet_counts[near], strict=True)
        ]
    )
    A, b = obstacles.A[rows], obstacles.b[rows]
    rate = A @ direction
    room = b - A @ start
    tiny = 1e-15
    # Per row: the allowed t-interval [low_j, high_j] of t (a_j·d) <= room_j.
    safe_rate = np.where(np.abs(rate) > tiny, rate, 1.0)
    ratio = room / safe_rate
    low = np.where(rate < -tiny, ratio, -np.inf)
    high = np.where(rate > tiny, ratio, np.inf)
    # A parallel row that fails everywhere empties the interval.
    high = np.where((np.abs(rate) <= tiny) & (room < 0.0), -np.inf, high)
    counts = obstacles.facet_counts[near]
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    low = np.maximum(np.maximum.reduceat(low, offsets), 0.0)
    high = np.minimum(np.minimum.reduceat(high, offsets), 1.0)
    return bool(np.any(low <= high))
