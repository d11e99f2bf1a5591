"""The facets strategy of the MPC (mode "facets", DESIGN §6): one separating facet per
obstacle and segment.

Per tick: the obstacles that the horizon cannot reach are culled, and for the others the
facet of the inflated C-space obstacle that best separates the reference segment (the
previous plan shifted) is imposed on both ends of the segment
(``nerfreach.planning.mpc.constraints.ObstacleRows``). One candidate a tick; the plan records the
facets chosen (``FacetRecord``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nerfreach.geometry import Polytope
from nerfreach.planning.mpc.constraints import ObstacleRows, unit_halfspaces
from nerfreach.planning.mpc.strategy import Candidate, RowContext, SeparationTick, TickContext
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "FacetRecord",
    "FacetSeparation",
]


def _pad(array: np.ndarray, shift: int) -> np.ndarray:
    """``array`` moved ``shift`` steps along its first axis, its last entry repeated."""
    step = min(max(int(shift), 0), len(array))
    if step == 0:
        return array
    return np.concatenate([array[step:], np.repeat(array[-1:], step, axis=0)], axis=0)


@dataclass(frozen=True)
class FacetRecord:
    """The facets a plan kept to (mode "facets"); arrays read-only.

    Attributes:
        facets: ``(N, M)`` int, the facet of each C-space obstacle imposed for each segment;
            −1 where the obstacle was culled.
        normals: ``(N, M, 3)`` unit normals a of those facets.
        offsets: ``(N, M)`` offsets: the plan satisfies ``a^T p_k >= offset`` and
            ``a^T p_{k+1} >= offset`` (inflated, untightened).
        active: ``(M,)`` bool, False where culled.
    """

    facets: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    active: np.ndarray

    def __post_init__(self) -> None:
        for value in (self.facets, self.normals, self.offsets, self.active):
            value.flags.writeable = False

    def shifted(self, shift: int) -> FacetRecord:
        """The record of the plan shifted by ``shift`` steps (the last step repeated)."""
        return FacetRecord(
            _pad(self.facets, shift),
            _pad(self.normals, shift),
            _pad(self.offsets, shift),
            self.active.copy(),
        )


class FacetSeparation:
    """The separating facets of the obstacles, per tick (see the module docstring).

    Args:
        obstacles: O_i, world-frame polytopes.
        rows: the problem's row context (tube support, chord margins, body).
        settings: the MPC settings (horizon, speed bound, cull margin).
        eager: compute the C-space obstacles and their inflated facets now (False: at the
            first use, for a strategy that needs them only without a corridor).
    """

    def __init__(
        self,
        obstacles: Sequence[Polytope],
        rows: RowContext,
        settings: MpcSettings,
        *,
        eager: bool = True,
    ) -> None:
        self._obstacles = list(obstacles)
        for i, obstacle in enumerate(self._obstacles):
            unit_halfspaces(obstacle, f"obstacles[{i}]")
        self._context = rows
        self._settings = settings
        self._table: ObstacleRows | None = None
        if eager:
            self.table  # noqa: B018 - C_i and their tubes now, not in the first tick

    @property
    def num_obstacles(self) -> int:
        """M."""
        return len(self._obstacles)

    @property
    def table(self) -> ObstacleRows:
        """The obstacle rows (C-space obstacles, inflated, culling), built on first use."""
        if self._table is None:
            context = self._context
            self._table = ObstacleRows(
                self._obstacles,
                context.body,
                self._settings,
                context.tube_support,
                context.margins,
            )
        return self._table

    def active(self, position: np.ndarray, velocity: np.ndarray | None = None) -> np.ndarray:
        """``(M,)`` bool: False for obstacles that the horizon cannot reach from ``position``
        (with the measured ``velocity``, whose per-axis speed may exceed ``max_speed``)."""
        speed = None if velocity is None else float(np.max(np.abs(velocity)))
        return self.table.active(np.asarray(position, dtype=float), speed)

    def tick(self, context: TickContext) -> SeparationTick:
        """One candidate: the best separating facets of the reference, culled obstacles
        inactive."""
        state = context.state
        active = self.active(state[:3], state[3:])
        rows, selection = self.table.tick_rows(context.reference, active)
        record = FacetRecord(rows.keys, selection.normals, selection.offsets, active)
        return SeparationTick([Candidate(lambda: rows, record, "facets", False)])

    def start_violations(self, position: np.ndarray) -> list[str]:
        """``obstacles[i] (by d m)`` for each obstacle whose step-0 rows ``position``
        violates under every facet."""
        return self.table.start_violations(position)
