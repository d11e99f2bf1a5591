"""Reachable-set model predictive control for a translating robot among polytopes (DESIGN §6).

The problem is pure (matrices in, plan out) and is built once as a Drake
``MathematicalProgram`` solved by OSQP; every tick only updates coefficients and bounds in
place, warm-started from the shifted previous plan.

Per tick, with ``x_0 = [p_0; v_0]`` the current state::

    minimize    goal_weight ||p_N + e − y||²  + running_goal_weight Σ_{k=1..N} ||p_k − y||²
              + input_weight Σ_k ||u_k||²     + velocity_weight Σ_k ||v_k||²
    subject to  p_{k+1} = p_k + h v_k + h²/2 u_k,  v_{k+1} = v_k + h u_k   (exact ZOH)
                |u_k,i| <= u_max − w_max            (u ∈ U ⊖ W, room for actuation error)
                |v_k,i| <= v_max,  v_N = 0         (terminal rest)
                y ∈ G,  e ∈ Π E(t_N)               (paper's min d(G, R(t_N)))
                a^T p_k <= b_Ω(a) − h_S(a) − ρ_tube(a) − ε(a)  for each arena facet a
                a_j^T p_k >= b_jk + ε_j,  a_j^T p_{k+1} >= b_jk + ε_j
                    for each non-culled obstacle i and segment k, with facet j of
                    C_i = O_i ⊕ (−S) picked by ``separation.select_separating_facets``.

Soundness (continuous time, true trajectory with errors in E): ``b_jk = b_j + ρ_tube_k(−a_j)``
where ``tube_k ⊇ ∪_{t∈[t_k,t_{k+1}]} Π E(t)``; both endpoints of a segment in the half-space
``a_j^T p >= b_jk + ε_j`` imply the chord is; the nominal path deviates from the chord by at
most ``|u_i| h²/8 <= (u_max − w_max) h²/8`` per axis, hence by at most ``ε_j`` in ``a_j^T p``;
the true position is the nominal one plus ``e ∈ tube_k``, which lowers ``a_j^T p`` by at most
``ρ_tube_k(−a_j)``. So ``a_j^T p(t) >= b_j``: the body ``p(t) + S`` does not overlap ``O_i`` on
the whole segment. The arena rows use the same argument with both adjacent tubes. An
obstacle is culled (its rows get ``−inf`` lower bounds) when one of its facets separates the
whole box ``p_0 ± v_max N h`` that the nominal path can reach, with ``cull_margin`` to spare.

Every returned input is verified: the inputs are clipped to ``U ⊖ W``, rolled out exactly
from ``x_0`` and the rollout is checked against every constraint (the QP is solved with its
inequality constraints tightened by ``constraint_tightening``, so the check needs no
tolerance apart from ``rest_tolerance`` on ``v_N``). A failed or unverified solve returns
the shifted previous plan (``fallback=True``), which ends at rest and was verified when it was
made; its inputs are those of the previous plan, padded with zero input.

Caveat: the guarantee covers the planned horizon; after a plan's horizon runs out (many
consecutive fallbacks) the robot rests under zero nominal input while actuation error keeps
acting, which no plan covers. Re-planning from a measured state is sound per segment only if
the new state satisfies the segment-0 constraints (otherwise the QP is infeasible and the
fallback, still sound, takes over).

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

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram, OsqpSolver, SolutionResult, SolverOptions

from nerfreach.errors import NerfreachError
from nerfreach.planning.separation import (
    InflatedObstacles,
    inflate_obstacles,
    select_separating_facets,
)

__all__ = [
    "MPC_PRESETS",
    "MpcProblem",
    "MpcSettings",
    "Plan",
    "rollout",
]


def _axis_directions() -> np.ndarray:
    """The 26 unit directions of faces, edges and corners of a cube."""
    grid = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"))
    directions = grid.reshape(3, -1).T.astype(float)
    directions = directions[np.any(directions != 0, axis=1)]
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)


@dataclass(frozen=True)
class MpcSettings:
    """Settings of the reachable-set MPC. Lengths in m, times in s. Immutable; validated.

    Use ``MpcSettings.preset(name)`` for the named presets in ``MPC_PRESETS`` and
    ``dataclasses.replace`` to change single fields.
    """

    horizon: int = 20
    """Number of control steps N in a plan (plan length N·time_step)."""
    time_step: float = 0.1
    """Control period h: the input is held constant over each step (zero-order hold)."""
    max_acceleration: float = 2.0
    """u_max: the input box U is |u_i| <= u_max per axis (m/s²)."""
    max_speed: float = 2.0
    """v_max: |v_i| <= v_max per axis at every step (hence between steps too)."""
    actuation_error: float = 0.05
    """w_max: half width of the actuation error box W; nominal inputs keep to U ⊖ W."""
    estimation_error_position: float = 0.01
    """Half width of the position part of the estimation error box E0 (used when the
    problem computes its own error sets)."""
    estimation_error_velocity: float = 0.01
    """Half width of the velocity part of E0 (m/s)."""
    goal_weight: float = 1.0
    """Weight of ||p_N + e − y||²: distance between the terminal reachable set and G."""
    running_goal_weight: float = 0.05
    """Weight of Σ_k ||p_k − y||² (k = 1..N): draws the whole plan toward the goal, so the
    robot does not dawdle while the terminal term is already small."""
    input_weight: float = 0.1
    """Weight of Σ_k ||u_k||² (effort; also keeps the QP strictly convex in u)."""
    velocity_weight: float = 0.0
    """Weight of Σ_k ||v_k||² (optional damping)."""
    goal_margin: float = 0.1
    """The goal point y is kept this far inside G (each facet moved in; capped at half the
    depth of G's vertex centroid), so the robot settles inside G rather than on its edge,
    where actuation error would push it in and out."""
    regularization_weight: float = 0.0
    """Weight of ||e||² + ||y − center(G)||². The goal term only sees p_N + e − y, so
    without it (e, y) are not unique; the small pull makes the QP strictly convex in them
    (OSQP converges much faster) and prefers the goal's center among equally good plans."""
    separation_margin: float | None = None
    """Per-axis chord-deviation bound used in ε = ||a||_1 · margin. None: the exact bound
    (u_max − w_max) h²/8. A larger value adds clearance; a smaller one is rejected."""
    constraint_tightening: float = 1e-2
    """Amount by which the QP's inequality rows (m, and m/s for speeds) are tightened, so
    that the exact check of the solver's answer passes despite solver tolerance."""
    rest_tolerance: float = 1e-3
    """Largest |v_N,i| accepted by the check of the terminal rest constraint (m/s)."""
    cull_margin: float = 0.5
    """Extra distance beyond the horizon's reach before an obstacle's rows are disabled."""
    initial_guess: str = "rest"
    """Reference path at the first tick: "rest" (stay at the start: always feasible when the
    start is) or "straight" (straight line toward the goal's center)."""
    solver_tolerance: float = 1e-3
    """OSQP eps_abs and eps_rel."""
    max_iterations: int = 400
    """OSQP max_iter."""
    accept_iteration_limit: bool = True
    """Accept an answer that stopped at ``max_iterations`` when its exact rollout passes every
    constraint check (the check, not the solver status, is what makes a plan safe)."""
    solver_options: tuple[tuple[str, float], ...] = ()
    """Extra OSQP options as (name, value) pairs, applied last (Drake 1.51 names, e.g.
    ("adaptive_rho_interval", 25)); integers are passed as int options."""

    def __post_init__(self) -> None:
        def check(condition: bool, name: str, expected: str) -> None:
            if not condition:
                value = getattr(self, name)
                raise NerfreachError(f"MpcSettings.{name}: expected {expected}, got {value!r}")

        def finite(value: Any) -> bool:
            return (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
            )

        check(
            isinstance(self.horizon, int) and not isinstance(self.horizon, bool),
            "horizon",
            "an integer",
        )
        check(self.horizon >= 1, "horizon", "an integer >= 1")
        check(finite(self.time_step) and self.time_step > 0, "time_step", "a number > 0")
        check(
            finite(self.max_acceleration) and self.max_acceleration > 0,
            "max_acceleration",
            "a number > 0",
        )
        check(finite(self.max_speed) and self.max_speed > 0, "max_speed", "a number > 0")
        check(
            finite(self.actuation_error) and self.actuation_error >= 0,
            "actuation_error",
            "a number >= 0",
        )
        check(
            self.actuation_error < self.max_acceleration,
            "actuation_error",
            f"less than max_acceleration = {self.max_acceleration} (U ⊖ W must be nonempty)",
        )
        for name in (
            "estimation_error_position",
            "estimation_error_velocity",
            "goal_weight",
            "running_goal_weight",
            "input_weight",
            "velocity_weight",
            "regularization_weight",
            "goal_margin",
            "constraint_tightening",
            "cull_margin",
        ):
            value = getattr(self, name)
            check(finite(value) and value >= 0, name, "a number >= 0")
        check(
            self.goal_weight > 0 or self.running_goal_weight > 0,
            "goal_weight",
            "goal_weight or running_goal_weight to be > 0",
        )
        check(
            finite(self.rest_tolerance) and self.rest_tolerance > 0,
            "rest_tolerance",
            "a number > 0",
        )
        if self.separation_margin is not None:
            check(
                finite(self.separation_margin)
                and self.separation_margin >= self.exact_chord_deviation - 1e-15,
                "separation_margin",
                f"None or a number >= (u_max − w_max) h²/8 = {self.exact_chord_deviation:.6g}",
            )
        check(
            self.initial_guess in ("rest", "straight"),
            "initial_guess",
            '"rest" or "straight"',
        )
        check(
            finite(self.solver_tolerance) and self.solver_tolerance > 0,
            "solver_tolerance",
            "a number > 0",
        )
        check(
            isinstance(self.max_iterations, int) and self.max_iterations >= 1,
            "max_iterations",
            "an integer >= 1",
        )

    @property
    def nominal_acceleration(self) -> float:
        """u_max − w_max: the per-axis bound on planned inputs (U ⊖ W)."""
        return self.max_acceleration - self.actuation_error

    @property
    def exact_chord_deviation(self) -> float:
        """(u_max − w_max) h²/8: per-axis deviation of a segment from its chord."""
        return (self.max_acceleration - self.actuation_error) * self.time_step**2 / 8.0

    @property
    def chord_deviation(self) -> float:
        """The per-axis chord margin in use (``separation_margin`` or the exact bound)."""
        if self.separation_margin is None:
            return self.exact_chord_deviation
        return float(self.separation_margin)

    @property
    def duration(self) -> float:
        """Plan length N h in seconds."""
        return self.horizon * self.time_step

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> MpcSettings:
        """One of ``MPC_PRESETS`` (``"default"``, ``"short_horizon"``, ``"precise"``,
        ``"no_error"``), optionally with fields overridden."""
        if name not in MPC_PRESETS:
            known = ", ".join(sorted(MPC_PRESETS))
            raise NerfreachError(f"MpcSettings preset: unknown name {name!r} (known: {known})")
        return replace(MPC_PRESETS[name], **overrides)


MPC_PRESETS: dict[str, MpcSettings] = {
    "default": MpcSettings(),
    "short_horizon": MpcSettings(horizon=10),
    "precise": MpcSettings(solver_tolerance=1e-7, constraint_tightening=1e-5),
    "no_error": MpcSettings(
        actuation_error=0.0, estimation_error_position=0.0, estimation_error_velocity=0.0
    ),
}


@dataclass(frozen=True)
class Plan:
    """One MPC plan (arrays are read-only).

    Attributes:
        success: the solve succeeded and its rollout passed every constraint check.
        positions: ``(N+1, 3)`` nominal positions p_0..p_N (exact rollout of ``inputs``).
        velocities: ``(N+1, 3)``.
        inputs: ``(N, 3)`` nominal accelerations; apply ``inputs[0]`` for one period.
        times: ``(N+1,)`` absolute times of the samples.
        solve_ms: wall time of the whole tick (selection, update, solve, check), in ms.
        fallback: this is the shifted previous plan (or a zero-input plan when there was
            none), because the solve failed or its answer did not pass the check.
        cost: the QP's optimal cost (NaN for a fallback).
        separating_facets: ``(N, M)`` int, the facet of each C-space obstacle imposed for
            each segment; −1 where the obstacle was culled.
        separating_normals: ``(N, M, 3)`` unit normals a of those facets.
        separating_offsets: ``(N, M)`` offsets: the plan satisfies
            ``a^T p_k >= offset`` and ``a^T p_{k+1} >= offset`` (inflated, untightened).
        active_obstacles: ``(M,)`` bool, False where culled.
        status: a short human-readable outcome.
        solver_ms: time inside ``OsqpSolver.Solve`` (ms).
        iterations: OSQP iterations (−1 when not solved).
    """

    success: bool
    positions: np.ndarray
    velocities: np.ndarray
    inputs: np.ndarray
    times: np.ndarray
    solve_ms: float
    fallback: bool
    cost: float
    separating_facets: np.ndarray
    separating_normals: np.ndarray
    separating_offsets: np.ndarray
    active_obstacles: np.ndarray
    status: str = ""
    solver_ms: float = 0.0
    iterations: int = -1

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @property
    def state(self) -> np.ndarray:
        """The plan's initial state [p_0; v_0]."""
        return np.concatenate([self.positions[0], self.velocities[0]])


def rollout(state: np.ndarray, inputs: np.ndarray, time_step: float) -> np.ndarray:
    """Exact zero-order-hold rollout of the 3-D double integrator.

    Args:
        state: ``(6,)`` initial [p; v].
        inputs: ``(K, 3)`` accelerations, each held for ``time_step``.
        time_step: h.

    Returns:
        ``(K+1, 6)`` states at the sample times.
    """
    state = np.asarray(state, dtype=float)
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 3)
    h = float(time_step)
    # v_k = v_0 + h Σ_{m<k} u_m ; p_k = p_0 + h Σ_{m<k} v_m + h²/2 Σ_{m<k} u_m
    velocities = state[3:] + h * np.vstack([np.zeros(3), np.cumsum(inputs, axis=0)])
    increments = h * velocities[:-1] + 0.5 * h * h * inputs
    positions = state[:3] + np.vstack([np.zeros(3), np.cumsum(increments, axis=0)])
    return np.hstack([positions, velocities])


