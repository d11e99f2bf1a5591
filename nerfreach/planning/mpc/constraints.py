"""The MPC's constraint data: arena rows, obstacle rows with tubes and culling (DESIGN §6).

Everything here is data for the QP of ``nerfreach.planning.qp.program``, computed once per
problem from the geometry and the error sets, plus the per-tick choice of rows:

* ``tube_support_function``: ρ of the error tube over each segment, the last one enlarged by
  the hold's envelope (so that the hold at the rest point stays clear);
* ``arena_rows``: ``a^T p_k <= b_Ω(a) − h_S(a) − ρ_tube(a) − ε(a)`` for each arena facet a
  (both adjacent segments' tubes);
* ``ObstacleRows``: the C-space obstacles ``C_i = O_i ⊕ (−S)``, inflated per segment, the
  culling of obstacles the horizon cannot reach, and each tick's separating facets
  (``nerfreach.planning.mpc.separation``) as ``TickRows``.

Soundness (continuous time, true trajectory with errors in E): ``b_jk = b_j + ρ_tube_k(−a_j)``
where ``tube_k ⊇ ∪_{t∈[t_k,t_{k+1}]} Π E(t)``; both endpoints of a segment in the half-space
``a_j^T p >= b_jk + ε_j`` imply the chord is; the nominal path deviates from the chord by at
most ``|u_i| h²/8 <= (u_max − w_max) h²/8`` per axis, hence by at most ``ε_j`` in ``a_j^T p``;
the true position is the nominal one plus ``e ∈ tube_k``, which lowers ``a_j^T p`` by at most
``ρ_tube_k(−a_j)``. So ``a_j^T p(t) >= b_j``: the body ``p(t) + S`` does not overlap ``O_i`` on
the whole segment. The arena rows use the same argument with both adjacent tubes. An
obstacle is culled (its rows get ``−inf`` lower bounds) when one of its facets separates the
whole box ``p_0 ± v N h`` that the nominal path can reach, ``v = max(|v̂_0|∞, v_max)`` (the QP
bounds v_1..v_{N−1} by v_max; the measured v̂_0 may exceed it, and the speed along a segment
lies between its end speeds), with ``cull_margin`` to spare (0 is safe).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import (
    Polytope,
    cspace_obstacle,
    normalized_halfspaces,
    pontryagin_difference,
)
from nerfreach.planning.mpc.separation import (
    InflatedObstacles,
    SeparatingFacets,
    inflate_obstacles,
    select_separating_facets,
)
from nerfreach.planning.settings import MpcSettings
from nerfreach.reach import ErrorSets

__all__ = [
    "ObstacleRows",
    "TickRows",
    "TubeSupport",
    "arena_rows",
    "checked_error_sets",
    "row_margins",
    "tube_support_function",
    "unit_halfspaces",
]

TubeSupport = Callable[[np.ndarray], np.ndarray]
"""``directions (k, 3) -> (N, k)``: the support of the error tube over each segment."""


def unit_halfspaces(polytope: Polytope, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` of a 3-D ``Polytope`` with unit rows; a one-line error naming ``name`` for
    anything else."""
    if not isinstance(polytope, Polytope):
        raise NerfreachError(
            f"{name}: expected a nerfreach.geometry.Polytope, got {type(polytope).__name__}"
        )
    if polytope.dim != 3:
        raise NerfreachError(f"{name}: expected a 3-D polytope, got dimension {polytope.dim}")
    return normalized_halfspaces(polytope.A, polytope.b, f"{name}.b")


def row_margins(settings: MpcSettings) -> Callable[[np.ndarray], np.ndarray]:
    """``normals (..., 3) -> ε = ||a||_1 · chord_deviation`` at the settings'
    ``chord_deviation`` (the exact bound of ``separation.chord_margins``, or
    ``separation_margin``; a settings subclass may change it, as the no-tube ablation does)."""
    deviation = float(settings.chord_deviation)
    return lambda normals: np.abs(np.asarray(normals, dtype=float)).sum(axis=-1) * deviation


