"""Polytopes: hulls, simplification, Minkowski sums, C-space obstacles, distances.

Bounded convex polytopes carried in both representations (:class:`Polytope`), with Drake's
``HPolyhedron`` / ``VPolytope`` at the boundary and numpy/scipy (qhull, HiGHS) inside.
"""

from nerfreach.geometry.convex_set import ConvexSet
from nerfreach.geometry.directions import axis_directions, fibonacci_directions
from nerfreach.geometry.distance import (
    closest_points,
    distance,
    intersects,
    nearest_point,
    signed_distance,
    signed_distances,
    translated_distance,
)
from nerfreach.geometry.minkowski import (
    cspace_obstacle,
    minkowski_sum,
    minkowski_sum_support,
    pontryagin_difference,
)
from nerfreach.geometry.polytope import (
    Polytope,
    convex_hull,
    load_polytope_json,
    normalized_halfspaces,
    save_polytope_json,
)
from nerfreach.geometry.simplify import SimplifiedPolytope, simplify

__all__ = [
    "ConvexSet",
    "Polytope",
    "SimplifiedPolytope",
    "axis_directions",
    "closest_points",
    "convex_hull",
    "cspace_obstacle",
    "distance",
    "fibonacci_directions",
    "intersects",
    "load_polytope_json",
    "minkowski_sum",
    "minkowski_sum_support",
    "nearest_point",
    "normalized_halfspaces",
    "pontryagin_difference",
    "save_polytope_json",
    "signed_distance",
    "signed_distances",
    "simplify",
    "translated_distance",
]
