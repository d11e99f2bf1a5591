"""How the obstacles enter the MPC's QP: the ``Separation`` protocol (DESIGN §6, §6b).

``MpcProblem`` is one loop over a separation strategy: each tick the strategy gives the
candidate row sets (``SeparationTick``); the loop solves the QP with the first one, checks
the answer exactly, tries the next one if the check fails, and falls back when none passes.
The strategies:

* ``FacetSeparation`` (mode "facets", ``nerfreach.planning.mpc.facet_strategy``): per obstacle
  and segment the separating facet of the inflated C-space obstacle; one candidate;
* ``CorridorSeparation`` (mode "corridor", ``nerfreach.planning.mpc.corridor_strategy``): the
  rows of the corridor's regions along an assignment σ; up to three candidates;
* ``CompositeSeparation``: a strategy's rows with the rows of further strategies appended.

Every row is ``a^T p_k >= offset`` and ``a^T p_{k+1} >= offset`` on both ends of segment k
(``TickRows``), sound for the whole continuous segment with the tube and the chord margin
folded into the offset; so every kind of row goes through the same QP block, the same exact
check and the same fallback, and the loop never asks which kind it has.

Each plan carries the strategy's record of the rows it kept to (``Plan.separation``): the
facets chosen (``FacetRecord``), the assignment σ and its corridor (``CorridorRecord``), or a
tuple of those (``CompositeRecord``). The fallback shifts the record with its plan
(``SeparationRecord.shifted``), and a strategy reads its own previous record from
``TickContext.previous`` (the facets of the previous plan, or σ of the same corridor).

Extension point, a third kind of rows (e.g. moving obstacles, DESIGN §6c: one separating
facet per agent and step on both segment ends, the rows changing every tick with the
agents' reachable sets; ``nerfreach.agents.AgentRows``): implement ``Separation``
(``tick`` giving that tick's rows and a record of them as one candidate, or a few
alternatives to try in turn, ``start_violations``) and pass a factory for it to
``MpcProblem(..., extra_separations=[factory])``. The factory gets the problem's
``RowContext`` (horizon, time step, the robot's tube support and chord margins, the body),
so its rows are inflated exactly as the static ones. The problem combines it with the static
strategy in a ``CompositeSeparation``: every candidate of the static strategy is imposed
together with the extra rows (their columns appended), and the plan's record is a
``CompositeRecord`` of both. Neither ``MpcProblem``'s loop nor the QP changes.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from nerfreach.geometry import Polytope
from nerfreach.planning.mpc.constraints import TickRows, TubeSupport

__all__ = [
    "Candidate",
    "CompositeRecord",
    "CompositeSeparation",
    "RowContext",
    "Separation",
    "SeparationFactory",
    "SeparationRecord",
    "SeparationTick",
    "TickContext",
    "combine_rows",
]


@runtime_checkable
class SeparationRecord(Protocol):
    """What a plan records of the rows it kept to (``Plan.separation``)."""

    def shifted(self, shift: int) -> SeparationRecord:
        """The record of the plan shifted by ``shift`` steps (its last step repeated)."""
        ...


@dataclass(frozen=True)
class CompositeRecord:
    """The records of a ``CompositeSeparation``'s parts, in order."""

    parts: tuple[SeparationRecord, ...]

    def shifted(self, shift: int) -> CompositeRecord:
        """Each part shifted."""
        return CompositeRecord(tuple(part.shifted(shift) for part in self.parts))

    def find(self, kind: type) -> SeparationRecord | None:
        """The first part of type ``kind`` (None without one)."""
        return next((part for part in self.parts if isinstance(part, kind)), None)


@dataclass(frozen=True)
class RowContext:
    """What a strategy needs to inflate its rows as the problem's (one per problem).

    Attributes:
        horizon: N.
        time_step: h.
        tube_support: ρ of the error tube over each segment (the last one with the hold's
            envelope), ``directions (k, 3) -> (N, k)``.
        margins: the chord margin ε of each normal, ``normals (..., 3) -> (...,)``.
        body: S, the robot body in its own frame.
    """

    horizon: int
    time_step: float
    tube_support: TubeSupport
    margins: Callable[[np.ndarray], np.ndarray]
    body: Polytope


@dataclass(frozen=True)
class TickContext:
    """One tick as a strategy sees it.

    Attributes:
        state: the measured state ``[p; v]`` (6,).
        time: the tick's absolute time (s).
        reference: ``(N+1, 3)`` the reference positions (the previous plan shifted to now, or
            the initial guess), starting at the measured position.
        previous: the previous plan (None at the first tick or after a reset).
        shift: steps from the previous plan's start to now (−1 without a previous plan).
    """

    state: np.ndarray
    time: float
    reference: np.ndarray
    previous: object | None
    shift: int


