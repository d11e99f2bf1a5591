"""Distances between polytopes: ``coal`` (the maintained successor of hpp-fcl) in 3-D.

``distance(P, Q) = min ||x - y||, x in P, y in Q`` is the norm of the point of the
Minkowski difference ``P - Q`` nearest the origin. In 3-D it comes from coal's GJK on
``coal.Convex`` hulls of the vertices (built once per polytope and cached), with the
translation of a moving body passed as a ``coal.Transform3s`` (:func:`translated_distance`,
what the clearance check and planners call: no new polytope per pose). coal answers in about
a microsecond, against about 200 for the hand-written GJK below (``benchmarks/
bench_geometry.py`` prints both, and an exact QP, on the same pairs); both agree with the QP.

The hand-written GJK (Gilbert, Johnson, Keerthi 1988) stays for what coal does not do: other
dimensions than 3 (coal is 3-D), and a common point of two overlapping polytopes (coal's
witness points there are those of the penetration depth). It grows and shrinks a simplex of
at most n + 1 difference points; for polytopes it terminates with the exact answer (the gap
between its upper bound ``||v||`` and lower bound ``v . w / ||v||`` is below 1e-12 of the
distance). The simplex sub-problem is solved by enumerating its faces in plain floats.
"""

from __future__ import annotations

import itertools
import math
import weakref
from functools import cache
from typing import Any

import coal
import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry.polytope import Polytope, as_float_array

# GJK stops when (upper - lower) <= RELATIVE_GAP * upper, or the distance is below
# ZERO_DISTANCE * (size of the sets): touching or overlapping.
RELATIVE_GAP = 1e-12
ZERO_DISTANCE = 1e-12
MAX_ITERATIONS = 500


@cache
def _subsets_with_last(size: int) -> tuple[tuple[int, ...], ...]:
    """The subsets of range(size) that contain size - 1 (last element first), largest first."""
    subsets = []
    for length in range(size - 1, -1, -1):
        for others in itertools.combinations(range(size - 1), length):
            subsets.append((size - 1, *others))
    return tuple(subsets)


def _solve_small(matrix: list[list[float]], rhs: list[float]) -> list[float] | None:
    """Solves a 1x1, 2x2 or 3x3 (or larger) system; None when (nearly) singular."""
    size = len(rhs)
    if size == 1:
        a = matrix[0][0]
        return None if a <= 1e-300 else [rhs[0] / a]
    if size == 2:
        (a, b), (c, d) = matrix
        det = a * d - b * c
        if det <= 1e-13 * (abs(a * d) + abs(b * c)):
            return None
        return [(rhs[0] * d - b * rhs[1]) / det, (a * rhs[1] - c * rhs[0]) / det]
    if size == 3:
        (a, b, c), (d, e, f), (g, h, i) = matrix
        cofactor0 = e * i - f * h
        cofactor1 = f * g - d * i
        cofactor2 = d * h - e * g
        det = a * cofactor0 + b * cofactor1 + c * cofactor2
        magnitude = abs(a * cofactor0) + abs(b * cofactor1) + abs(c * cofactor2)
        if det <= 1e-13 * magnitude or det == 0.0:
            return None
        r0, r1, r2 = rhs
        x0 = r0 * cofactor0 + b * (f * r2 - r1 * i) + c * (r1 * h - e * r2)
        x1 = a * (r1 * i - f * r2) + r0 * cofactor1 + c * (d * r2 - r1 * g)
        x2 = a * (e * r2 - r1 * h) + b * (r1 * g - d * r2) + r0 * cofactor2
        return [x0 / det, x1 / det, x2 / det]
    solution = np.linalg.lstsq(np.array(matrix), np.array(rhs), rcond=1e-13)
    if solution[2] < size:
        return None
    return solution[0].tolist()


def _is_flat(simplex: list[list[float]], tolerance: float = 1e-9) -> bool:
    """Whether ``dim + 1`` points span less than the whole space (relative volume)."""
    points = np.array(simplex)
    edges = points[1:] - points[0]
    lengths = np.linalg.norm(edges, axis=1)
    if lengths.min() == 0.0:
        return True
    return abs(float(np.linalg.det(edges))) <= tolerance * float(np.prod(lengths))


