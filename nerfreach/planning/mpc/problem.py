"""Reachable-set model predictive control for a translating robot among polytopes (DESIGN §6).

``MpcProblem`` is the public facade of the MPC. It is pure (matrices in, plan out) and is
built once; every tick only updates coefficients and bounds in place, warm-started from the
shifted previous plan. The parts live in modules of their own:

* ``nerfreach.planning.mpc.rollout``: the exact zero-order-hold dynamics;
* ``nerfreach.planning.mpc.constraints``: the arena rows, the tubes and the row format;
* ``nerfreach.planning.mpc.strategy``: the ``Separation`` protocol: how the obstacles enter the
  QP, with ``FacetSeparation`` (mode "facets") and ``CorridorSeparation`` (mode "corridor")
  and the extension point for further kinds of rows;
* ``nerfreach.planning.mpc.condensed_solver``: the QP over the inputs only, answered by an
  exact solver (``MpcSettings.backend``, DAQP by default); ``mpc.tick_solver``: the
  uncondensed MathematicalProgram on OSQP (``backend = "program"``);
* ``nerfreach.planning.safety.plan_check``: the exact check of every answer;
* ``nerfreach.planning.safety.fallback``: the safe fallback (last verified plan, then the hold).

A tick is one loop over the strategy's candidates: pick the reference path (the previous
plan shifted to now, or the initial guess); ask the strategy for the tick's candidate rows;
for each candidate in turn, solve the QP with its rows from the measured state and check the
answer's exact rollout; the first verified plan is returned, and the fallback when none
passes. No unverified input is ever returned. (The program on OSQP refines an answer that
fails the check once, at a tighter tolerance; an exact solver's answers need no refinement.)

Target tracking (optional; ``MpcProblem(..., target_tracking=True)``): ``solve(state, time,
target=r)`` makes the goal terms pull toward the point ``r`` instead of the goal point y
(``nerfreach.planning.qp.program``), for a global guide's carrot; ``target=None`` is the plain
objective. Only the objective changes: every constraint, the check and the fallback are the
same.

Caveats: re-planning from a measured state is sound per segment only if the new state
satisfies the segment-0 constraints (otherwise the QP is infeasible and the fallback, still
sound, takes over): the shifted plan is a safe fallback, not a guarantee of feasibility. The
hold's bound has assumptions of its own (``nerfreach.planning.safety.hold``).

Example::

    import numpy as np
    from nerfreach.geometry import Polytope
    from nerfreach.planning import MpcProblem, MpcSettings, rollout

    settings = MpcSettings(horizon=20, time_step=0.1, max_acceleration=2.0, max_speed=2.0)
    problem = MpcProblem(
        settings,
        arena=Polytope.box([0, 0, 0], [8, 8, 8]),
        body=Polytope.box([-0.3] * 3, [0.3] * 3),
        goal=Polytope.box([7, 7, 7], [7.8, 7.8, 7.8]),
        obstacles=[Polytope.box([3, 3, 3], [5, 5, 5])],
        error_sets=None,  # None: computed from the settings' error boxes by nerfreach.reach
    )
    state = np.array([0.5, 0.5, 0.5, 0, 0, 0])
    for tick in range(100):
        plan = problem.solve(state, time=tick * settings.time_step)
        u = plan.inputs[0]  # apply for one period (plus actuation error inside W)
        state = rollout(state, u[None], settings.time_step)[-1]
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from pydrake.solvers import MathematicalProgram

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, axis_directions
from nerfreach.planning.mpc.condensed_solver import CondensedSolver
from nerfreach.planning.mpc.constraints import (
    arena_rows,
    checked_error_sets,
    row_margins,
    tube_support_function,
    unit_halfspaces,
)
from nerfreach.planning.mpc.corridor_strategy import CorridorSeparation
from nerfreach.planning.mpc.facet_strategy import FacetSeparation
from nerfreach.planning.mpc.goal_point import goal_centre
from nerfreach.planning.mpc.plan import Plan
from nerfreach.planning.mpc.region_rows import RegionRows
from nerfreach.planning.mpc.rollout import rollout
from nerfreach.planning.mpc.separation import InflatedObstacles
from nerfreach.planning.mpc.strategy import (
    CompositeSeparation,
    RowContext,
    Separation,
    SeparationFactory,
    TickContext,
)
from nerfreach.planning.mpc.tick_solver import TickSolver
from nerfreach.planning.qp.backends import QpBackend
from nerfreach.planning.qp.osqp_workspace import QpAnswer
from nerfreach.planning.qp.program import MpcProgram
from nerfreach.planning.qp.program_solvers import QpMatrices
from nerfreach.planning.safety.fallback import Fallback
from nerfreach.planning.safety.hold import HoldEnvelope
from nerfreach.planning.safety.hold_guarantee import check_hold_saturation, hold_envelope_of
from nerfreach.planning.settings import MpcSettings
from nerfreach.reach import ErrorSets

if TYPE_CHECKING:
    from nerfreach.planning.paths.corridor import Corridor

__all__ = [
    "MpcProblem",
    "default_error_sets",
    "rollout",
]


def default_error_sets(settings: MpcSettings) -> ErrorSets:
    """The error sets of the settings' boxes (``MpcSettings.default_error_sets``)."""
    return settings.default_error_sets()