@dataclass
class Candidate:
    """One row set the loop may impose this tick; its rows are built when it is solved.

    Attributes:
        build: makes the rows (called at most once, when the candidate is solved).
        record: what a plan that keeps to these rows records of them.
        program_mode: which tuning of the QP answers these rows ("facets" or "corridor":
            warm start and row handling, ``nerfreach.planning.qp.program``).
        prune_unreachable: the QP may drop rows that no reachable point can violate
            (``region_rows.reachable_rows``); the exact check keeps every row.
    """

    build: Callable[[], TickRows]
    record: SeparationRecord
    program_mode: str = "facets"
    prune_unreachable: bool = False
    _rows: TickRows | None = field(default=None, repr=False)

    def rows(self) -> TickRows:
        """The candidate's rows (built on the first call)."""
        if self._rows is None:
            self._rows = self.build()
        return self._rows


@dataclass
class SeparationTick:
    """A strategy's answer for one tick.

    Attributes:
        candidates: the row sets to try, in order (the loop stops at the first verified
            plan); empty: none this tick (the fallback).
        target: a point the goal terms should pull toward (the corridor's carrot; None: the
            goal set). A target passed to ``MpcProblem.solve`` takes precedence.
        note: a prefix for the plan's status (e.g. why a strategy imposes other rows).
    """

    candidates: list[Candidate]
    target: np.ndarray | None = None
    note: str = ""


class Separation(Protocol):
    """A strategy that gives the separation rows of each tick (see the module docstring)."""

    def tick(self, context: TickContext) -> SeparationTick:
        """The candidates of this tick, in the order to try them."""
        ...

    def start_violations(self, position: np.ndarray) -> list[str]:
        """Names of the step-0 rows that ``position`` itself violates under every candidate
        (a fixed position: any of these makes the QP infeasible)."""
        ...


SeparationFactory = Callable[[RowContext], Separation]
"""Builds an extra strategy from the problem's ``RowContext`` (``MpcProblem``'s
``extra_separations``)."""


def combine_rows(parts: Sequence[TickRows]) -> TickRows:
    """The rows of several row sets side by side (columns appended in order; keys kept, as
    they identify a row only within its column)."""
    if len(parts) == 1:
        return parts[0]
    return TickRows(
        np.concatenate([p.normals for p in parts], axis=1),
        np.concatenate([p.offsets for p in parts], axis=1),
        np.concatenate([p.keys for p in parts], axis=1),
    )


class CompositeSeparation:
    """A primary strategy's candidates, each with the rows of further strategies appended.

    The extra strategies' rows are imposed together with every candidate of the primary
    one. An extra strategy with several candidates (alternatives, e.g. the moving obstacles'
    facets with and without a goal-side choice) multiplies them: each primary candidate in
    turn with each combination of the extras' candidates, in their order. A plan's
    record is a ``CompositeRecord`` (primary first); each strategy reads its own part of the
    previous plan's record.

    Args:
        primary: the strategy whose candidates are tried in turn (facets or corridor).
        extras: strategies whose single candidate joins every primary candidate.
    """

    def __init__(self, primary: Separation, extras: Sequence[Separation]) -> None:
        self.primary = primary
        self.extras = tuple(extras)

    def tick(self, context: TickContext) -> SeparationTick:
        """The primary's candidates with the extras' rows appended."""
        parts = [self.primary, *self.extras]
        ticks = [part.tick(_own_part(context, index)) for index, part in enumerate(parts)]
        first, others = ticks[0], ticks[1:]
        if any(not other.candidates for other in others):
            return SeparationTick([], first.target, f"{first.note}extra rows: none; ")
        candidates = []
        combinations = list(itertools.product(*(other.candidates for other in others)))
        for candidate in first.candidates:
            for extra in combinations:

                def build(candidate: Candidate = candidate, extra=extra) -> TickRows:
                    return combine_rows([candidate.rows()] + [c.rows() for c in extra])

                record = CompositeRecord((candidate.record, *(c.record for c in extra)))
                candidates.append(
                    Candidate(
                        build,
                        record,
                        candidate.program_mode,
                        candidate.prune_unreachable or any(c.prune_unreachable for c in extra),
                    )
                )
        note = first.note + "".join(other.note for other in others)
        return SeparationTick(candidates, first.target, note)

    def start_violations(self, position: np.ndarray) -> list[str]:
        """Those of every part."""
        problems = list(self.primary.start_violations(position))
        for extra in self.extras:
            problems += extra.start_violations(position)
        return problems


@dataclass(frozen=True)
class _PartPlan:
    """A previous plan seen by one part of a composite: only its own record."""

    plan: object
    separation: SeparationRecord | None

    def __getattr__(self, name: str) -> object:
        return getattr(self.plan, name)


def _own_part(context: TickContext, index: int) -> TickContext:
    """The context with the previous plan's record narrowed to part ``index``."""
    previous = context.previous
    record = getattr(previous, "separation", None)
    if previous is None or not isinstance(record, CompositeRecord):
        return context
    part = record.parts[index] if index < len(record.parts) else None
    return TickContext(
        context.state, context.time, context.reference, _PartPlan(previous, part), context.shift
    )