def _nearest_on_proper_faces(
    gram: list[list[float]], dim: int
) -> tuple[list[int], list[float], float]:
    """Nearest point to the origin over the faces of at most ``dim`` points of a simplex.

    Used when a full simplex of ``dim + 1`` points is degenerate (nearly flat): its affine
    hull is then a hyperplane, not the whole space, and the nearest point lies on one of its
    proper faces (Carathéodory in the hyperplane), which are enumerated here.
    """
    size = len(gram)
    best: tuple[list[int], list[float], float] = ([0], [1.0], gram[0][0])
    for length in range(1, dim + 1):
        for subset in itertools.combinations(range(size), length):
            sub_gram = [[gram[i][j] for j in subset] for i in subset]
            support, weights, squared = _nearest_on_simplex(sub_gram)
            if squared < best[2]:
                best = ([subset[i] for i in support], weights, squared)
    return best


def _nearest_on_simplex(gram: list[list[float]]) -> tuple[list[int], list[float], float]:
    """Nearest point to the origin of the simplex whose Gram matrix is ``gram``.

    The last point is the newest GJK support point, which (in exact arithmetic) belongs to
    the optimal face, so only faces containing it are tried. For each such face the nearest
    point of its affine hull is found; feasible ones (weights >= 0) are points of the
    simplex, and the smallest of them is the answer.

    Returns:
        (indices of the face, their weights, squared distance).
    """
    size = len(gram)
    best_norm = math.inf
    best_subset: tuple[int, ...] = (size - 1,)
    best_weights = [1.0]
    for subset in _subsets_with_last(size):
        base = subset[0]
        g00 = gram[base][base]
        if len(subset) == 1:
            if g00 < best_norm:
                best_norm, best_subset, best_weights = g00, subset, [1.0]
            continue
        others = subset[1:]
        row0 = gram[base]
        matrix = [[gram[i][j] - row0[i] - row0[j] + g00 for j in others] for i in others]
        rhs = [g00 - row0[i] for i in others]
        mu = _solve_small(matrix, rhs)
        if mu is None:
            continue
        weights = [1.0 - sum(mu), *mu]
        if min(weights) < -1e-12:
            continue
        # ||sum w_i s_i||^2 at the affine minimiser equals g00 - mu . rhs.
        norm = g00 - sum(m * r for m, r in zip(mu, rhs, strict=True))
        if norm < best_norm:
            best_norm, best_subset, best_weights = norm, subset, weights
    clipped = [w if w > 0.0 else 0.0 for w in best_weights]
    total = sum(clipped)
    return list(best_subset), [w / total for w in clipped], max(best_norm, 0.0)


