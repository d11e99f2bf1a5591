"""Outer simplification of a hull under a facet budget (DESIGN §5, "Facet budget").

The result contains every input point and has at most ``max_facets`` facets. Every facet
is a supporting plane of the points (its offset is their support value), so the result is
the tightest polytope with those normals.

Default algorithm (greedy cutting): start from a bounded template of supporting planes
(a principal-axes box, or a simplex when the budget is below 2n), then repeatedly add the
hull facets that cut deepest into the current polytope (for each violating vertex, the hull
facet it violates most; the deepest few of these per round) until the budget is spent or
the hull is reached. Rows that become redundant are dropped, which frees budget. Each round
is one half-space intersection of at most K planes plus a (vertices x hull facets) product.
With ``directions`` given, the template ``{x : d . x <= h(d)}`` on them is returned instead.

Note: Drake's ``HPolyhedron.SimplifyByIncrementalFaceTranslation`` solves a different
problem (an *inner* approximation that contains given points), so it is not used here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry.hull import UnboundedError, halfspace_vertices
from nerfreach.geometry.polytope import (
    Polytope,
    _from_halfspaces_with_interior,
    _hull_of,
    as_float_array,
    normalized_halfspaces,
)

# Each greedy round adds (remaining budget) / BATCH_DIVISOR cuts.
BATCH_DIVISOR = 3


@dataclass(frozen=True)
class SimplifiedPolytope:
    """An outer approximation and how much volume it adds.

    Attributes:
        polytope: the simplified polytope (contains every input point).
        volume_excess: ``volume(polytope) / volume(hull of the points) - 1`` (>= 0).
    """

    polytope: Polytope
    volume_excess: float


def _template_directions(points: np.ndarray, max_facets: int) -> np.ndarray:
    """A bounded starting set: the principal-axes box (2n rows) or a simplex (n + 1 rows)."""
    dim = points.shape[1]
    centred = points - points.mean(axis=0)
    _, _, principal_axes = np.linalg.svd(centred, full_matrices=False)
    if max_facets >= 2 * dim:
        return np.vstack([principal_axes, -principal_axes])
    # Outward normals of a regular simplex centred at the origin, in the principal frame.
    vertices = np.eye(dim + 1) - 1.0 / (dim + 1)
    basis = np.linalg.svd(vertices, full_matrices=False)[2][:dim]  # orthonormal in R^(n+1)
    simplex_points = vertices @ basis.T  # (n + 1, n), centred at 0
    normals = -simplex_points / np.linalg.norm(simplex_points, axis=1, keepdims=True)
    return normals @ principal_axes


def simplify(
    points_or_polytope: Any, max_facets: int, directions: Any = None
) -> SimplifiedPolytope:
    """An outer polytope with at most ``max_facets`` facets containing every input point.

    Args:
        points_or_polytope: a (k, n) point cloud or a :class:`Polytope` (its vertices).
        max_facets: the facet budget K (>= n + 1; 4 in 3-D).
        directions: optional (k, n) facet normals to use instead of the greedy choice
            (k <= K; they must positively span R^n).

    Returns:
        the simplified polytope and its volume excess over the exact hull.

    Raises:
        NerfreachError: naming ``max_facets`` (too small, not an integer), ``directions``
            (too many, not bounding) or the points (see :meth:`Polytope.from_points`).
    """
    if isinstance(points_or_polytope, Polytope):
        hull = points_or_polytope
        points = hull.vertices
    else:
        points = as_float_array(points_or_polytope, "points_or_polytope", (None, None))
        hull = _hull_of(points, "points_or_polytope")
    dim = hull.dim
    if isinstance(max_facets, bool) or not isinstance(max_facets, (int, np.integer)):
        raise NerfreachError(f"max_facets must be an integer, got {max_facets!r}")
    max_facets = int(max_facets)
    if max_facets < dim + 1:
        raise NerfreachError(
            f"max_facets must be at least {dim + 1} in {dim}-D (a simplex), got {max_facets}"
        )
    hull_volume = hull.volume()
    interior = hull.center()

    if directions is not None:
        directions = as_float_array(directions, "directions", (None, dim))
        if directions.shape[0] > max_facets:
            raise NerfreachError(
                f"directions has {directions.shape[0]} rows, more than max_facets={max_facets}"
            )
        if np.any(np.linalg.norm(directions, axis=1) <= 1e-12):
            raise NerfreachError("directions must not contain zero vectors")
        directions, offsets = normalized_halfspaces(
            directions, np.max(directions @ points.T, axis=1), "directions"
        )
        result = _from_halfspaces_with_interior(directions, offsets, interior, "directions")
        return SimplifiedPolytope(result, result.volume() / hull_volume - 1.0)

    if hull.num_facets <= max_facets:
        return SimplifiedPolytope(hull, 0.0)

    vertices = hull.vertices
    candidate_normals = hull.A
    candidate_offsets = hull.b
    size = float(np.max(vertices.max(axis=0) - vertices.min(axis=0)))
    tolerance = 1e-9 * size
    normals = _template_directions(vertices, max_facets)
    offsets = np.max(normals @ vertices.T, axis=1)
    current_vertices, kept = halfspace_vertices(normals, offsets, interior)
    normals, offsets = normals[kept], offsets[kept]
    for _ in range(4 * max_facets + 10):
        remaining = max_facets - normals.shape[0]
        if remaining <= 0:
            break
        violation = current_vertices @ candidate_normals.T - candidate_offsets
        deepest_facet = np.argmax(violation, axis=1)
        depth = violation[np.arange(violation.shape[0]), deepest_facet]
        order = np.argsort(-depth)
        order = order[depth[order] > tolerance]
        if order.size == 0:
            break
        # The deepest cuts, one per violating vertex, several per round (a third of the
        # remaining budget) so that the number of half-space intersections stays small.
        chosen = list(dict.fromkeys(deepest_facet[order].tolist()))
        chosen = chosen[: max(1, remaining // BATCH_DIVISOR)]
        trial_normals = np.vstack([normals, candidate_normals[chosen]])
        trial_offsets = np.concatenate([offsets, candidate_offsets[chosen]])
        try:
            trial_vertices, kept = halfspace_vertices(trial_normals, trial_offsets, interior)
        except UnboundedError:  # cannot happen: adding rows keeps it bounded
            break
        normals, offsets = trial_normals[kept], trial_offsets[kept]
        current_vertices = trial_vertices

    if not isinstance(points_or_polytope, Polytope):
        # Exact containment of every input point, not only the hull's vertices.
        offsets = np.maximum(offsets, np.max(normals @ points.T, axis=1))
    result = _from_halfspaces_with_interior(normals, offsets, interior, "points_or_polytope")
    return SimplifiedPolytope(result, max(result.volume() / hull_volume - 1.0, 0.0))
