"""Reachable-set model predictive control for a translating robot among polytopes (DESIGN §6).

``MpcProblem`` is the public facade of the MPC. It is pure (matrices in, plan out) and is
built once; every tick only updates coefficients and bounds in place, warm-started from the
shifted previous plan. The parts live in modules of their own:

* ``nerfreach.planning.rollout``: the exact zero-order-hold dynamics;
* ``nerfreach.planning.constraints``: the arena rows, the obstacle rows with their tubes and
  culling (mode "facets"), and the soundness argument for them;
* ``nerfreach.planning.program``: the QP as a Drake MathematicalProgram and its solver
  backends (the persistent OSQP workspace, Drake's OsqpSolver, cvxpy);
* ``nerfreach.planning.plan_check``: the exact check of every answer;
* ``nerfreach.planning.fallback``: the safe fallback (last verified plan, then the hold).

A tick: pick the reference path (the previous plan shifted to now, or the initial guess),
choose the separation rows from it (the separating facets of the non-culled obstacles),
write them and the measured state into the program, solve, and check the answer's exact
rollout. An answer that fails the check (typically a row violated by about the solver
tolerance: OSQP's stopping rule scales with the size of the rows, absolute positions of
several metres) is refined once, warm-started from it at ``refinement_tolerance`` with
polishing, and checked again; only a refined answer that still fails is refused, and the
tick returns the fallback. No unverified input is ever returned.

Target tracking (optional; ``MpcProblem(..., target_tracking=True)``): ``solve(state, time,
target=r)`` makes the goal terms pull toward the point ``r`` instead of the goal point y
(``nerfreach.planning.program``), for a global guide's carrot; ``target=None`` is the plain
objective. Only the objective changes: every constraint, the check and the fallback are the
same.

Caveats: re-planning from a measured state is sound per segment only if the new state
satisfies the segment-0 constraints (otherwise the QP is infeasible and the fallback, still
sound, takes over): the shifted plan is a safe fallback, not a guarantee of feasibility. The
hold's bound has assumptions of its own (``nerfreach.planning.hold``).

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

import dataclasses
import time as _time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from pydrake.solvers import MathematicalProgram

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, axis_directions
from nerfreach.planning.carrot import (
    corridor_full_speed_reach,
    corridor_lookahead,
    straight_lookahead,
)
from nerfreach.planning.constraints import (
    ObstacleRows,
    TickRows,
    arena_rows,
    row_margins,
    tube_support_function,
    unit_halfspaces,
)
from nerfreach.planning.fallback import Fallback
from nerfreach.planning.goal_point import goal_centre
from nerfreach.planning.hold import HoldEnvelope, check_hold_saturation, hold_envelope_of
from nerfreach.planning.osqp_workspace import QpAnswer
from nerfreach.planning.plan_check import check_answer
from nerfreach.planning.program import MpcProgram, QpMatrices
from nerfreach.planning.region_rows import RegionRows, reachable_rows
from nerfreach.planning.rollout import rollout, shift_plan
from nerfreach.planning.separation import InflatedObstacles
from nerfreach.planning.settings import MpcSettings, Plan
from nerfreach.reach import ErrorSets

if TYPE_CHECKING:
    from nerfreach.planning.corridor import Corridor

__all__ = [
    "MpcProblem",
    "default_error_sets",
    "rollout",
]


def default_error_sets(settings: MpcSettings) -> ErrorSets:
    """The error sets of the settings' boxes (``MpcSettings.default_error_sets``)."""
    return settings.default_error_sets()


