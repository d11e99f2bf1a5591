"""The corridor strategy of the MPC (mode "corridor", DESIGN §6b): region rows along σ.

With a corridor (``set_corridor``), segment k keeps to region σ(k) shrunk by its tube and the
chord margin (``nerfreach.planning.mpc.region_rows``). σ is chosen each tick from up to three
references, each tried only when it differs from the earlier ones and they gave no verified
plan: a reference along the route (timed from the state; it lets a plan cross a region too
narrow to rest in, e.g. a window), the previous plan's positions shifted, and the previous
plan's own σ shifted (the one its shifted plan keeps to). The first two are chosen with room
to spare (``ASSIGNMENT_ROOM``); all three are imposed and checked with the same rows. The
goal terms pull toward the carrot, a route point ahead of the progress along the route.

Without regions (no route, or no corridor yet) the ticks impose the facets strategy's rows (a
verified stop rather than an unverified hold), with a status naming the reason.

A plan records its σ and the corridor it indexes (``CorridorRecord``); σ of another corridor
(``corridor_id``, the number of ``set_corridor`` calls) or out of this corridor's range is
never reused.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nerfreach.planning.mpc.carrot import (
    corridor_full_speed_reach,
    corridor_lookahead,
    straight_lookahead,
)
from nerfreach.planning.mpc.facet_strategy import FacetSeparation
from nerfreach.planning.mpc.region_rows import RegionRows
from nerfreach.planning.mpc.strategy import Candidate, RowContext, SeparationTick, TickContext
from nerfreach.planning.settings import MpcSettings

if TYPE_CHECKING:
    from nerfreach.planning.paths.corridor import Corridor

__all__ = [
    "ASSIGNMENT_ROOM",
    "CorridorRecord",
    "CorridorSeparation",
]


ASSIGNMENT_ROOM = 2.0
"""The region assignment σ keeps the reference inside each region shrunk by this many
``constraint_tightening`` more than the QP's rows: a reference point with less room than the
QP's tightening is infeasible for the QP, and σ chosen from it would fail the tick."""


@dataclass(frozen=True)
class CorridorRecord:
    """The regions a plan kept to (mode "corridor").

    Attributes:
        region_indices: ``(N,)`` int, the corridor region σ(k) that segment k keeps to
            (non-decreasing); read-only.
        corridor_id: which corridor σ indexes (the number of ``set_corridor`` calls when σ
            was chosen; a fallback keeps its verified plan's).
    """

    region_indices: np.ndarray
    corridor_id: int

    def __post_init__(self) -> None:
        self.region_indices.flags.writeable = False

    def shifted(self, shift: int) -> CorridorRecord:
        """σ moved by ``shift`` steps (its last region repeated)."""
        sigma = self.region_indices
        step = min(max(int(shift), 0), len(sigma))
        moved = np.concatenate([sigma[step:], np.repeat(sigma[-1:], step)])
        return CorridorRecord(moved, self.corridor_id)


