"""Separating-facet selection: the per-tick convexification of ``p ∉ C_ik`` (DESIGN §6).

Each obstacle enters the planner as its configuration-space obstacle ``C_i = O_i ⊕ (−S)``
(an H-polytope ``{p : a_j^T p <= b_j}`` with unit rows). For segment ``k`` of the horizon
(time interval ``[t_k, t_{k+1}]``) the obstacle is inflated by the error tube and by the
chord margin, facet by facet::

    offset_kj = b_j + ρ_tube_k(−a_j) + ε_j,     ε_j = ||a_j||_1 · u_nom · h² / 8,

where ``ρ_tube_k`` is the support function of the union of ``Π E(t)`` over ``[t_k, t_{k+1}]``
and ``u_nom = u_max − w_max`` bounds the nominal acceleration per axis. The half-space
``H_kj = {p : a_j^T p >= offset_kj}`` is then safe for the whole segment:

* both endpoints ``p_k, p_{k+1}`` in ``H_kj`` => the chord between them is in ``H_kj``
  (a half-space is convex);
* under a constant nominal acceleration ``u`` the nominal path deviates from the chord by
  ``u t (t − h) / 2``, at most ``|u_i| h² / 8`` per axis, so ``a_j^T p_nom(t)`` is at most
  ``ε_j`` below the chord's value: ``a_j^T p_nom(t) >= b_j + ρ_tube_k(−a_j)``;
* the true position is ``p_nom(t) + e`` with ``e ∈ Π E(t) ⊂ tube_k``, and
  ``a_j^T e >= −ρ_tube_k(−a_j)``, so ``a_j^T p(t) >= b_j``: the true position is outside
  the open interior of ``C_i``, i.e. the robot body ``p(t) + S`` does not overlap ``O_i``.

This module picks, for every obstacle and segment, the facet ``j`` that best separates the
reference segment ``[p̄_k, p̄_{k+1}]`` (the previous plan, shifted): the one that maximizes
the smaller of the two signed distances ``a_j^T p̄ − offset_kj``. All arrays are padded to
the largest facet count so the selection is one vectorized ``argmax``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError

__all__ = [
    "InflatedObstacles",
    "SeparatingFacets",
    "chord_margins",
    "inflate_obstacles",
    "select_separating_facets",
]


def chord_margins(normals: np.ndarray, max_nominal_acceleration: float, time_step: float):
    """Returns ``ε = ||a||_1 u_nom h² / 8`` for each row of ``normals`` (shape ``(..., 3)``).

    This bounds how far below the chord's value ``a^T p`` a constant-acceleration segment
    (``|u_i| <= u_nom``, duration ``h``) can dip: the deviation from the chord is
    ``u t (t − h) / 2``, whose magnitude peaks at ``|u_i| h² / 8`` per axis at ``t = h/2``.
    """
    normals = np.asarray(normals, dtype=float)
    return np.abs(normals).sum(axis=-1) * max_nominal_acceleration * time_step**2 / 8.0


@dataclass(frozen=True)
class InflatedObstacles:
    """The C-space obstacles, their facets padded to a common count, inflated per segment.

    Attributes:
        normals: ``(M, F, 3)`` unit outward facet normals ``a_j`` of each ``C_i``; padded
            rows are zero.
        offsets: ``(N, M, F)`` inflated offsets ``b_j + ρ_tube_k(−a_j) + ε_j``; padded
            entries are ``+inf`` (never selected).
        base_offsets: ``(M, F)`` the uninflated ``b_j`` (padded ``+inf``).
        facet_counts: ``(M,)`` number of real facets of each obstacle.
    """

    normals: np.ndarray
    offsets: np.ndarray
    base_offsets: np.ndarray
    facet_counts: np.ndarray

    @property
    def num_obstacles(self) -> int:
        """Number of obstacles ``M``."""
        return int(self.normals.shape[0])

    @property
    def num_segments(self) -> int:
        """Number of horizon segments ``N``."""
        return int(self.offsets.shape[0])


def inflate_obstacles(
    halfspaces: list[tuple[np.ndarray, np.ndarray]],
    num_segments: int,
    tube_support,
    margins,
) -> InflatedObstacles:
    """Pads and inflates C-space obstacles given as half-space lists.

    Args:
        halfspaces: one ``(A, b)`` per obstacle, ``C_i = {p : A p <= b}``; rows are
            normalized here (so signed distances are Euclidean per facet).
        num_segments: horizon length ``N``.
        tube_support: callable ``directions (k, 3) -> (N, k)``, the support of the error
            tube over each segment ``[t_k, t_{k+1}]``; it is called with ``−A`` (the error
            pushes the robot *into* the obstacle along ``−a_j``). ``None`` means no error.
        margins: callable ``normals (k, 3) -> (k,)`` giving the chord margin ``ε_j``.

    Returns:
        The padded, inflated obstacle table.
    """
    num_obstacles = len(halfspaces)
    max_facets = max((len(b) for _, b in halfspaces), default=1)
    normals = np.zeros((num_obstacles, max_facets, 3))
    base = np.full((num_obstacles, max_facets), np.inf)
    offsets = np.full((num_segments, num_obstacles, max_facets), np.inf)
    counts = np.zeros(num_obstacles, dtype=int)
    for i, (A, b) in enumerate(halfspaces):
        A = np.asarray(A, dtype=float)
        b = np.asarray(b, dtype=float)
        if A.ndim != 2 or A.shape[1] != 3 or b.shape != (A.shape[0],) or A.shape[0] == 0:
            raise NerfreachError(f"obstacles[{i}]: expected a 3-D H-polytope, got A {A.shape}")
        norms = np.linalg.norm(A, axis=1)
        if np.any(norms <= 1e-12):
            raise NerfreachError(f"obstacles[{i}]: facet normal of zero length")
        A = A / norms[:, None]
        b = b / norms
        m = len(b)
        counts[i] = m
        normals[i, :m] = A
        base[i, :m] = b
        if tube_support is None:
            tube = np.zeros((num_segments, m))
        else:
            tube = np.asarray(tube_support(-A), dtype=float).reshape(num_segments, m)
        offsets[:, i, :m] = b[None, :] + tube + np.asarray(margins(A))[None, :]
    return InflatedObstacles(normals, offsets, base, counts)


@dataclass(frozen=True)
class SeparatingFacets:
    """The facet chosen for every segment and obstacle, and its clearance on the reference.

    Attributes:
        indices: ``(N, M)`` int, the chosen facet of obstacle ``i`` for segment ``k``.
        clearances: ``(N, M)``: ``min(a^T p̄_k, a^T p̄_{k+1}) − offset`` for the chosen facet
            (negative where the reference segment violates even the best facet).
        normals: ``(N, M, 3)`` the chosen ``a_j``.
        offsets: ``(N, M)`` the chosen inflated offsets.
    """

    indices: np.ndarray
    clearances: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray


def select_separating_facets(
    obstacles: InflatedObstacles, reference_positions: np.ndarray
) -> SeparatingFacets:
    """For each segment and obstacle, the facet maximizing the smaller endpoint clearance.

    Args:
        obstacles: the padded, inflated C-space obstacles.
        reference_positions: ``(N+1, 3)`` reference path ``p̄_0 .. p̄_N``.

    Returns:
        The selection (ties go to the lowest facet index, as ``np.argmax`` does).
    """
    path = np.asarray(reference_positions, dtype=float)
    N = obstacles.num_segments
    if path.shape != (N + 1, 3):
        raise NerfreachError(f"reference_positions: expected shape ({N + 1}, 3), got {path.shape}")
    M, F = obstacles.normals.shape[:2]
    # heights[k, i, j] = a_ij^T p̄_k, all obstacles and facets in one product.
    heights = (path @ obstacles.normals.reshape(M * F, 3).T).reshape(N + 1, M, F)
    lower = np.minimum(heights[:-1], heights[1:])
    lower -= obstacles.offsets  # (N, M, F)
    indices = np.argmax(lower, axis=2)
    flat = np.arange(N * M) * F + indices.ravel()  # (k, i) -> entry (k, i, indices[k, i])
    clearances = lower.reshape(-1)[flat].reshape(N, M)
    normals = obstacles.normals.reshape(M * F, 3)[(np.arange(M) * F)[None, :] + indices]
    offsets = obstacles.offsets.reshape(-1)[flat].reshape(N, M)
    return SeparatingFacets(indices, clearances, normals, offsets)