ASSIGNMENT_ROOM = 2.0
"""The region assignment σ keeps the reference inside each region shrunk by this many
``constraint_tightening`` more than the QP's rows (``MpcProblem._assignment_rows``): a
reference point with less room than the QP's tightening is infeasible for the QP, and σ
chosen from it would fail the tick."""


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
    ) -> None:
        if not isinstance(settings, MpcSettings):
            raise NerfreachError("settings: expected an MpcSettings")
        self._settings = settings
        self._target_tracking = bool(target_tracking)
        self._rebuild_each_tick = bool(rebuild_each_tick)
        self._failure_injector = failure_injector
        N, h = settings.horizon, settings.time_step
        self._time_step = h
        self._horizon = N

        unit_halfspaces(arena, "arena")
        unit_halfspaces(body, "body")
        goal_A, goal_b = unit_halfspaces(goal, "goal")
        obstacles = list(obstacles)
        self._arena, self._body, self._goal = arena, body, goal
        self._obstacles = obstacles
        self._goal_center = goal_centre(goal_A, goal_b)  # the terminal cost's point
        depth = float(np.min(goal_b - goal_A @ self._goal_center))
        goal_b = goal_b - min(settings.goal_margin, 0.5 * max(depth, 0.0))

        if error_sets is None:
            error_sets = default_error_sets(settings)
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
        self._error_sets = error_sets

        # The hold's start set, measurement and actuation errors: all from the error sets.
        self._hold_envelope = hold_envelope_of(settings, error_sets)
        check_hold_saturation(self._hold_envelope, settings, "the error sets passed in")
        hold_box = self._hold_envelope.position_bound if settings.hold_terminal_margin else None
        self._tube_support = tube_support_function(error_sets, N, hold_box)
        self._margins = row_margins(settings)

        for i, obstacle in enumerate(obstacles):
            unit_halfspaces(obstacle, f"obstacles[{i}]")
        self._corridor_mode = settings.mode == "corridor"
        self._obstacle_table: ObstacleRows | None = None
        # Mode "facets": one separation row per obstacle; mode "corridor": none until a
        # corridor is set (then the largest facet count of its regions).
        M = 0 if self._corridor_mode else len(obstacles)
        self._num_obstacles = M
        self._region_rows: RegionRows | None = None
        self._corridor: Corridor | None = None
        self._corridor_id = 0  # counts set_corridor calls (``Plan.corridor_id``)
        self._corridor_status = "no corridor set"
        self._route_progress = 0.0
        self._lookahead = corridor_lookahead(settings)
        self._longest_lookahead = corridor_full_speed_reach(settings)
        self._assignment_rows: RegionRows | None = None
        self._arena_A, self._arena_limits = arena_rows(
            arena, body, self._tube_support, self._margins
        )
        # Terminal error set template: d^T e <= ρ_{Π E(t_N)}(d).
        self._error_directions = axis_directions(3)
        self._error_support = np.asarray(
            error_sets.position_support(self._error_directions), dtype=float
        ).reshape(N + 1, -1)[N]

        self._goal_rows = (goal_A, goal_b)
        self._answer_hook = answer_hook
        if self._corridor_mode:
            self._target_tracking = True  # the corridor's carrot is a target
        self._program = self._make_program(M)
        self._facet_program: MpcProgram | None = None  # corridor mode without regions
        self._previous_duals: tuple[float, np.ndarray, np.ndarray] | None = None
        self._previous: Plan | None = None
        self._previous_solution: np.ndarray | None = None
        self._fallback = Fallback(settings, M)
        self._tick = 0
        self._guarantee_from_tick: int | None = None
        if not self._corridor_mode:
            self._obstacle_rows  # noqa: B018 - C_i and their tubes now, not in the first tick

    def _make_program(
        self, separation_rows: int, settings: MpcSettings | None = None
    ) -> MpcProgram:
        return MpcProgram(
            settings or self._settings,
            arena_rows=(self._arena_A, self._arena_limits),
            goal_rows=self._goal_rows,
            goal_center=self._goal_center,
            error_template=(self._error_directions, self._error_support),
            separation_rows=separation_rows,
            target_tracking=self._target_tracking,
            answer_hook=self._answer_hook,
        )

    def _facets_program(self) -> MpcProgram:
        """The facets strategy's program (mode "corridor" without regions; built once)."""
        if self._facet_program is None:
            facets = dataclasses.replace(self._settings, mode="facets")
            self._facet_program = self._make_program(len(self._obstacles), facets)
        return self._facet_program

    # ----------------------------------------------------------------- properties

    @property
    def settings(self) -> MpcSettings:
        """The settings."""
        return self._settings

    @property
    def _obstacle_rows(self) -> ObstacleRows:
        """The obstacle rows (built on first use in mode "corridor", which imposes none)."""
        if self._obstacle_table is None:
            self._obstacle_table = ObstacleRows(
                self._obstacles, self._body, self._settings, self._tube_support, self._margins
            )
        return self._obstacle_table

    @property
    def cspace_obstacles(self) -> list[Polytope]:
        """C_i = O_i ⊕ (−S), one per obstacle (uninflated)."""
        return list(self._obstacle_rows.cspace)

    @property
    def inflated_obstacles(self) -> InflatedObstacles:
        """The padded facet table with the per-segment inflated offsets."""
        return self._obstacle_rows.inflated

    @property
    def corridor(self) -> Corridor | None:
        """The corridor in use (mode "corridor"; None before ``set_corridor``)."""
        return self._corridor

    @property
    def region_rows(self) -> RegionRows | None:
        """The corridor's shrunk region rows (None without a usable corridor)."""
        return self._region_rows

    def set_corridor(self, corridor: Corridor | None) -> None:
        """Mode "corridor": the regions that the plans keep to from the next tick on.

        Without regions (no route, or None) the ticks impose the facets strategy's rows (a
        verified stop rather than an unverified hold), with a status naming the reason. A
        new corridor keeps the last verified plan (for the fallback) and the previous plan
        (as the reference); the assignment σ starts afresh from the latest region that holds
        the start (``Plan.corridor_id``: σ of another corridor is never reused)."""
        if not self._corridor_mode:
            raise NerfreachError(
                f'set_corridor: needs MpcSettings.mode "corridor", got "{self._settings.mode}"'
            )
        self._corridor = corridor
        self._corridor_id += 1
        self._previous_duals = None
        self._route_progress = 0.0
        regions = () if corridor is None else tuple(corridor.regions)
        if not regions:
            self._region_rows = None
            self._assignment_rows = None
            self._corridor_status = (
                "no corridor set" if corridor is None else f"no corridor ({corridor.status})"
            )
            return
        rows = RegionRows(
            regions,
            self._horizon,
            self._tube_support,
            self._margins,
            num_rows=self._program.num_separation_rows,
        )
        self._region_rows = rows
        room = ASSIGNMENT_ROOM * self._settings.constraint_tightening
        margins = self._margins
        self._assignment_rows = RegionRows(
            regions,
            self._horizon,
            self._tube_support,
            lambda normals: np.asarray(margins(normals), dtype=float) + room,
            num_rows=rows.num_rows,
        )
        self._corridor_status = f"corridor {corridor.status}" if corridor is not None else ""
        if (
            self._program is self._facet_program
            or rows.num_rows != self._program.num_separation_rows
        ):
            self._program = self._make_program(rows.num_rows)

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
        """What the fallback's position hold guarantees.

        Once a run of failed solves outlasts the last verified plan (made at ``t*``), the
        fallback holds the plan's rest point ``p_hold = p_N`` with
        ``u = clip(−k_p (p − p_hold) − k_d v, ±(u_max − w_max))`` from the measured state.
        At ``t* + N h`` the true state is ``(p_hold, v_N) + E(t_N)``; from there, with
        ``|w| <= w_max`` and the estimation error of the settings at every tick,
        ``|p_i(t) − p_hold,i| <= position_bound_i`` for all later t (when
        ``saturation_free``). The last segment of every plan is inflated by that box too
        (``hold_terminal_margin``), so ``p_hold`` plus the box clears every obstacle and
        the arena: the robot stays collision-free for as long as the hold lasts."""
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
        return self._program.program

    @property
    def qp(self) -> MpcProgram:
        """The QP (``MpcProgram``): its variables' indices, row blocks and matrices."""
        return self._program

    def qp_matrices(self) -> QpMatrices:
        """The last tick's QP as stacked matrices (P, q, A, l, u; see ``MpcProgram``)."""
        return self._program.qp_matrices()

    @property
    def solver_backend(self) -> str:
        """``"osqp"`` (persistent workspace), ``"drake"`` (Drake's OsqpSolver) or ``"cvxpy"``."""
        return self._settings.solver_backend

    def reset(self) -> None:
        """Forgets the previous plan (the next tick starts from the initial guess)."""
        self._previous = None
        self._guarantee_from_tick = None
        self._fallback.reset()
        self._previous_solution = None
        self._previous_duals = None

    # ----------------------------------------------------------------- the tick

    def active_obstacles(
        self, position: np.ndarray, velocity: np.ndarray | None = None
    ) -> np.ndarray:
        """``(M,)`` bool: False for obstacles that the horizon cannot reach from ``position``
        (with the measured ``velocity``, whose per-axis speed may exceed ``max_speed``). All
        False while corridor regions are in use (no obstacle rows)."""
        if self._region_rows is not None:
            return np.zeros(len(self._obstacles), dtype=bool)
        speed = None if velocity is None else float(np.max(np.abs(velocity)))
        return self._obstacle_rows.active(np.asarray(position, dtype=float), speed)

    def initial_state_violations(self, state: np.ndarray) -> list[str]:
        """Names of the segment-0 constraints that ``state`` itself violates (its position
        is fixed, so any of these makes the QP infeasible). Empty means a valid start."""
        state = self._check_state(state)
        position = state[:3]
        problems = []
        arena_slack = self._arena_limits[0] - self._arena_A @ position
        if np.any(arena_slack < 0):
            problems.append(f"arena (by {-arena_slack.min():.4g} m)")
        if self._region_rows is None:
            problems += self._obstacle_rows.start_violations(position)
        else:
            problems += self._region_rows.start_violations(position)
        return problems

    def _check_state(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=float)
        if state.shape != (6,) or not np.all(np.isfinite(state)):
            raise NerfreachError(f"state: expected 6 finite numbers [p; v], got {state.shape}")
        return state

    def _shift_of(self, time: float) -> int:
        assert self._previous is not None
        return int(round((time - self._previous.times[0]) / self._time_step))

    def _reference(self, state: np.ndarray, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference positions (N+1, 3) for the row selection and a warm start vector."""
        N, h = self._horizon, self._time_step
        program = self._program
        guess = np.zeros(program.num_vars)
        index = program.variable_indices
        previous = self._previous
        if previous is not None and self._shift_of(time) >= 0:
            states, inputs = shift_plan(
                previous.positions, previous.velocities, previous.inputs, self._shift_of(time), h
            )
            positions = states[:, :3].copy()
            guess[index("v")] = states[:, 3:].ravel()
            guess[index("u")] = inputs.ravel()
            if self._previous_solution is not None:
                guess[index("y")] = self._previous_solution[index("y")]
                guess[index("e")] = self._previous_solution[index("e")]
            else:
                guess[index("y")] = self._goal_center
        else:
            positions = np.repeat(state[None, :3], N + 1, axis=0)
            if self._settings.initial_guess == "straight":
                offset = self._goal_center - state[:3]
                distance = float(np.linalg.norm(offset))
                if distance > 0:
                    reach = 0.5 * self._settings.max_speed * h * np.arange(N + 1)
                    fraction = np.minimum(1.0, reach / distance)
                    positions = state[:3] + fraction[:, None] * offset
            guess[index("y")] = self._goal_center
        positions[0] = state[:3]
        guess[index("p")] = positions.ravel()
        guess[index("v")[:3]] = state[3:]
        return positions, guess

    def solve(self, state: np.ndarray, time: float = 0.0, target: np.ndarray | None = None) -> Plan:
        """Plans from ``state`` (``[p; v]``, shape (6,)) at absolute time ``time`` (s).

        Returns a verified plan, or the safe fallback (the last verified plan shifted, then a
        position hold; see ``nerfreach.planning.fallback``) with ``fallback=True``.
        Consecutive calls are expected ``time_step`` apart; the shift of a plan is
        ``round((time − plan.times[0]) / time_step)``. ``target``: a point (3,) that the goal
        terms pull toward this tick instead of the goal set (needs ``target_tracking``);
        None: the goal set.
        """
        start = _time.perf_counter()
        state = self._check_state(state)
        time = float(time)
        if target is not None:
            if not self._target_tracking:
                raise NerfreachError(
                    "target: this MpcProblem was built without target_tracking=True"
                )
            target = np.asarray(target, dtype=float)
            if target.shape != (3,) or not np.all(np.isfinite(target)):
                raise NerfreachError(f"target: expected 3 finite numbers, got {target.shape}")
            target = target.copy()
        N, h = self._horizon, self._time_step
        if self._previous is not None and self._shift_of(time) < 0:
            self.reset()
        tick = self._tick
        self._tick += 1

        note = ""  # mode "corridor" without regions: the facets strategy's rows
        if self._corridor_mode and self._region_rows is None:
            note = f"corridor mode: {self._corridor_status}, facet rows; "
            if self._program is not self._facet_program:
                self._program, self._previous_duals = self._facets_program(), None
        reference, guess = self._reference(state, time)
        if self._region_rows is not None:
            if target is None:
                target = self._carrot(state[:3])
            first = self._first_region(time)
            # Up to three assignments, each solved only when it differs from the earlier ones
            # and they gave no verified plan: from a reference along the route (timed from the
            # state; it lets a plan cross a region too narrow to rest in, e.g. a window), from
            # the previous plan's positions shifted, and the previous plan's own σ shifted (the
            # one its shifted plan keeps to). The first two are chosen with room to spare
            # (``_assignment_rows``); all three are imposed and checked with the same rows.
            assign = (self._assignment_rows or self._region_rows).assign
            assignments = [assign(self._route_reference(state), first)]
            for sigma in (assign(reference, first), self._shifted_sigma(time)):
                if sigma is not None and not any(np.array_equal(sigma, a) for a in assignments):
                    assignments.append(sigma)
            # The rows of a candidate are built when it is solved (usually only the first).
            candidates: list[tuple[np.ndarray, TickRows | None]] = [
                (sigma, None) for sigma in assignments
            ]
            active = np.zeros(0, dtype=bool)
            facets = np.zeros((N, 0), dtype=int)
            normals, offsets = np.zeros((N, 0, 3)), np.zeros((N, 0))
        else:
            active = self.active_obstacles(state[:3], state[3:])
            rows, selection = self._obstacle_rows.tick_rows(reference, active)
            facets, normals, offsets = rows.keys, selection.normals, selection.offsets
            candidates = [(np.full(N, -1), rows)]

        if self._rebuild_each_tick:
            self._program.build()
        program = self._program
        program.set_target(target)

        status = ""
        solver_ms = 0.0
        iterations = -1
        plan: Plan | None = None
        if self._failure_injector is not None and self._failure_injector(tick):
            status = "injected failure"
            candidates = []
        solve_start = _time.perf_counter()
        for index, (sigma, tick_rows) in enumerate(candidates):
            last = index == len(candidates) - 1
            if tick_rows is None:
                assert self._region_rows is not None  # corridor mode with a corridor
                tick_rows = self._region_rows.tick_rows(sigma)
            rows = tick_rows
            answer, outcome, attempt, used = self._attempt(state, rows, guess, time, last)
            iterations = used + max(iterations, 0)
            status = attempt if not status else f"{status}; other regions: {attempt}"
            if outcome is None:
                continue
            solver_ms = 1e3 * (_time.perf_counter() - solve_start)
            states, inputs = outcome
            plan = Plan(
                success=True,
                positions=states[:, :3],
                velocities=states[:, 3:],
                inputs=inputs,
                times=time + h * np.arange(N + 1),
                solve_ms=1e3 * (_time.perf_counter() - start),
                fallback=False,
                cost=answer.cost,
                separating_facets=facets,
                separating_normals=normals,
                separating_offsets=offsets,
                active_obstacles=active,
                status=note + status,
                solver_ms=solver_ms,
                iterations=iterations,
                region_indices=sigma,
                corridor_id=self._corridor_id if self._corridor_mode else -1,
            )
            assert answer.solution is not None  # checked answers have one
            self._previous_solution = self._program.absolute(answer.solution)
            self._fallback.verified(plan)
            if self._guarantee_from_tick is None:
                self._guarantee_from_tick = tick
            if answer.duals is not None:
                self._previous_duals = (time, answer.duals, rows.keys.copy())
            break
        if candidates:
            solver_ms = 1e3 * (_time.perf_counter() - solve_start)
        if plan is None:
            plan = self._fallback.plan(state, time, start, note + status, solver_ms, iterations)
        self._previous = plan
        return plan

    def _attempt(
        self,
        state: np.ndarray,
        rows: TickRows,
        guess: np.ndarray,
        time: float,
        last: bool = True,
    ) -> tuple[QpAnswer, tuple[np.ndarray, np.ndarray] | None, str, int]:
        """Writes ``rows`` and the state into the program, solves, checks, and refines once
        when the answer fails the check: ``(answer, (states, inputs) or None, status,
        iterations)``. Not ``last`` (another row set follows): an answer that stopped at the
        iteration limit is not refined (such a QP is often infeasible, and the refinement
        would spend its iterations finding that out)."""
        s = self._settings
        program = self._program
        live = None
        if program.num_separation_rows:
            lower = rows.lower_bounds(s.constraint_tightening)
            if self._region_rows is not None:
                speed = max(float(np.max(np.abs(state[3:]))), s.max_speed)
                live = reachable_rows(rows, state[:3], speed, s.time_step, s.constraint_tightening)
                lower[~np.repeat(live.T, 2, axis=1).ravel()] = -np.inf
            program.set_tick(rows.coefficients(), lower, state)
        else:
            program.set_tick(None, None, state)
        arena = (self._arena_A, self._arena_limits)
        inputs_index = program.variable_indices("u")
        answer = program.solve(guess, self._shifted_duals(time, rows, live), final=last)
        iterations = max(answer.iterations, 0)
        outcome, status = check_answer(answer, state, s, inputs_index, arena, rows)
        if (
            outcome is None
            and s.refinement_iterations > 0
            and answer.solution is not None
            and (answer.solved or (answer.iteration_limit and last))
        ):
            # The answer is not usable as it stands (typically a row violated by about the
            # solver tolerance, see ``MpcSettings.refinement_iterations``): continue from it
            # at a tighter tolerance, with polishing, and check again.
            refined = program.solve(guess, None, answer)
            iterations += max(refined.iterations, 0)
            outcome, refined_status = check_answer(refined, state, s, inputs_index, arena, rows)
            if outcome is None:
                status = f"{status}; refinement: {refined_status}"
            else:
                answer, status = refined, f"refined after {status}; {refined_status}"
        return answer, outcome, status, iterations

    def _route_reference(self, state: np.ndarray) -> np.ndarray:
        """Reference positions ``(N+1, 3)`` along the route from the current progress: a
        speed profile along the route (from the state's speed along it, at half the nominal
        acceleration, up to ``max_speed``, braking to rest within the horizon and before the
        end of the covered route), for the region assignment."""
        corridor = self._corridor
        s = self._settings
        N, h = self._horizon, self._time_step
        positions = np.repeat(state[None, :3], N + 1, axis=0)
        if corridor is None or len(corridor.route.waypoints) < 2:
            return positions
        route = corridor.route
        length = float(route.length())
        end = length if corridor.ok else min(float(corridor.covered_arc), length)
        arc = self._route_progress
        ahead = route.point_at(min(arc + 0.05, length)) - route.point_at(arc)
        norm = float(np.linalg.norm(ahead))
        speed = max(0.0, float(state[3:] @ ahead) / norm) if norm > 0 else 0.0
        speed = min(speed, s.max_speed)
        accel = 0.5 * s.nominal_acceleration
        arcs = np.empty(N)
        for k in range(N):
            remaining, time_left = end - arc, (N - k) * h
            if speed * speed / (2 * accel) >= remaining or speed / accel >= time_left - h:
                new_speed = max(speed - accel * h, 0.0)
            else:
                new_speed = min(speed + accel * h, s.max_speed)
            arc = min(arc + 0.5 * h * (speed + new_speed), end)
            speed = new_speed
            arcs[k] = arc
        positions[1:] = route.point_at(arcs)
        # The robot may be off the route (it cuts corners, or a new corridor starts beside it):
        # the reference starts at its position and joins the route over the first half of
        # the horizon, so that segment 0's regions are those around the robot.
        offset = state[:3] - route.point_at(self._route_progress)
        fade = np.clip(1.0 - np.arange(1, N + 1) / (0.5 * N), 0.0, 1.0)
        positions[1:] += fade[:, None] * offset
        return positions

    def _previous_sigma(self, time: float) -> tuple[np.ndarray, int] | None:
        """The previous plan's σ and its shift to ``time``; None without a previous plan, or
        when its σ indexes another corridor (``Plan.corridor_id``: e.g. a fallback after a
        new corridor keeps the old corridor's σ) or regions this corridor lacks."""
        previous, rows = self._previous, self._region_rows
        if previous is None or rows is None or previous.corridor_id != self._corridor_id:
            return None
        sigma = np.asarray(previous.region_indices, dtype=int)
        shift = self._shift_of(time)
        if shift < 0 or sigma.min() < 0 or sigma.max() >= rows.num_regions:
            return None
        return sigma, shift

    def _shifted_sigma(self, time: float) -> np.ndarray | None:
        """The previous plan's assignment σ moved to ``time`` (its last region repeated), as
        its shifted plan keeps to it; None as for ``_previous_sigma`` or past its horizon."""
        found = self._previous_sigma(time)
        if found is None or found[1] >= self._horizon:
            return None
        sigma, shift = found
        return np.concatenate([sigma[shift:], np.repeat(sigma[-1:], shift)])

    def _first_region(self, time: float) -> int | None:
        """The previous plan's region at the current step (None as for ``_previous_sigma``)."""
        found = self._previous_sigma(time)
        return None if found is None else int(found[0][min(found[1], self._horizon - 1)])

    def _carrot(self, position: np.ndarray) -> np.ndarray | None:
        """The corridor's target: the route point ``lookahead`` beyond the progress along the
        route (which only moves forward), within the part the regions cover; None (the goal
        set) once the rest of a fully covered route is within the lookahead."""
        corridor = self._corridor
        if corridor is None or len(corridor.route.waypoints) == 0:
            return None
        route = corridor.route
        self._route_progress = max(self._route_progress, float(route.project(position)))
        length = float(route.length())
        covered = length if corridor.ok else min(float(corridor.covered_arc), length)
        lookahead = straight_lookahead(
            route, self._route_progress, covered, self._lookahead, self._longest_lookahead
        )
        if corridor.ok and length - self._route_progress <= lookahead:
            return None
        return np.asarray(route.point_at(min(self._route_progress + lookahead, covered)))

    def _shifted_duals(
        self, time: float, rows: TickRows, live: np.ndarray | None = None
    ) -> np.ndarray | None:
        """The last solve's duals moved to ``time``; a separation row's dual is kept only
        where the same row (same key) is imposed again (and, with ``live``, not dropped)."""
        if self._previous_duals is None:
            return None
        N = self._horizon
        then, duals, old_keys = self._previous_duals
        shift = int(round((time - then) / self._time_step))
        if shift < 0 or shift > N:
            return None
        shifted = self._program.shift_duals(duals, shift)
        if shifted is None:
            return None
        if self._program.num_separation_rows:
            moved = np.full_like(old_keys, -2)
            moved[: N - shift] = old_keys[shift:]
            keep = (moved == rows.keys) & (rows.keys >= 0)  # (N, R)
            if live is not None:
                keep &= live
            shifted[self._program.separation_row_indices()] *= np.repeat(keep.T, 2, axis=1).ravel()
        return shifted