def _as_polytope_arrays(value: Any, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A = getattr(value, "A", None)
    b = getattr(value, "b", None)
    vertices = getattr(value, "vertices", None)
    if A is None or b is None or vertices is None:
        raise NerfreachError(f"{name}: expected a nerfreach.geometry.Polytope")
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    vertices = np.asarray(vertices, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3 or vertices.ndim != 2 or vertices.shape[1] != 3:
        raise NerfreachError(f"{name}: expected a 3-D polytope, got dimension {A.shape[-1]}")
    norms = np.linalg.norm(A, axis=1)
    return A / norms[:, None], b / norms, vertices


class MpcProblem:
    """The reachable-set MPC, built once and updated in place each tick.

    Args:
        settings: the MPC settings.
        arena: Ω, a 3-D polytope (usually a box) that must contain the body at all times.
        body: S, the robot body in its own frame (origin at the state's position).
        goal: G, the goal polytope.
        obstacles: O_i, world-frame polytopes; C_i = O_i ⊕ (−S) are computed once here.
        error_sets: the error sets E(t_k), ``times == k·h`` for k = 0..N (an
            ``nerfreach.reach.ErrorSets``, or anything with ``times``,
            ``position_support(D) -> (N+1, k)`` and ``position_tube_support(D) -> (N, k)``).
            None: computed from the settings' error boxes by ``nerfreach.reach.error_sets``.
        rebuild_each_tick: build a fresh MathematicalProgram every tick (for comparison; the
            plan is the same).
        failure_injector: test hook ``tick_index -> bool``; True makes that tick's solve
            count as failed (the solver is not called).
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: Any,
        body: Any,
        goal: Any,
        obstacles: list[Any],
        error_sets: Any | None = None,
        *,
        rebuild_each_tick: bool = False,
        failure_injector: Callable[[int], bool] | None = None,
    ) -> None:
        if not isinstance(settings, MpcSettings):
            raise NerfreachError("settings: expected an MpcSettings")
        self._settings = settings
        self._rebuild_each_tick = bool(rebuild_each_tick)
        self._failure_injector = failure_injector
        N, h = settings.horizon, settings.time_step
        self._time_step = h
        self._horizon = N

        arena_A, arena_b, _ = _as_polytope_arrays(arena, "arena")
        _, _, body_vertices = _as_polytope_arrays(body, "body")
        goal_A, goal_b, goal_vertices = _as_polytope_arrays(goal, "goal")
        obstacles = list(obstacles)
        for i, obstacle in enumerate(obstacles):
            _as_polytope_arrays(obstacle, f"obstacles[{i}]")
        self._arena, self._body, self._goal = arena, body, goal
        self._obstacles = obstacles
        self._goal_center = goal_vertices.mean(axis=0)
        depth = float(np.min(goal_b - goal_A @ self._goal_center))
        self._goal_A = goal_A
        self._goal_b = goal_b - min(settings.goal_margin, 0.5 * max(depth, 0.0))

        if error_sets is None:
            error_sets = self._default_error_sets()
        times = np.asarray(getattr(error_sets, "times", None), dtype=float)
        if times.shape != (N + 1,) or not np.allclose(times, h * np.arange(N + 1), atol=1e-9):
            raise NerfreachError(
                f"error_sets: expected times k*{h} for k = 0..{N}, got {times.shape} samples"
            )
        self._error_sets = error_sets

        def tube_support(directions: np.ndarray) -> np.ndarray:
            values = np.asarray(error_sets.position_tube_support(directions), dtype=float)
            return values.reshape(N, len(directions))

        def margins(normals: np.ndarray) -> np.ndarray:
            return np.abs(normals).sum(axis=-1) * settings.chord_deviation

        self._margins = margins

        # C-space obstacles, once.
        from nerfreach.geometry import cspace_obstacle

        self._cspace = [cspace_obstacle(obstacle, body) for obstacle in obstacles]
        halfspaces = [(np.asarray(c.A), np.asarray(c.b)) for c in self._cspace]
        self._inflated: InflatedObstacles = inflate_obstacles(halfspaces, N, tube_support, margins)
        M = len(obstacles)
        self._num_obstacles = M
        # Culling threshold per facet: a^T p_0 > max_k offset + ||a||_1 v_max N h + margin.
        l1 = np.abs(self._inflated.normals).sum(axis=2)
        if M:
            self._cull_threshold = (
                self._inflated.offsets.max(axis=0)
                + l1 * settings.max_speed * settings.duration
                + settings.cull_margin
            )
        else:
            self._cull_threshold = np.zeros((0, 1))

        # Arena rows: a^T p_k <= b − h_S(a) − max(adjacent tube supports)(a) − ε(a).
        body_support = (arena_A @ body_vertices.T).max(axis=1)
        arena_tube = tube_support(arena_A)  # (N, F_arena)
        adjacent = np.vstack([arena_tube[:1], np.maximum(arena_tube[:-1], arena_tube[1:])])
        adjacent = np.vstack([adjacent, arena_tube[-1:]])
        self._arena_A = arena_A
        self._arena_limits = (arena_b - body_support - margins(arena_A))[None, :] - adjacent
        # Terminal error set template: d^T e <= ρ_{Π E(t_N)}(d).
        self._error_directions = _axis_directions()
        self._error_support = np.asarray(
            error_sets.position_support(self._error_directions), dtype=float
        ).reshape(N + 1, -1)[N]

        # Obstacle rows' fixed sparsity pattern: row 2(iN + k) + s, columns of p_{k+s}.
        rows, cols = [], []
        for i in range(M):
            for k in range(N):
                for s in range(2):
                    for d in range(3):
                        rows.append(2 * (i * N + k) + s)
                        cols.append(3 * (k + s) + d)
        self._num_obstacle_rows = 2 * N * M
        if M:
            marker = sp.coo_matrix(
                (np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                shape=(2 * N * M, 3 * (N + 1)),
            ).tocsc()
            self._obstacle_perm = marker.data.astype(int) - 1
            self._obstacle_indices = marker.indices.copy()
            self._obstacle_indptr = marker.indptr.copy()

        self._solver = OsqpSolver()
        self._options = SolverOptions()
        solver_id = self._solver.id()
        self._options.SetOption(solver_id, "warm_starting", 1)
        self._options.SetOption(solver_id, "polishing", 1)
        self._options.SetOption(solver_id, "verbose", 0)
        self._options.SetOption(solver_id, "eps_abs", settings.solver_tolerance)
        self._options.SetOption(solver_id, "eps_rel", settings.solver_tolerance)
        self._options.SetOption(solver_id, "max_iter", settings.max_iterations)
        for name, value in settings.solver_options:
            option = (
                int(value) if float(value).is_integer() and not isinstance(value, float) else value
            )
            self._options.SetOption(solver_id, name, option)

        self._previous: Plan | None = None
        self._previous_solution: np.ndarray | None = None
        self._tick = 0
        self._fallback_count = 0
        self._build_program()

    # ----------------------------------------------------------------- construction

    def _default_error_sets(self) -> Any:
        from nerfreach.reach import Box, LinearSystem, error_sets

        s = self._settings
        estimation = Box.symmetric(
            np.array([s.estimation_error_position] * 3 + [s.estimation_error_velocity] * 3)
        )
        actuation = Box.symmetric(np.full(3, s.actuation_error))
        return error_sets(
            LinearSystem.double_integrator(3), estimation, actuation, s.time_step, s.horizon
        )

    def _build_program(self) -> None:
        s = self._settings
        N, h, M = self._horizon, self._time_step, self._num_obstacles
        tight = s.constraint_tightening
        prog = MathematicalProgram()
        p = prog.NewContinuousVariables(N + 1, 3, "p")
        v = prog.NewContinuousVariables(N + 1, 3, "v")
        u = prog.NewContinuousVariables(N, 3, "u")
        y = prog.NewContinuousVariables(3, "y")
        e = prog.NewContinuousVariables(3, "e")
        self._num_vars = prog.num_vars()
        num_p = 3 * (N + 1)
        # Index arrays of each (row-major raveled) variable block in the decision vector.
        self._slices = {
            name: np.asarray(prog.FindDecisionVariableIndices(block.ravel()), dtype=int)
            for name, block in (("p", p), ("v", v), ("u", u), ("y", y), ("e", e))
        }

        # Dynamics (exact ZOH), one sparse equality over [p, v, u].
        rows, cols, vals = [], [], []
        r = 0
        for k in range(N):
            for d in range(3):
                pk, pk1 = 3 * k + d, 3 * (k + 1) + d
                vk, vk1 = num_p + 3 * k + d, num_p + 3 * (k + 1) + d
                uk = 2 * num_p + 3 * k + d
                rows += [r] * 4
                cols += [pk1, pk, vk, uk]
                vals += [1.0, -1.0, -h, -0.5 * h * h]
                r += 1
                rows += [r] * 3
                cols += [vk1, vk, uk]
                vals += [1.0, -1.0, -h]
                r += 1
        dynamics = sp.csc_matrix((vals, (rows, cols)), shape=(6 * N, 2 * num_p + 3 * N))
        dyn_vars = np.concatenate([p.ravel(), v.ravel(), u.ravel()])
        prog.AddLinearEqualityConstraint(dynamics, np.zeros(6 * N), dyn_vars)

        # Initial state: bounds updated every tick.
        self._initial_binding = prog.AddBoundingBoxConstraint(
            np.zeros(6), np.zeros(6), np.concatenate([p[0], v[0]])
        )
        u_nom = max(s.nominal_acceleration - tight, 0.5 * s.nominal_acceleration)
        prog.AddBoundingBoxConstraint(-u_nom, u_nom, u.ravel())
        if N >= 2:
            v_lim = max(s.max_speed - tight, 0.0)
            prog.AddBoundingBoxConstraint(-v_lim, v_lim, v[1:N].ravel())
        prog.AddBoundingBoxConstraint(0.0, 0.0, v[N])

        # Arena rows on every p_k.
        arena_rows = sp.kron(sp.identity(N + 1), sp.csr_matrix(self._arena_A)).tocsc()
        upper = (self._arena_limits - tight).ravel()
        prog.AddLinearConstraint(arena_rows, np.full(upper.shape, -np.inf), upper, p.ravel())

        # Goal point and terminal error point.
        prog.AddLinearConstraint(self._goal_A, np.full(len(self._goal_b), -np.inf), self._goal_b, y)
        prog.AddLinearConstraint(
            self._error_directions,
            np.full(len(self._error_support), -np.inf),
            self._error_support,
            e,
        )

        # Obstacle rows: coefficients and bounds set each tick.
        if M:
            data = np.zeros(len(self._obstacle_perm))
            A0 = sp.csc_matrix(
                (data, self._obstacle_indices, self._obstacle_indptr),
                shape=(2 * N * M, 3 * (N + 1)),
            )
            self._obstacle_binding = prog.AddLinearConstraint(
                A0,
                np.full(2 * N * M, -np.inf),
                np.full(2 * N * M, np.inf),
                p.ravel(),
            )
        else:
            self._obstacle_binding = None

        # Costs.
        eye = np.eye(3)
        if s.goal_weight > 0:
            # ||p_N + e − y||² over [p_N, e, y]
            G = np.hstack([eye, eye, -eye])
            prog.AddQuadraticCost(
                2 * s.goal_weight * G.T @ G, np.zeros(9), np.concatenate([p[N], e, y]), True
            )
        if s.running_goal_weight > 0:
            R = np.hstack([eye, -eye])
            Q = 2 * s.running_goal_weight * R.T @ R
            for k in range(1, N + 1):
                prog.AddQuadraticCost(Q, np.zeros(6), np.concatenate([p[k], y]), True)
        if s.input_weight > 0:
            prog.AddQuadraticCost(
                2 * s.input_weight * np.eye(3 * N), np.zeros(3 * N), u.ravel(), True
            )
        if s.regularization_weight > 0:
            weight = 2 * s.regularization_weight
            prog.AddQuadraticCost(weight * eye, np.zeros(3), e, True)
            prog.AddQuadraticCost(weight * eye, -weight * self._goal_center, y, True)
        if s.velocity_weight > 0:
            prog.AddQuadraticCost(
                2 * s.velocity_weight * np.eye(3 * N), np.zeros(3 * N), v[1:].ravel(), True
            )
        self._prog = prog

    # ----------------------------------------------------------------- properties

    @property
    def settings(self) -> MpcSettings:
        """The settings."""
        return self._settings

    @property
    def cspace_obstacles(self) -> list[Any]:
        """C_i = O_i ⊕ (−S), one per obstacle (uninflated)."""
        return list(self._cspace)

    @property
    def inflated_obstacles(self) -> InflatedObstacles:
        """The padded facet table with the per-segment inflated offsets."""
        return self._inflated

    @property
    def arena_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, limits)``: the arena rows ``A p_k <= limits[k]`` (untightened), k = 0..N."""
        return self._arena_A, self._arena_limits

    @property
    def terminal_error_template(self) -> tuple[np.ndarray, np.ndarray]:
        """``(D, ρ)``: the template of Π E(t_N) that the error point e keeps to."""
        return self._error_directions, self._error_support

    @property
    def error_sets(self) -> Any:
        """The error sets in use."""
        return self._error_sets

    @property
    def fallback_count(self) -> int:
        """How many ticks returned a fallback plan."""
        return self._fallback_count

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
        """The MathematicalProgram (for inspection)."""
        return self._prog

    def reset(self) -> None:
        """Forgets the previous plan (the next tick starts from the initial guess)."""
        self._previous = None
        self._previous_solution = None

    # ----------------------------------------------------------------- the tick

    def active_obstacles(self, position: np.ndarray) -> np.ndarray:
        """``(M,)`` bool: False for obstacles that the horizon cannot reach from ``position``."""
        if self._num_obstacles == 0:
            return np.zeros(0, dtype=bool)
        heights = self._inflated.normals @ np.asarray(position, dtype=float)
        return ~np.any(heights > self._cull_threshold, axis=1)

    def initial_state_violations(self, state: np.ndarray) -> list[str]:
        """Names of the segment-0 constraints that ``state`` itself violates (its position
        is fixed, so any of these makes the QP infeasible). Empty means a valid start."""
        state = self._check_state(state)
        position = state[:3]
        problems = []
        arena_slack = self._arena_limits[0] - self._arena_A @ position
        if np.any(arena_slack < 0):
            problems.append(f"arena (by {-arena_slack.min():.4g} m)")
        if self._num_obstacles:
            heights = self._inflated.normals @ position - self._inflated.offsets[0]
            best = heights.max(axis=1)
            for i in np.flatnonzero(best < 0):
                problems.append(f"obstacles[{i}] (by {-best[i]:.4g} m)")
        return problems

    def _check_state(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=float)
        if state.shape != (6,) or not np.all(np.isfinite(state)):
            raise NerfreachError(f"state: expected 6 finite numbers [p; v], got {state.shape}")
        return state

    def _shifted(self, plan: Plan, shift: int) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1, 6) and inputs (N, 3) of ``plan`` advanced by ``shift`` steps,
        padded with zero input (exact rollout)."""
        N = self._horizon
        shift = min(max(shift, 0), N)
        inputs = np.vstack([plan.inputs[shift:], np.zeros((shift, 3))])
        start = np.concatenate([plan.positions[shift], plan.velocities[shift]])
        return rollout(start, inputs, self._time_step), inputs

    def _shift_of(self, time: float) -> int:
        assert self._previous is not None
        return int(round((time - self._previous.times[0]) / self._time_step))

    def _reference(self, state: np.ndarray, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference positions (N+1, 3) for the facet selection and a warm start vector."""
        N, h = self._horizon, self._time_step
        guess = np.zeros(self._num_vars)
        sl = self._slices
        if self._previous is not None and self._shift_of(time) >= 0:
            states, inputs = self._shifted(self._previous, self._shift_of(time))
            positions = states[:, :3].copy()
            guess[sl["v"]] = states[:, 3:].ravel()
            guess[sl["u"]] = inputs.ravel()
            if self._previous_solution is not None:
                guess[sl["y"]] = self._previous_solution[sl["y"]]
                guess[sl["e"]] = self._previous_solution[sl["e"]]
            else:
                guess[sl["y"]] = self._goal_center
        else:
            positions = np.repeat(state[None, :3], N + 1, axis=0)
            if self._settings.initial_guess == "straight":
                offset = self._goal_center - state[:3]
                distance = float(np.linalg.norm(offset))
                if distance > 0:
                    reach = 0.5 * self._settings.max_speed * h * np.arange(N + 1)
                    fraction = np.minimum(1.0, reach / distance)
                    positions = state[:3] + fraction[:, None] * offset
            guess[sl["y"]] = self._goal_center
        positions[0] = state[:3]
        guess[sl["p"]] = positions.ravel()
        guess[sl["v"][:3]] = state[3:]
        return positions, guess

    def solve(self, state: np.ndarray, time: float = 0.0) -> Plan:
        """Plans from ``state`` (``[p; v]``, shape (6,)) at absolute time ``time`` (s).

        Returns a verified plan, or the fallback (shifted previous plan) with
        ``fallback=True``. Consecutive calls are expected ``time_step`` apart; the shift of
        the previous plan is ``round((time − previous.times[0]) / time_step)``.
        """
        start = _time.perf_counter()
        state = self._check_state(state)
        time = float(time)
        s = self._settings
        N, M, h = self._horizon, self._num_obstacles, self._time_step
        if self._previous is not None and self._shift_of(time) < 0:
            self.reset()
        tick = self._tick
        self._tick += 1

        reference, guess = self._reference(state, time)
        active = self.active_obstacles(state[:3])
        selection = select_separating_facets(self._inflated, reference)

        if self._rebuild_each_tick:
            self._build_program()
        if M:
            coefficients = np.broadcast_to(
                selection.normals.transpose(1, 0, 2)[:, :, None, :], (M, N, 2, 3)
            ).ravel()
            A = sp.csc_matrix(
                (coefficients[self._obstacle_perm], self._obstacle_indices, self._obstacle_indptr),
                shape=(2 * N * M, 3 * (N + 1)),
            )
            lower = np.repeat(selection.offsets.T, 2, axis=1) + s.constraint_tightening
            lower[~active] = -np.inf
            self._obstacle_binding.evaluator().UpdateCoefficients(
                A, lower.ravel(), np.full(2 * N * M, np.inf)
            )
        self._initial_binding.evaluator().set_bounds(state, state)

        facets = np.where(active[None, :], selection.indices, -1)
        status = ""
        solver_ms = 0.0
        iterations = -1
        plan: Plan | None = None
        if self._failure_injector is not None and self._failure_injector(tick):
            status = "injected failure"
        else:
            solve_start = _time.perf_counter()
            result = self._solver.Solve(self._prog, guess, self._options)
            solver_ms = 1e3 * (_time.perf_counter() - solve_start)
            try:
                iterations = int(result.get_solver_details().iter)
            except Exception:  # pragma: no cover - details always exist for OSQP
                iterations = -1
            outcome = result.get_solution_result()
            accepted = result.is_success() or (
                s.accept_iteration_limit and outcome == SolutionResult.kIterationLimit
            )
            if not accepted:
                status = f"solver: {outcome.name}"
            else:
                solution = result.GetSolution()
                inputs = solution[self._slices["u"]].reshape(N, 3)
                # Remove the solver's residual in v_N = v_0 + h Σ u_k (spread evenly; the QP's
                # input bounds are tightened so this stays inside U ⊖ W), then clip.
                residual = state[3:] + h * inputs.sum(axis=0)
                inputs = np.clip(
                    inputs - residual / (N * h),
                    -s.nominal_acceleration,
                    s.nominal_acceleration,
                )
                states = rollout(state, inputs, h)
                problems = self._violations(states, inputs, selection, active)
                if problems:
                    status = "check failed: " + "; ".join(problems[:3])
                else:
                    plan = Plan(
                        success=True,
                        positions=states[:, :3],
                        velocities=states[:, 3:],
                        inputs=inputs,
                        times=time + h * np.arange(N + 1),
                        solve_ms=1e3 * (_time.perf_counter() - start),
                        fallback=False,
                        cost=float(result.get_optimal_cost()),
                        separating_facets=facets,
                        separating_normals=selection.normals,
                        separating_offsets=selection.offsets,
                        active_obstacles=active,
                        status="solved" if result.is_success() else "iteration limit; checked",
                        solver_ms=solver_ms,
                        iterations=iterations,
                    )
                    self._previous_solution = solution
        if plan is None:
            plan = self._fallback(state, time, start, status, solver_ms, iterations)
        self._previous = plan
        return plan

    def _fallback(
        self,
        state: np.ndarray,
        time: float,
        start: float,
        status: str,
        solver_ms: float,
        iterations: int,
    ) -> Plan:
        self._fallback_count += 1
        N, M, h = self._horizon, self._num_obstacles, self._time_step
        previous = self._previous
        if previous is not None and self._shift_of(time) >= 0:
            shift = min(self._shift_of(time), N)
            states, inputs = self._shifted(previous, shift)

            def pad(array: np.ndarray) -> np.ndarray:
                rest = np.repeat(array[-1:], shift, axis=0)
                return np.concatenate([array[shift:], rest], axis=0)

            facets = pad(previous.separating_facets)
            normals = pad(previous.separating_normals)
            offsets = pad(previous.separating_offsets)
            active = previous.active_obstacles.copy()
            status = f"{status}; fallback: previous plan shifted by {shift}"
        else:
            inputs = np.zeros((N, 3))
            states = rollout(state, inputs, h)
            facets = np.full((N, M), -1)
            normals = np.zeros((N, M, 3))
            offsets = np.full((N, M), -np.inf)
            active = np.zeros(M, dtype=bool)
            status = f"{status}; fallback: no previous plan, zero input"
        return Plan(
            success=False,
            positions=states[:, :3],
            velocities=states[:, 3:],
            inputs=inputs,
            times=time + h * np.arange(N + 1),
            solve_ms=1e3 * (_time.perf_counter() - start),
            fallback=True,
            cost=float("nan"),
            separating_facets=facets,
            separating_normals=normals,
            separating_offsets=offsets,
            active_obstacles=active,
            status=status,
            solver_ms=solver_ms,
            iterations=iterations,
        )

    def _violations(
        self, states: np.ndarray, inputs: np.ndarray, selection: Any, active: np.ndarray
    ) -> list[str]:
        """Exact check of a rolled-out plan against the untightened constraints."""
        s = self._settings
        positions, velocities = states[:, :3], states[:, 3:]
        problems = []
        if not np.all(np.isfinite(states)):
            return ["non-finite plan"]
        if np.any(np.abs(inputs) > s.nominal_acceleration):
            problems.append("input bound")
        if np.any(np.abs(velocities[1:]) > s.max_speed):
            problems.append("speed bound")
        if np.any(np.abs(velocities[-1]) > s.rest_tolerance):
            problems.append(f"terminal rest ({np.abs(velocities[-1]).max():.3g} m/s)")
        arena = positions @ self._arena_A.T - self._arena_limits
        if np.any(arena > 0):
            problems.append(f"arena (by {arena.max():.3g} m)")
        if self._num_obstacles and np.any(active):
            heights = np.einsum("kid,kd->ki", selection.normals, positions[:-1])
            heights_next = np.einsum("kid,kd->ki", selection.normals, positions[1:])
            slack = np.minimum(heights, heights_next) - selection.offsets
            worst = slack[:, active].min()
            if worst < 0:
                problems.append(f"separating half-space (by {-worst:.3g} m)")
        return problems