def tube_support_function(
    error_sets: ErrorSets, horizon: int, hold_box: np.ndarray | None
) -> TubeSupport:
    """ρ of the error tube over each segment ``[t_k, t_{k+1}]``; with ``hold_box`` (the
    hold's per-axis position envelope) the last segment's value is at least the box's."""

    def tube_support(directions: np.ndarray) -> np.ndarray:
        directions = np.asarray(directions, dtype=float)
        values = np.asarray(error_sets.position_tube_support(directions), dtype=float)
        values = values.reshape(horizon, len(directions)).copy()
        if hold_box is not None:
            # Last segment: also the hold's envelope around the rest point (a box).
            values[-1] = np.maximum(values[-1], np.abs(directions) @ hold_box)
        return values

    return tube_support


def arena_rows(
    arena: Polytope,
    body: Polytope,
    tube_support: TubeSupport,
    margins: Callable[[np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """``(A, limits)``: ``A p_k <= limits[k]`` (k = 0..N, untightened) keeps the body, with the
    tubes of both adjacent segments and the chord margin, inside the arena: the rows of
    Ω ⊖ S (``geometry.pontryagin_difference``) moved in by the tube and the margin."""
    unit_halfspaces(arena, "arena")
    unit_halfspaces(body, "body")
    free_A, free_b = unit_halfspaces(pontryagin_difference(arena, body), "arena ⊖ body")
    tube = tube_support(free_A)  # (N, F_arena)
    adjacent = np.vstack([tube[:1], np.maximum(tube[:-1], tube[1:]), tube[-1:]])
    limits = (free_b - margins(free_A))[None, :] - adjacent
    return free_A, limits


@dataclass(frozen=True)
class TickRows:
    """One tick's separation rows: the plan must keep ``a_rk^T p_k >= offset_rk`` and
    ``a_rk^T p_{k+1} >= offset_rk`` for every segment k and active row r.

    Attributes:
        normals: ``(N, R, 3)`` unit a (zero where inactive).
        offsets: ``(N, R)`` untightened offsets (``−inf`` where inactive).
        keys: ``(N, R)`` int identity of each imposed row (the facet index, or the region's
            row), −1 where inactive: a dual is carried to the next tick only where the same
            key is imposed again.
    """

    normals: np.ndarray
    offsets: np.ndarray
    keys: np.ndarray

    @property
    def active(self) -> np.ndarray:
        """``(N, R)`` bool: the rows imposed."""
        return self.keys >= 0

    def coefficients(self) -> np.ndarray:
        """The coefficients in the separation pattern's ``(r, k, s, d)`` order."""
        N, R = self.keys.shape
        return np.broadcast_to(self.normals.transpose(1, 0, 2)[:, :, None, :], (R, N, 2, 3)).ravel()

    def lower_bounds(self, tightening: float) -> np.ndarray:
        """Lower bounds per row (``2(rN + k) + s`` order), tightened; ``−inf`` if inactive."""
        lower = np.repeat(self.offsets.T, 2, axis=1) + tightening
        lower[~np.repeat(self.active.T, 2, axis=1)] = -np.inf
        return lower.ravel()

    def worst_slack(self, positions: np.ndarray) -> float:
        """``min`` over active rows of ``min(a^T p_k, a^T p_{k+1}) − offset`` (inf if none)."""
        if not self.active.any():
            return float("inf")
        # heights[k, r, s] = a_kr^T p_{k+s}: both ends of every segment, one batched product.
        ends = np.stack((positions[:-1], positions[1:]), axis=2)  # (N, 3, 2)
        heights = np.matmul(self.normals, ends)  # (N, R, 2)
        slack = np.minimum(heights[..., 0], heights[..., 1]) - self.offsets
        return float(slack[self.active].min())


class ObstacleRows:
    """The obstacle rows of mode "facets": C-space obstacles, inflated, culled, selected.

    Args:
        obstacles: O_i, world-frame polytopes.
        body: S.
        settings: the MPC settings (horizon, speed bound, cull margin).
        tube_support: the segments' tube support (``tube_support_function``).
        margins: the chord margin per normal (``row_margins``).
    """

    def __init__(
        self,
        obstacles: Sequence[Polytope],
        body: Polytope,
        settings: MpcSettings,
        tube_support: TubeSupport,
        margins: Callable[[np.ndarray], np.ndarray],
    ) -> None:
        obstacles = list(obstacles)
        for i, obstacle in enumerate(obstacles):
            unit_halfspaces(obstacle, f"obstacles[{i}]")
        self._settings = settings
        self.cspace = [cspace_obstacle(obstacle, body) for obstacle in obstacles]
        halfspaces = [(np.asarray(c.A), np.asarray(c.b)) for c in self.cspace]
        self.inflated: InflatedObstacles = inflate_obstacles(
            halfspaces, settings.horizon, tube_support, margins
        )
        self.num_obstacles = len(obstacles)
        # Culling: a^T p_0 > max_k offset + ||a||_1 v N h + margin (v: see the module docs).
        self._l1 = np.abs(self.inflated.normals).sum(axis=2)  # (M, F)
        if self.num_obstacles:
            self._cull_base = self.inflated.offsets.max(axis=0) + settings.cull_margin
        else:
            self._cull_base = np.zeros((0, 1))

    def active(self, position: np.ndarray, speed: float | None = None) -> np.ndarray:
        """``(M,)`` bool: False for obstacles that the horizon cannot reach from ``position``
        with per-axis speeds up to ``max(speed, v_max)`` (``speed``: ``|v̂_0|∞``)."""
        if self.num_obstacles == 0:
            return np.zeros(0, dtype=bool)
        s = self._settings
        reach = max(s.max_speed, 0.0 if speed is None else float(speed)) * s.duration
        heights = self.inflated.normals @ np.asarray(position, dtype=float)
        return ~np.any(heights > self._cull_base + self._l1 * reach, axis=1)

    def tick_rows(
        self, reference: np.ndarray, active: np.ndarray
    ) -> tuple[TickRows, SeparatingFacets]:
        """The separating facets for the reference path ``(N+1, 3)`` as ``TickRows`` (culled
        obstacles inactive), and the selection itself."""
        selection = select_separating_facets(self.inflated, reference)
        keys = np.where(active[None, :], selection.indices, -1)
        normals = selection.normals
        offsets = selection.offsets
        return TickRows(normals, offsets, keys), selection

    def start_violations(self, position: np.ndarray) -> list[str]:
        """``obstacles[i] (by d m)`` for each obstacle whose step-0 rows ``position`` violates
        under every facet."""
        problems = []
        if self.num_obstacles:
            heights = self.inflated.normals @ position - self.inflated.offsets[0]
            best = heights.max(axis=1)
            for i in np.flatnonzero(best < 0):
                problems.append(f"obstacles[{i}] (by {-best[i]:.4g} m)")
        return problems


def checked_error_sets(settings: MpcSettings, error_sets: ErrorSets | None) -> ErrorSets:
    """The error sets of an MPC (the settings' boxes for None), checked against the
    settings: times k·h for k = 0..N, and W within the settings' actuation error."""
    N, h = settings.horizon, settings.time_step
    if error_sets is None:
        error_sets = settings.default_error_sets()
    if not isinstance(error_sets, ErrorSets):
        raise NerfreachError(
            f"error_sets: expected a nerfreach.reach.ErrorSets or None, "
            f"got {type(error_sets).__name__}"
        )
    times = np.asarray(error_sets.times, dtype=float)
    if times.shape != (N + 1,) or not np.allclose(times, h * np.arange(N + 1), atol=1e-9):
        raise NerfreachError(
            f"error_sets: expected times k*{h} for k = 0..{N}, got {times.shape} samples"
        )
    W = error_sets.actuation_error
    w_max = float(np.max(np.maximum(np.abs(W.lower), np.abs(W.upper))))
    if w_max > settings.actuation_error + 1e-12:
        raise NerfreachError(
            f"error_sets: the actuation error box W reaches |w| = {w_max:.4g}, more than "
            f"MpcSettings.actuation_error = {settings.actuation_error} that the nominal "
            "inputs leave room for (U ⊖ W)"
        )
    return error_sets