class MpcProblem:
    """The reachable-set MPC, built once and updated in place each tick.

    Args:
        settings: the MPC settings.
        arena: Ω, a 3-D polytope (usually a box) that must contain the body at all times.
        body: S, the robot body in its own frame (origin at the state's position).
        goal: G, the goal polytope.
        obstacles: O_i, world-frame polytopes; C_i = O_i ⊕ (−S) are computed once here.
        error_sets: the error sets E(t_k), ``times == k·h`` for k = 0..N. None: computed from
            the settings' error boxes (``default_error_sets``).
        rebuild_each_tick: build a fresh MathematicalProgram every tick (for comparison). With
            the "drake" backend the plan is the same; with "osqp" this also sets up a fresh
            workspace each tick (new scaling and rho), so plans agree within the solver
            tolerance.
        failure_injector: test hook ``tick_index -> bool``; True makes that tick's solve
            count as failed (the solver is not called).
        target_tracking: also build the target terms, so that ``solve`` accepts a
            ``target`` (see the module docstring). False: the program has none.
        answer_hook: test hook applied to every solver answer (of any backend) before it is
            checked, e.g. to corrupt it.
        extra_separations: factories of further row strategies whose rows every tick also
            imposes (``nerfreach.planning.mpc.strategy``: the extension point, e.g. moving
            obstacles); each gets the problem's ``RowContext``.
        backend: the condensed QP's solver instead of the one ``MpcSettings.backend`` names
            (e.g. a test's wrapper that corrupts answers); ignored with ``"program"``.
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: Polytope,
        body: Polytope,
        goal: Polytope,
        obstacles: Sequence[Polytope],
        error_sets: ErrorSets | None = None,
        *,
        rebuild_each_tick: bool = False,
        failure_injector: Callable[[int], bool] | None = None,
        target_tracking: bool = False,
        answer_hook: Callable[[QpAnswer], QpAnswer] | None = None,
        extra_separations: Sequence[SeparationFactory] = (),
        backend: QpBackend | None = None,
    ) -> None:
        if not isinstance(settings, MpcSettings):
            raise NerfreachError("settings: expected an MpcSettings")
        self._settings = settings
        self._target_tracking = bool(target_tracking) or settings.mode == "corridor"
        self._failure_injector = failure_injector
        N, h = settings.horizon, settings.time_step
        self._time_step = h
        self._horizon = N

        unit_halfspaces(arena, "arena")
        unit_halfspaces(body, "body")
        goal_A, goal_b = unit_halfspaces(goal, "goal")
        obstacles = list(obstacles)
        self._obstacles = obstacles
        self._goal_center = goal_centre(goal_A, goal_b)  # the terminal cost's point
        depth = float(np.min(goal_b - goal_A @ self._goal_center))
        goal_b = goal_b - min(settings.goal_margin, 0.5 * max(depth, 0.0))
        self._goal_rows = (goal_A, goal_b)

        source = "the settings' error boxes" if error_sets is None else "the error sets passed in"
        self._error_sets = error_sets = checked_error_sets(settings, error_sets)
        # The hold's start set, measurement and actuation errors: all from the error sets.
        self._hold_envelope = hold_envelope_of(settings, error_sets)
        check_hold_saturation(self._hold_envelope, settings, source)
        tube_support = tube_support_function(error_sets, N, self._hold_envelope.position_bound)
        margins = row_margins(settings)
        self._row_context = RowContext(N, h, tube_support, margins, body)
        self._arena_A, self._arena_limits = arena_rows(arena, body, tube_support, margins)
        # Terminal error set template: d^T e <= ρ_{Π E(t_N)}(d).
        self._error_directions = axis_directions(3)
        self._error_support = np.asarray(
            error_sets.position_support(self._error_directions), dtype=float
        ).reshape(N + 1, -1)[N]

        corridor_mode = settings.mode == "corridor"
        self._facets = FacetSeparation(
            obstacles, self._row_context, settings, eager=not corridor_mode
        )
        self._corridor_rows: CorridorSeparation | None = None
        separation: Separation = self._facets
        if corridor_mode:
            self._corridor_rows = CorridorSeparation(self._facets, self._row_context, settings)
            separation = self._corridor_rows
        extras = [factory(self._row_context) for factory in extra_separations]
        self._separation: Separation = (
            CompositeSeparation(separation, extras) if extras else separation
        )

        arena_rows_ = (self._arena_A, self._arena_limits)
        template = (self._error_directions, self._error_support)
        self._solver: TickSolver | CondensedSolver
        if settings.backend == "program":
            self._solver = TickSolver(
                settings,
                arena_rows_,
                self._goal_rows,
                self._goal_center,
                template,
                target_tracking=self._target_tracking,
                answer_hook=answer_hook,
                rebuild_each_tick=rebuild_each_tick,
            )
            self._solver.select(0 if corridor_mode else len(obstacles), settings.mode)
        else:
            self._solver = CondensedSolver(
                settings,
                arena_rows_,
                self._goal_rows,
                self._goal_center,
                template,
                answer_hook=answer_hook,
                backend=backend,
            )
        self._previous: Plan | None = None
        self._fallback = Fallback(settings)
        self._tick = 0
        self._guarantee_from_tick: int | None = None

    # ----------------------------------------------------------------- properties

    @property
    def settings(self) -> MpcSettings:
        """The settings."""
        return self._settings

    @property
    def separation(self) -> Separation:
        """The separation strategy (``nerfreach.planning.mpc.strategy``)."""
        return self._separation

    @property
    def row_context(self) -> RowContext:
        """What a strategy needs to inflate its rows as this problem's."""
        return self._row_context

    @property
    def facets(self) -> FacetSeparation:
        """The facets strategy (mode "facets"; in mode "corridor" the rows without regions)."""
        return self._facets

    @property
    def cspace_obstacles(self) -> list[Polytope]:
        """C_i = O_i ⊕ (−S), one per obstacle (uninflated)."""
        return list(self._facets.table.cspace)

    @property
    def inflated_obstacles(self) -> InflatedObstacles:
        """The padded facet table with the per-segment inflated offsets."""
        return self._facets.table.inflated

    @property
    def corridor_separation(self) -> CorridorSeparation | None:
        """The corridor strategy (None in mode "facets")."""
        return self._corridor_rows

    @property
    def corridor(self) -> Corridor | None:
        """The corridor in use (mode "corridor"; None before ``set_corridor``)."""
        return None if self._corridor_rows is None else self._corridor_rows.corridor

    @property
    def region_rows(self) -> RegionRows | None:
        """The corridor's shrunk region rows (None without a usable corridor)."""
        return None if self._corridor_rows is None else self._corridor_rows.region_rows

    def set_corridor(self, corridor: Corridor | None) -> None:
        """Mode "corridor": the regions that the plans keep to from the next tick on
        (``CorridorSeparation.set_corridor``). A new corridor keeps the last verified plan
        (for the fallback) and the previous plan (as the reference); σ of another corridor
        is never reused."""
        if self._corridor_rows is None:
            raise NerfreachError(
                f'set_corridor: needs MpcSettings.mode "corridor", got "{self._settings.mode}"'
            )
        self._corridor_rows.set_corridor(corridor)
        self._solver.forget_duals()
        rows = self._corridor_rows.region_rows
        if rows is not None and isinstance(self._solver, TickSolver):
            self._solver.select(rows.num_rows, "corridor")  # the corridor's program, built now

    @property
    def arena_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, limits)``: the arena rows ``A p_k <= limits[k]`` (untightened), k = 0..N."""
        return self._arena_A, self._arena_limits

    @property
    def terminal_error_template(self) -> tuple[np.ndarray, np.ndarray]:
        """``(D, ρ)``: the template of Π E(t_N) that the error point e keeps to."""
        return self._error_directions, self._error_support

    @property
    def error_sets(self) -> ErrorSets:
        """The error sets in use."""
        return self._error_sets

    @property
    def hold_envelope(self) -> HoldEnvelope:
        """What the fallback's position hold guarantees (``safety.hold_guarantee``): once the
        last verified plan has run out, ``|p_i(t) − p_hold,i| <= position_bound_i`` for all
        later t around its rest point; the last segment of every plan is inflated by that box
        too, so the robot stays collision-free for as long as the hold lasts."""
        return self._hold_envelope

    @property
    def last_verified_plan(self) -> Plan | None:
        """The last plan that passed the exact check (None before the first)."""
        return self._fallback.last_verified

    @property
    def fallback_count(self) -> int:
        """How many ticks returned a fallback plan."""
        return self._fallback.count

    @property
    def safe_fallback_count(self) -> int:
        """How many fallback ticks were backed by a verified plan (the safe fallback: the plan
        shifted, or the hold at its rest point); the others came before any verified plan."""
        return self._fallback.safe_count

    @property
    def guarantee_from_tick(self) -> int | None:
        """Index of the tick whose plan was the first verified one since construction or the
        last ``reset`` (None before). The guarantee is conditional on it: before that tick the
        fallback holds the measured position, and nothing has verified that hold from the
        start's velocity; from it on, every applied input comes from a verified plan or the
        safe fallback that it backs."""
        return self._guarantee_from_tick

    @property
    def tick_count(self) -> int:
        """How many times ``solve`` was called."""
        return self._tick

    @property
    def previous_plan(self) -> Plan | None:
        """The last plan returned."""
        return self._previous

    @property
    def program(self) -> MathematicalProgram:
        """The MathematicalProgram (for inspection), holding the last tick's coefficients
        and bounds; it is the single definition of the QP that every backend solves."""
        return self._program_solver().program.program

    @property
    def qp(self) -> MpcProgram:
        """The QP (``MpcProgram``) of the last tick: its variables' indices, row blocks and
        matrices."""
        return self._program_solver().program

    def qp_matrices(self) -> QpMatrices:
        """The last tick's QP as stacked matrices (P, q, A, l, u; see ``MpcProgram``)."""
        return self._program_solver().program.qp_matrices()

    def _program_solver(self) -> TickSolver:
        if not isinstance(self._solver, TickSolver):
            raise NerfreachError(
                "MpcProblem.program: the uncondensed program exists only with "
                "MpcSettings.backend = 'program'"
            )
        return self._solver

    @property
    def solver_backend(self) -> str:
        """``"osqp"`` (persistent workspace), ``"drake"`` (Drake's OsqpSolver) or ``"cvxpy"``."""
        return self._settings.solver_backend

    def reset(self) -> None:
        """Forgets the previous plan (the next tick starts from the initial guess)."""
        self._previous = None
        self._guarantee_from_tick = None
        self._fallback.reset()
        self._solver.reset()

    # ----------------------------------------------------------------- the tick

    def active_obstacles(
        self, position: np.ndarray, velocity: np.ndarray | None = None
    ) -> np.ndarray:
        """``(M,)`` bool: False for obstacles that the horizon cannot reach from ``position``
        (with the measured ``velocity``, whose per-axis speed may exceed ``max_speed``)."""
        return self._facets.active(position, velocity)

    def initial_state_violations(self, state: np.ndarray) -> list[str]:
        """Names of the segment-0 constraints that ``state`` itself violates (its position
        is fixed, so any of these makes the QP infeasible). Empty means a valid start."""
        state = self._check_state(state)
        position = state[:3]
        problems = []
        arena_slack = self._arena_limits[0] - self._arena_A @ position
        if np.any(arena_slack < 0):
            problems.append(f"arena (by {-arena_slack.min():.4g} m)")
        return problems + self._separation.start_violations(position)

    def _check_state(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=float)
        if state.shape != (6,) or not np.all(np.isfinite(state)):
            raise NerfreachError(f"state: expected 6 finite numbers [p; v], got {state.shape}")
        return state

    def _shift_of(self, time: float) -> int:
        if self._previous is None:
            return -1
        return int(round((time - self._previous.times[0]) / self._time_step))

    def solve(self, state: np.ndarray, time: float = 0.0, target: np.ndarray | None = None) -> Plan:
        """Plans from ``state`` (``[p; v]``, shape (6,)) at absolute time ``time`` (s).

        Returns a verified plan, or the safe fallback (the last verified plan shifted, then a
        position hold; see ``nerfreach.planning.safety.fallback``) with ``fallback=True``.
        Consecutive calls are expected ``time_step`` apart; the shift of a plan is
        ``round((time − plan.times[0]) / time_step)``. ``target``: a point (3,) that the goal
        terms pull toward this tick instead of the goal set (needs ``target_tracking``);
        None: the goal set, or the strategy's target (the corridor's carrot).
        """
        start = _time.perf_counter()
        state = self._check_state(state)
        time = float(time)
        target = self._checked_target(target)
        N, h = self._horizon, self._time_step
        if self._previous is not None and self._shift_of(time) < 0:
            self.reset()
        tick = self._tick
        self._tick += 1

        reference, guess = self._solver.reference(state, self._previous, self._shift_of(time))
        context = TickContext(state, time, reference, self._previous, self._shift_of(time))
        proposal = self._separation.tick(context)
        if target is None:
            target = proposal.target
        candidates = proposal.candidates
        status = ""
        if self._failure_injector is not None and self._failure_injector(tick):
            status, candidates = "injected failure", []
        iterations = -1
        plan: Plan | None = None
        solve_start = _time.perf_counter()
        for index, candidate in enumerate(candidates):
            last = index == len(candidates) - 1
            found, attempt, used = self._solver.attempt(candidate, state, target, guess, time, last)
            iterations = used + max(iterations, 0)
            status = attempt if not status else f"{status}; other regions: {attempt}"
            if found is None:
                continue
            answer, (states, inputs) = found
            plan = Plan(
                success=True,
                positions=states[:, :3],
                velocities=states[:, 3:],
                inputs=inputs,
                times=time + h * np.arange(N + 1),
                solve_ms=1e3 * (_time.perf_counter() - start),
                fallback=False,
                cost=answer.cost,
                separation=candidate.record,
                status=proposal.note + status,
                solver_ms=1e3 * (_time.perf_counter() - solve_start),
                iterations=iterations,
            )
            self._fallback.verified(plan)
            if self._guarantee_from_tick is None:
                self._guarantee_from_tick = tick
            break
        if plan is None:
            solver_ms = 1e3 * (_time.perf_counter() - solve_start) if candidates else 0.0
            note = proposal.note + status
            plan = self._fallback.plan(state, time, start, note, solver_ms, iterations)
        self._previous = plan
        return plan

    def _checked_target(self, target: np.ndarray | None) -> np.ndarray | None:
        if target is None:
            return None
        if not self._target_tracking:
            raise NerfreachError("target: this MpcProblem was built without target_tracking=True")
        target = np.asarray(target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise NerfreachError(f"target: expected 3 finite numbers, got {target.shape}")
        return target.copy()