def gjk(vertices_p: np.ndarray, vertices_q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Distance and closest points between conv(vertices_p) and conv(vertices_q).

    Args:
        vertices_p: (kp, n) points.
        vertices_q: (kq, n) points.

    Returns:
        (distance, x in P, y in Q) with ``||x - y|| = distance``; for overlapping sets the
        distance is 0 and ``x = y`` (up to round-off) is a common point.
    """
    dim = vertices_p.shape[1]
    # Round-off scales with the coordinates' magnitude.
    scale = max(float(np.abs(vertices_p).max()), float(np.abs(vertices_q).max()), 1e-300)
    zero_distance = ZERO_DISTANCE * scale
    first = (vertices_p[0] - vertices_q[0]).tolist()
    if not any(first):
        first = [1.0] + [0.0] * (dim - 1)
    direction = first
    simplex: list[list[float]] = []
    gram: list[list[float]] = []
    pairs: list[tuple[int, int]] = []
    weights: list[float] = []
    upper_squared = math.inf
    touching = False
    for _ in range(MAX_ITERATIONS):
        towards = np.array(direction)
        index_p = int((vertices_p @ towards).argmin())
        index_q = int((vertices_q @ towards).argmax())
        if (index_p, index_q) in pairs:
            break
        w = (vertices_p[index_p] - vertices_q[index_q]).tolist()
        if simplex:
            v_dot_w = sum(a * c for a, c in zip(direction, w, strict=True))
            if upper_squared - v_dot_w <= RELATIVE_GAP * upper_squared:
                break
        dots = [sum(a * c for a, c in zip(point, w, strict=True)) for point in simplex]
        dots.append(sum(a * a for a in w))
        for row, dot in zip(gram, dots, strict=False):
            row.append(dot)
        gram.append(dots)
        simplex.append(w)
        pairs.append((index_p, index_q))
        support, weights, squared = _nearest_on_simplex(gram)
        if len(support) == dim + 1 and _is_flat(simplex):
            # A flat full simplex (e.g. support points on parallel faces) spans only a
            # hyperplane, so its interior weights do not mean it contains the origin.
            support, weights, squared = _nearest_on_proper_faces(gram, dim)
        if support != list(range(len(simplex))):
            simplex = [simplex[i] for i in support]
            pairs = [pairs[i] for i in support]
            gram = [[gram[i][j] for j in support] for i in support]
        if squared >= upper_squared:
            # No progress (round-off): the current simplex is as good as it gets.
            break
        upper_squared = squared
        if squared <= zero_distance * zero_distance or len(support) == dim + 1:
            touching = True
            break
        direction = [
            sum(weight * point[axis] for weight, point in zip(weights, simplex, strict=True))
            for axis in range(dim)
        ]
    weight_array = np.array(weights)
    x = weight_array @ vertices_p[[pair[0] for pair in pairs]]
    y = weight_array @ vertices_q[[pair[1] for pair in pairs]]
    if touching:
        return 0.0, x, y
    return float(np.linalg.norm(x - y)), x, y


# --- coal --------------------------------------------------------------------------------------

_SHAPES: weakref.WeakKeyDictionary[Polytope, tuple[Any, float]] = weakref.WeakKeyDictionary()
_IDENTITY = coal.Transform3s()
_POINT = coal.Sphere(0.0)


def _request() -> Any:
    request = coal.DistanceRequest()
    # Unsigned: GJK only (about 4x faster than GJK + EPA); overlaps read as distance 0.
    request.enable_signed_distance = False
    request.gjk_tolerance = 1e-12
    return request


_REQUEST = _request()


def _shape_and_scale(P: Polytope) -> tuple[Any, float]:
    entry = _SHAPES.get(P)
    if entry is None:
        points = coal.StdVec_Vec3s()
        vertices = np.asarray(P.vertices, dtype=np.float64)
        for vertex in vertices:
            points.append(vertex)
        entry = (coal.Convex.convexHull(points, False, ""), float(np.abs(vertices).max()))
        _SHAPES[P] = entry
    return entry


def coal_shape(P: Polytope) -> Any:
    """The ``coal.Convex`` hull of a 3-D polytope's vertices (built once, cached per polytope)."""
    return _shape_and_scale(P)[0]


def _transform(offset: np.ndarray | None) -> Any:
    if offset is None:
        return _IDENTITY
    transform = coal.Transform3s()
    transform.setTranslation(offset)
    return transform


def _coal_distance(P: Polytope, Q: Polytope, shift: np.ndarray | None):
    """coal's distance of ``P + shift`` and ``Q`` (3-D): ``(value, result)``; ``value`` is 0
    when they touch or overlap (within 1e-12 of the coordinates' size, as for GJK)."""
    shape_p, scale_p = _shape_and_scale(P)
    shape_q, scale_q = _shape_and_scale(Q)
    result = coal.DistanceResult()
    value = coal.distance(shape_p, _transform(shift), shape_q, _IDENTITY, _REQUEST, result)
    scale = max(scale_p, scale_q, 1e-300)
    if shift is not None:
        scale += float(np.abs(shift).max())
    return (float(value) if value > ZERO_DISTANCE * scale else 0.0), result


def translated_distance(
    P: Polytope, Q: Polytope, offset: Any = None, common_point: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Distance and closest points of ``P + offset`` and ``Q``, without building ``P + offset``.

    3-D: coal (``P``'s and ``Q``'s hulls are cached, the offset is a transform); other
    dimensions, and a common point when the sets overlap: the hand-written GJK.

    Args:
        P: the moving polytope (e.g. a robot body in its own frame).
        Q: the fixed polytope (an obstacle).
        offset: (n,) translation of P, or None.
        common_point: for overlapping sets, find a common point (GJK, slower); with False
            ``x, y`` are then NaN.

    Returns:
        ``(distance, x, y)`` with ``x in P + offset``, ``y in Q``, ``||x - y|| = distance``;
        for overlapping sets the distance is 0 and ``x = y`` is a common point.
    """
    _check_pair(P, Q)
    shift = None if offset is None else as_float_array(offset, "offset", (P.dim,))
    if P.dim == 3:
        value, result = _coal_distance(P, Q, shift)
        if value > 0.0:
            return value, result.getNearestPoint1().copy(), result.getNearestPoint2().copy()
        if not common_point:
            unknown = np.full(3, np.nan)
            return 0.0, unknown, unknown.copy()
    vertices = P.vertices if shift is None else P.vertices + shift
    return gjk(vertices, Q.vertices)


def _check_pair(P: Any, Q: Any) -> None:
    if not isinstance(P, Polytope):
        raise NerfreachError(f"P must be a Polytope, got {type(P).__name__}")
    if not isinstance(Q, Polytope):
        raise NerfreachError(f"Q must be a Polytope, got {type(Q).__name__}")
    if P.dim != Q.dim:
        raise NerfreachError(f"P and Q must have the same dimension, got {P.dim} and {Q.dim}")


def distance(P: Polytope, Q: Polytope) -> float:
    """The Euclidean distance ``min ||x - y||`` over x in P, y in Q (0 if they intersect)."""
    _check_pair(P, Q)
    if P.dim == 3:
        return _coal_distance(P, Q, None)[0]
    return gjk(P.vertices, Q.vertices)[0]


def closest_points(P: Polytope, Q: Polytope) -> tuple[np.ndarray, np.ndarray]:
    """Points ``x in P`` and ``y in Q`` with ``||x - y|| = distance(P, Q)``.

    When the polytopes intersect, ``x`` and ``y`` coincide at a common point.
    """
    _, x, y = translated_distance(P, Q)
    return x, y


def intersects(P: Polytope, Q: Polytope, tol: float = 0.0) -> bool:
    """Whether ``distance(P, Q) <= tol`` (touching counts, within 1e-12 of their size)."""
    _check_pair(P, Q)
    tol = float(tol)
    if not np.isfinite(tol) or tol < 0.0:
        raise NerfreachError(f"tol must be finite and >= 0, got {tol}")
    return distance(P, Q) <= tol


def _point_distance(P: Polytope, point: np.ndarray) -> float:
    """Distance from a point outside P to P (coal in 3-D, GJK otherwise)."""
    if P.dim == 3:
        result = coal.DistanceResult()
        value = coal.distance(coal_shape(P), _IDENTITY, _POINT, _transform(point), _REQUEST, result)
        return max(0.0, float(value))
    return gjk(P.vertices, point[None, :])[0]


def nearest_point(point: Any, P: Polytope) -> np.ndarray:
    """The point of P nearest ``point`` (``point`` itself when it lies in P).

    coal in 3-D (a zero-radius sphere at the point against P's cached hull), GJK otherwise.
    """
    if not isinstance(P, Polytope):
        raise NerfreachError(f"P must be a Polytope, got {type(P).__name__}")
    point = as_float_array(point, "point", (P.dim,))
    if float(np.max(P.A @ point - P.b)) <= 0.0:
        return point.copy()
    if P.dim == 3:
        result = coal.DistanceResult()
        coal.distance(coal_shape(P), _IDENTITY, _POINT, _transform(point), _REQUEST, result)
        return np.asarray(result.getNearestPoint1(), dtype=float).copy()
    return gjk(P.vertices, point[None, :])[1]


def signed_distance(point: Any, P: Polytope) -> float:
    """The signed Euclidean distance from ``point`` to the boundary of P.

    Outside: the distance to P (coal in 3-D, GJK otherwise). Inside: ``max_j (a_j . x - b_j)``,
    minus the distance to the nearest facet plane, which is the exact distance to the
    boundary because the rows are unit and non-redundant.
    """
    if not isinstance(P, Polytope):
        raise NerfreachError(f"P must be a Polytope, got {type(P).__name__}")
    point = as_float_array(point, "point", (P.dim,))
    slack = float(np.max(P.A @ point - P.b))
    if slack <= 0.0:
        return slack
    return _point_distance(P, point)


def signed_distances(points: Any, P: Polytope) -> np.ndarray:
    """:func:`signed_distance` for each row of ``points`` ((k, n) -> (k,))."""
    if not isinstance(P, Polytope):
        raise NerfreachError(f"P must be a Polytope, got {type(P).__name__}")
    points = as_float_array(points, "points", (None, P.dim))
    slack = np.max(points @ P.A.T - P.b, axis=1)
    result = slack.copy()
    for index in np.flatnonzero(slack > 0.0):
        result[index] = _point_distance(P, points[index])
    return result
