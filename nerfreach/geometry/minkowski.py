"""Minkowski sums and configuration-space obstacles (DESIGN §6)."""

from __future__ import annotations

from typing import Any

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry.polytope import (
    Polytope,
    _from_halfspaces_with_interior,
    _hull_of,
    as_float_array,
    normalized_halfspaces,
)


def _check_polytope(value: Any, name: str) -> Polytope:
    if not isinstance(value, Polytope):
        raise NerfreachError(f"{name} must be a Polytope, got {type(value).__name__}")
    return value


def _check_same_dimension(P: Polytope, Q: Polytope, names: str) -> None:
    if P.dim != Q.dim:
        raise NerfreachError(f"{names} must have the same dimension, got {P.dim} and {Q.dim}")


def _is_axis_aligned_box(polytope: Polytope) -> bool:
    dim = polytope.dim
    if polytope.num_facets != 2 * dim or polytope.num_vertices != 2**dim:
        return False
    magnitudes = np.abs(polytope.A)
    return bool(
        np.all(np.sum(magnitudes > 1e-12, axis=1) == 1) and np.allclose(magnitudes.max(1), 1)
    )


def _allowed_signs(polytope: Polytope) -> np.ndarray:
    """(k, n, 2): may vertex k's normal cone reach x_axis > 0 / < 0 (``normal_cone_signs``)."""
    return polytope.normal_cone_signs


def _sums_with_box(polytope: Polytope, box: Polytope) -> np.ndarray:
    """The vertex sums p + q that can be vertices of ``polytope ⊕ box`` (a superset).

    p + q is a vertex of the sum only if some direction lies in the interiors of both
    normal cones; the box corner q with signs s has the open orthant s as its cone, so q is
    skipped for p when p's cone cannot reach that orthant (see :func:`_allowed_signs`).
    """
    allowed = _allowed_signs(polytope)
    center = box.vertices.mean(axis=0)
    corner_signs = box.vertices > center  # (8, n) True for the upper side
    # mask[v, c] = all over axes of allowed[v, axis, 0 if upper else 1]
    choose = np.where(corner_signs, 0, 1)  # (c, n)
    dim = polytope.dim
    mask = np.ones((polytope.num_vertices, box.num_vertices), dtype=bool)
    for axis in range(dim):
        mask &= allowed[:, axis, choose[:, axis]]
    vertex_index, corner_index = np.nonzero(mask)
    return polytope.vertices[vertex_index] + box.vertices[corner_index]


def minkowski_sum(P: Polytope, Q: Polytope) -> Polytope:
    """The exact Minkowski sum ``P ⊕ Q = {p + q}``: the hull of the pairwise vertex sums.

    When one operand is an axis-aligned box (a cuboid obstacle), only the vertex sums whose
    normal cones can overlap are formed (a superset of the sum's vertices, so the hull is
    the same), which makes the hull several times faster.
    """
    _check_polytope(P, "P")
    _check_polytope(Q, "Q")
    _check_same_dimension(P, Q, "P and Q")
    if _is_axis_aligned_box(Q) and not _is_axis_aligned_box(P):
        sums = _sums_with_box(P, Q)
    elif _is_axis_aligned_box(P) and not _is_axis_aligned_box(Q):
        sums = _sums_with_box(Q, P)
    else:
        sums = (P.vertices[:, None, :] + Q.vertices[None, :, :]).reshape(-1, P.dim)
    return _hull_of(sums, "P ⊕ Q vertex sums")


def minkowski_sum_support(P: Polytope, Q: Polytope, directions: Any) -> Polytope:
    """The outer approximation ``{x : d . x <= h_P(d) + h_Q(d), d in D}`` of ``P ⊕ Q``.

    It contains the exact sum and touches it in every direction of D (rows normalised).

    Args:
        P, Q: polytopes of the same dimension.
        directions: (k, n) directions that positively span R^n (e.g. ``axis_directions()``).

    Raises:
        NerfreachError: naming ``directions`` when they do not bound a polytope.
    """
    _check_polytope(P, "P")
    _check_polytope(Q, "Q")
    _check_same_dimension(P, Q, "P and Q")
    directions = as_float_array(directions, "directions", (None, P.dim))
    if np.any(np.linalg.norm(directions, axis=1) <= 1e-12):
        raise NerfreachError("directions must not contain zero vectors")
    directions, offsets = normalized_halfspaces(
        directions, P.support(directions) + Q.support(directions), "directions"
    )
    interior = P.center() + Q.center()
    return _from_halfspaces_with_interior(directions, offsets, interior, "directions")


def cspace_obstacle(obstacle: Polytope, body: Polytope) -> Polytope:
    """The configuration-space obstacle ``obstacle ⊕ (−body)``.

    The body (in its own frame, origin at the reference point) placed at position p
    overlaps the obstacle exactly when p lies in the result.
    """
    _check_polytope(obstacle, "obstacle")
    _check_polytope(body, "body")
    _check_same_dimension(obstacle, body, "obstacle and body")
    if _is_axis_aligned_box(obstacle) and not _is_axis_aligned_box(body):
        body.incidence  # noqa: B018 -- computed once on the body, carried to its reflection
    return minkowski_sum(obstacle, body.reflect())


def pontryagin_difference(P: Polytope, Q: Polytope) -> Polytope:
    """``P ⊖ Q = {x : x + Q ⊆ P}``, exactly: ``{x : a_j^T x <= b_j − h_Q(a_j)}`` over P's facets.

    With P the arena Ω and Q the body S this is Ω ⊖ S, the positions of the body's origin at
    which the whole body lies inside the arena. Raises a ``NerfreachError`` when Q does not
    fit inside P (the difference is empty or flat).
    """
    P = _check_polytope(P, "P")
    Q = _check_polytope(Q, "Q")
    _check_same_dimension(P, Q, "P and Q")
    b = np.asarray(P.b, dtype=float) - np.asarray(Q.support(P.A), dtype=float)
    return Polytope.from_halfspaces(P.A, b)
