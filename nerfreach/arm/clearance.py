"""Clearances between the arm's spheres and convex obstacles: sound lower bounds, in batches.

For a convex polytope ``O = {x : A x <= b}`` with unit rows and any point p, every ``y in O``
has ``|p − y| >= a_j·(p − y) >= a_j·p − b_j``, so ``max_j (a_j·p − b_j)`` is a lower bound on
the distance from p to O (exact where the nearest point of O lies inside a facet, smaller
near edges and corners; negative inside). A sphere of radius ρ at p is then clear of O by at
least ``max_j (a_j·p − b_j) − ρ``. :func:`sphere_clearance` evaluates that bound for a whole
batch of configurations at once, and :func:`refine_clearance` replaces it by the exact
distance (coal, :func:`nerfreach.geometry.distance.signed_distances`) where a caller needs
the last millimetres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nerfreach.geometry.distance import signed_distances
from nerfreach.geometry.polytope import Polytope

__all__ = ["ObstacleSet", "refine_clearance", "sphere_clearance"]


class ObstacleSet:
    """The obstacles of a scene as stacked unit half-spaces, for batched distance bounds.

    Args:
        obstacles: 3-D convex polytopes in the world frame.
    """

    def __init__(self, obstacles: Sequence[Polytope]) -> None:
        self.polytopes = tuple(obstacles)
        rows = [np.asarray(P.A, float) for P in self.polytopes]
        norms = [np.linalg.norm(A, axis=1) for A in rows]
        self._A = [A / n[:, None] for A, n in zip(rows, norms, strict=True)]
        self._b = [np.asarray(P.b, float) / n for P, n in zip(self.polytopes, norms, strict=True)]
        self._ball_center = np.array([np.asarray(P.vertices).mean(axis=0) for P in self.polytopes])
        self._ball_radius = np.array(
            [
                np.linalg.norm(np.asarray(P.vertices) - c, axis=1).max()
                for P, c in zip(self.polytopes, self._ball_center, strict=True)
            ]
        )

    def __len__(self) -> int:
        return len(self.polytopes)

    def plane_distance(self, points: np.ndarray) -> np.ndarray:
        """Lower bounds on the signed distance of ``points`` (..., 3) to each obstacle: (..., K)."""
        points = np.asarray(points, float)
        out = np.empty(points.shape[:-1] + (len(self.polytopes),))
        for k, (A, b) in enumerate(zip(self._A, self._b, strict=True)):
            out[..., k] = np.max(points @ A.T - b, axis=-1)
        return out


def sphere_clearance(
    centers: np.ndarray, radii: np.ndarray, obstacles: ObstacleSet, needed: np.ndarray | None = None
) -> np.ndarray:
    """Lower bounds on each sphere's clearance to the nearest obstacle.

    Each obstacle's bounding ball gives the first, cheap bound ``|p − c| − R``; the plane
    bound (the larger of the two is kept) is evaluated only where the ball bound is at most
    ``needed`` (all entries when None), since a caller asking whether the clearance exceeds
    ``needed`` learns nothing more from it elsewhere.

    Args:
        centers: (M, S, 3) world sphere centres (from ``forward_spheres``).
        radii: (S,) sphere radii.
        obstacles: the scene's obstacles.
        needed: optional (M, S) clearances the caller compares against.

    Returns:
        (M, S) lower bounds on ``min_k distance(sphere, obstacle k)`` (``+inf`` with none).
    """
    radii = np.asarray(radii, float)
    result = np.full(centers.shape[:-1], np.inf)
    for k in range(len(obstacles)):
        ball = np.linalg.norm(centers - obstacles._ball_center[k], axis=-1)
        bound = ball - obstacles._ball_radius[k] - radii
        limit = np.minimum(result, np.inf if needed is None else needed)
        index = np.nonzero(bound <= limit)
        if len(index[0]):
            A, b = obstacles._A[k], obstacles._b[k]
            planes = np.max(centers[index] @ A.T - b, axis=-1) - radii[index[-1]]
            bound[index] = np.maximum(bound[index], planes)
        result = np.minimum(result, bound)
    return result


def refine_clearance(
    centers: np.ndarray, radii: np.ndarray, obstacles: ObstacleSet, lower: np.ndarray, below: float
) -> np.ndarray:
    """``lower`` with every entry below ``below`` replaced by the exact clearance (coal).

    The exact value is ``min_k signed_distance(centre, O_k) − radius``; it is never smaller
    than the plane bound, so the result is still a lower bound (and exact where refined).
    """
    refined = np.array(lower, dtype=float, copy=True)
    index = np.argwhere(refined < below)
    if len(index) == 0 or len(obstacles) == 0:
        return refined
    points = centers[index[:, 0], index[:, 1]]
    exact = np.min(
        np.stack([signed_distances(points, P) for P in obstacles.polytopes], axis=1), axis=1
    )
    refined[index[:, 0], index[:, 1]] = np.maximum(
        refined[index[:, 0], index[:, 1]], exact - np.asarray(radii, float)[index[:, 1]]
    )
    return refined