class CorridorSeparation:
    """Region rows along σ, the carrot, and the facets strategy without regions.

    Args:
        facets: the facets strategy (used while no corridor has regions).
        rows: the problem's row context.
        settings: the MPC settings.
    """

    def __init__(self, facets: FacetSeparation, rows: RowContext, settings: MpcSettings) -> None:
        self.facets = facets
        self._context = rows
        self._settings = settings
        self._corridor: Corridor | None = None
        self._corridor_id = 0
        self._status = "no corridor set"
        self._progress = 0.0
        self._lookahead = corridor_lookahead(settings)
        self._longest_lookahead = corridor_full_speed_reach(settings)
        self._region_rows: RegionRows | None = None
        self._assignment_rows: RegionRows | None = None

    @property
    def corridor(self) -> Corridor | None:
        """The corridor in use (None before ``set_corridor``)."""
        return self._corridor

    @property
    def corridor_id(self) -> int:
        """The number of ``set_corridor`` calls (``CorridorRecord.corridor_id``)."""
        return self._corridor_id

    @property
    def region_rows(self) -> RegionRows | None:
        """The corridor's shrunk region rows (None without a usable corridor)."""
        return self._region_rows

    @property
    def route_progress(self) -> float:
        """The progress along the route (arc length, m; only moves forward)."""
        return self._progress

    def set_corridor(self, corridor: Corridor | None) -> None:
        """The regions that the plans keep to from the next tick on (see the module
        docstring); σ starts afresh from the latest region that holds the start."""
        self._corridor = corridor
        self._corridor_id += 1
        self._progress = 0.0
        regions = () if corridor is None else tuple(corridor.regions)
        if not regions:
            self._region_rows = self._assignment_rows = None
            self._status = (
                "no corridor set" if corridor is None else f"no corridor ({corridor.status})"
            )
            return
        context = self._context
        self._region_rows = RegionRows(
            regions, context.horizon, context.tube_support, context.margins
        )
        room = ASSIGNMENT_ROOM * self._settings.constraint_tightening
        margins = context.margins
        self._assignment_rows = RegionRows(
            regions,
            context.horizon,
            context.tube_support,
            lambda normals: np.asarray(margins(normals), dtype=float) + room,
            num_rows=self._region_rows.num_rows,
        )
        self._status = f"corridor {corridor.status}" if corridor is not None else ""

    def tick(self, context: TickContext) -> SeparationTick:
        """Up to three assignments σ (the module docstring), or the facets strategy's rows
        without regions."""
        rows = self._region_rows
        if rows is None:
            inner = self.facets.tick(context)
            note = f"corridor mode: {self._status}, facet rows; "
            return SeparationTick(inner.candidates, None, note + inner.note)
        state = context.state
        target = self.carrot(state[:3])
        first = self._first_region(context)
        assign = (self._assignment_rows or rows).assign
        assignments = [assign(self.route_reference(state), first)]
        for sigma in (assign(context.reference, first), self._shifted_sigma(context)):
            if sigma is not None and not any(np.array_equal(sigma, a) for a in assignments):
                assignments.append(sigma)
        candidates = [
            Candidate(
                functools.partial(rows.tick_rows, sigma),
                CorridorRecord(sigma, self._corridor_id),
                "corridor",
                True,
            )
            for sigma in assignments
        ]
        return SeparationTick(candidates, target)

    def start_violations(self, position: np.ndarray) -> list[str]:
        """The corridor's (no region holds the position), or the facets' without regions."""
        if self._region_rows is None:
            return self.facets.start_violations(position)
        return self._region_rows.start_violations(position)

    # ----------------------------------------------------------------- σ of the previous plan

    def _previous_sigma(self, context: TickContext) -> np.ndarray | None:
        """The previous plan's σ; None without one, or when it indexes another corridor
        (e.g. a fallback after a new corridor keeps the old corridor's σ) or regions this
        corridor lacks."""
        rows = self._region_rows
        record = getattr(context.previous, "separation", None)
        if rows is None or not isinstance(record, CorridorRecord) or context.shift < 0:
            return None
        sigma = np.asarray(record.region_indices, dtype=int)
        if record.corridor_id != self._corridor_id:
            return None
        if sigma.min() < 0 or sigma.max() >= rows.num_regions:
            return None
        return sigma

    def _shifted_sigma(self, context: TickContext) -> np.ndarray | None:
        """The previous plan's σ moved to now (its last region repeated), as its shifted
        plan keeps to it; None as for ``_previous_sigma`` or past its horizon."""
        sigma = self._previous_sigma(context)
        if sigma is None or context.shift >= self._context.horizon:
            return None
        shift = context.shift
        return np.concatenate([sigma[shift:], np.repeat(sigma[-1:], shift)])

    def _first_region(self, context: TickContext) -> int | None:
        """The previous plan's region at the current step (None as for ``_previous_sigma``)."""
        sigma = self._previous_sigma(context)
        if sigma is None:
            return None
        return int(sigma[min(context.shift, self._context.horizon - 1)])

    # ----------------------------------------------------------------- the route

    def carrot(self, position: np.ndarray) -> np.ndarray | None:
        """The corridor's target: the route point a lookahead beyond the progress along the
        route (which only moves forward), within the part the regions cover; None (the goal
        set) once the rest of a fully covered route is within the lookahead."""
        corridor = self._corridor
        if corridor is None or len(corridor.route.waypoints) == 0:
            return None
        route = corridor.route
        self._progress = max(self._progress, float(route.project(position)))
        length = float(route.length())
        covered = length if corridor.ok else min(float(corridor.covered_arc), length)
        lookahead = straight_lookahead(
            route, self._progress, covered, self._lookahead, self._longest_lookahead
        )
        if corridor.ok and length - self._progress <= lookahead:
            return None
        return np.asarray(route.point_at(min(self._progress + lookahead, covered)))

    def route_reference(self, state: np.ndarray) -> np.ndarray:
        """Reference positions ``(N+1, 3)`` along the route from the current progress: a
        speed profile along the route (from the state's speed along it, at half the nominal
        acceleration, up to ``max_speed``, braking to rest within the horizon and before the
        end of the covered route), for the region assignment."""
        corridor = self._corridor
        s = self._settings
        N, h = s.horizon, s.time_step
        positions = np.repeat(state[None, :3], N + 1, axis=0)
        if corridor is None or len(corridor.route.waypoints) < 2:
            return positions
        route = corridor.route
        length = float(route.length())
        end = length if corridor.ok else min(float(corridor.covered_arc), length)
        arc = self._progress
        here, ahead_point = route.point_at(np.array([arc, min(arc + 0.05, length)]))
        ahead = ahead_point - here
        norm = float(np.linalg.norm(ahead))
        speed = max(0.0, float(state[3:] @ ahead) / norm) if norm > 0 else 0.0
        arcs = _arc_profile(
            arc, min(speed, s.max_speed), end, 0.5 * s.nominal_acceleration, s.max_speed, N, h
        )
        positions[1:] = route.point_at(arcs)
        # The robot may be off the route (it cuts corners, or a new corridor starts beside it):
        # the reference starts at its position and joins the route over the first half of
        # the horizon, so that segment 0's regions are those around the robot.
        offset = state[:3] - here
        fade = np.clip(1.0 - np.arange(1, N + 1) / (0.5 * N), 0.0, 1.0)
        positions[1:] += fade[:, None] * offset
        return positions


def _arc_profile(
    arc: float, speed: float, end: float, accel: float, top: float, steps: int, h: float
) -> np.ndarray:
    """Arc lengths ``(steps,)`` after each step of a speed profile from ``(arc, speed)``:
    accelerate at ``accel`` up to ``top``, or brake once the stop distance reaches ``end`` or
    the stop time the horizon's end (trapezoidal integration, clipped at ``end``)."""
    arcs = np.empty(steps)
    for k in range(steps):
        remaining, time_left = end - arc, (steps - k) * h
        if speed * speed / (2 * accel) >= remaining or speed / accel >= time_left - h:
            new_speed = max(speed - accel * h, 0.0)
        else:
            new_speed = min(speed + accel * h, top)
        arc = min(arc + 0.5 * h * (speed + new_speed), end)
        speed = new_speed
        arcs[k] = arc
    return arcs
