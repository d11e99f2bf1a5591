"""Reachable-set model predictive control for a translating robot among polytopes (DESIGN §6).

The problem is pure (matrices in, plan out) and is built once as a Drake
``MathematicalProgram`` solved by OSQP; every tick only updates coefficients and bounds in
place, warm-started from the shifted previous plan.

Solver backends (``MpcSettings.solver_backend``): the program is the single definition of
the QP. The default ``"osqp"`` backend reads it once into one persistent OSQP workspace
(``nerfreach.planning.osqp_workspace``), updated in place and warm-started from the shifted
previous solution each tick; the program itself is brought up to date lazily
(``MpcProblem.program``). ``"drake"`` calls Drake's ``OsqpSolver`` on the program, which in
Drake 1.51 sets OSQP up anew on every solve and ignores the initial guess. Both use the same
OSQP options, and every answer of either goes through the same exact check below.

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

Target tracking (optional; ``MpcProblem(..., target_tracking=True)``): ``solve(state, time,
target=r)`` makes the goal terms pull toward the point ``r`` instead of the goal point y,
``goal_weight ||p_N − r||² + running_goal_weight Σ_{k=1..N} ||p_k − r||²`` (same weights;
y and e then only keep to their sets), for a global guide's carrot
(``nerfreach.planning.guide``); ``target=None`` is the objective above. Only the objective
changes: every constraint, the check of each answer and the fallback are the same. The
program holds both sets of cost terms; a tick sets their coefficients (``UpdateCoefficients``;
for the persistent workspace P's values at a mode switch, q each tracking tick). Without
``target_tracking`` the program is exactly the one above.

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
tolerance apart from ``rest_tolerance`` on ``v_N``). OSQP's stopping rule scales with the
size of the rows (absolute positions, several metres), so at the default tolerance a
"solved" answer, and more so an iteration-limit one, can still violate a row by more than
the tightening; such an answer is refined once (warm-started from it, at
``refinement_tolerance`` with polishing) and checked again; only a refined answer that
still fails is refused.

A failed or unverified solve returns a fallback (``fallback=True``): while the last
verified plan lasts, that plan shifted to the current time (it ends at rest and was verified
when it was made; its inputs are applied open-loop, its error tube covers the deviation);
after it has run out, a position hold at its rest point ``p_hold`` from the measured state
(``nerfreach.planning.hold``; a hold at the current position when no plan was ever
verified). ``MpcProblem.hold_envelope`` bounds ``|p − p_hold|`` per axis for all later time;
the last segment of every plan is inflated by that box as well as by the tube
(``hold_terminal_margin``), so a robot whose solves keep failing stays collision-free
indefinitely, not just for one horizon.

Caveat: re-planning from a measured state is sound per segment only if the new state
satisfies the segment-0 constraints (otherwise the QP is infeasible and the fallback, still
sound, takes over). The hold's bound has assumptions of its own (``nerfreach.planning.hold``).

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

import functools
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram, OsqpSolver, SolutionResult, SolverOptions

from nerfreach.errors import NerfreachError
from nerfreach.planning.hold import HoldEnvelope, hold_envelope, hold_input
from nerfreach.planning.osqp_workspace import (
    OsqpWorkspace,
    QpAnswer,
    RowBlock,
    osqp_options,
    program_costs,
    refinement_overrides,
)
from nerfreach.planning.separation import (
    InflatedObstacles,
    inflate_obstacles,
    select_separating_facets,
)
from nerfreach.planning.settings import MpcSettings, Plan

__all__ = [
    "MpcProblem",
    "rollout",
]


def _axis_directions() -> np.ndarray:
    """The 26 unit directions of faces, edges and corners of a cube."""
    grid = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"))
    directions = grid.reshape(3, -1).T.astype(float)
    directions = directions[np.any(directions != 0, axis=1)]
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)


def _same_target(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b))


def rollout(state: np.ndarray, inputs: np.ndarray, time_step: float) -> np.ndarray:
    """Exact zero-order-hold rollout of the 3-D double integrator.

    Args:
        state: ``(6,)`` initial [p; v].
        inputs: ``(K, 3)`` accelerations, each held for ``time_step``.
        time_step: h.

    Returns:
        ``(K+1, 6)`` states at the sample times.
    """
    state = np.asarray(state, dtype=float).reshape(6)
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 3)
    transfer = _rollout_matrix(len(inputs), float(time_step))
    return (transfer @ np.concatenate([state, inputs.ravel()])).reshape(-1, 6)


@functools.lru_cache(maxsize=64)
def _rollout_matrix(num_steps: int, h: float) -> np.ndarray:
    """``T`` with ``rollout(x0, u, h).ravel() == T @ [x0; u.ravel()]``: the closed form
    ``v_k = v_0 + h Σ_{m<k} u_m``, ``p_k = p_0 + k h v_0 + h² Σ_{m<k} (k − m − ½) u_m``."""
    eye = np.eye(3)
    transfer = np.zeros((num_steps + 1, 6, 6 + 3 * num_steps))
    for k in range(num_steps + 1):
        transfer[k, :3, :3] = eye
        transfer[k, :3, 3:6] = k * h * eye
        transfer[k, 3:, 3:6] = eye
        for m in range(k):
            transfer[k, :3, 6 + 3 * m : 9 + 3 * m] = (k - m - 0.5) * h * h * eye
            transfer[k, 3:, 6 + 3 * m : 9 + 3 * m] = h * eye
    transfer = transfer.reshape(6 * (num_steps + 1), 6 + 3 * num_steps)
    transfer.flags.writeable = False
    return transfer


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
        rebuild_each_tick: build a fresh MathematicalProgram every tick (for comparison). With
            the "drake" backend the plan is the same; with "osqp" this also sets up a fresh
            workspace each tick (new scaling and rho), so plans agree within the solver
            tolerance.
        failure_injector: test hook ``tick_index -> bool``; True makes that tick's solve
            count as failed (the solver is not called).
        target_tracking: also build the target terms, so that ``solve`` accepts a
            ``target`` (see the module docstring). False: the program has none.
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
        target_tracking: bool = False,
    ) -> None:
        if not isinstance(settings, MpcSettings):
            raise NerfreachError("settings: expected an MpcSettings")
        self._settings = settings
        self._target_tracking = bool(target_tracking)
        self._target: np.ndarray | None = None
        self._program_target: np.ndarray | None = None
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

        self._hold_envelope = self._make_hold_envelope(error_sets)
        hold_box = self._hold_envelope.position_bound if settings.hold_terminal_margin else None

        def tube_support(directions: np.ndarray) -> np.ndarray:
            values = np.asarray(error_sets.position_tube_support(directions), dtype=float)
            values = values.reshape(N, len(directions)).copy()
            if hold_box is not None:
                # Last segment: also the hold's envelope around the rest point (a box).
                values[-1] = np.maximum(values[-1], np.abs(directions) @ hold_box)
            return values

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
        self._obstacle_rows = np.asarray(rows, dtype=int)
        self._obstacle_cols = np.asarray(cols, dtype=int)
        if M:
            marker = sp.coo_matrix(
                (np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                shape=(2 * N * M, 3 * (N + 1)),
            ).tocsc()
            self._obstacle_perm = marker.data.astype(int) - 1
            self._obstacle_indices = marker.indices.copy()
            self._obstacle_indptr = marker.indptr.copy()

        self._osqp_options = osqp_options(settings)
        self._refinement_overrides = refinement_overrides(settings)
        self._solver = OsqpSolver()
        self._options = SolverOptions()
        self._refinement_options = SolverOptions()
        solver_id = self._solver.id()
        for name, value in self._osqp_options.items():
            self._options.SetOption(solver_id, name, value)
        for name, value in {**self._osqp_options, **self._refinement_overrides}.items():
            self._refinement_options.SetOption(solver_id, name, value)
        self._workspace: OsqpWorkspace | None = None
        self._program_update: tuple[Any, Any, np.ndarray] | None = None
        self._previous_duals: tuple[float, np.ndarray, np.ndarray] | None = None

        self._previous: Plan | None = None
        self._last_verified: Plan | None = None
        self._hold_point: np.ndarray | None = None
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

    def _make_hold_envelope(self, error_sets: Any) -> HoldEnvelope:
        """The hold's envelope, started from E(t_N) of the error sets (plus the rest
        tolerance on v_N), with the settings' estimation error at every tick."""
        s = self._settings
        N = self._horizon
        axes = np.vstack([np.eye(3), -np.eye(3)])
        position = np.asarray(error_sets.position_support(axes), dtype=float).reshape(N + 1, 6)
        r_p = np.maximum(position[N, :3], position[N, 3:])
        full_support = getattr(error_sets, "support", None)
        if callable(full_support):
            lifted = np.hstack([np.zeros((6, 3)), axes])  # velocity directions in [p; v]
            velocity = np.asarray(full_support(lifted), dtype=float).reshape(N + 1, 6)
            r_v = np.maximum(velocity[N, :3], velocity[N, 3:])
        else:  # double integrator with the settings' error boxes
            r_v = np.full(3, s.estimation_error_velocity + s.actuation_error * s.duration)
        stiffness, damping = s.hold_gains
        return hold_envelope(
            stiffness,
            damping,
            s.time_step,
            r_p,
            r_v + s.rest_tolerance,
            s.actuation_error,
            s.estimation_error_position,
            s.estimation_error_velocity,
            max_input=s.nominal_acceleration,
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
        blocks = [
            RowBlock(
                "dynamics",
                prog.AddLinearEqualityConstraint(dynamics, np.zeros(6 * N), dyn_vars),
                ((N, 6), 0),
            )
        ]

        # Initial state: bounds updated every tick.
        self._initial_binding = prog.AddBoundingBoxConstraint(
            np.zeros(6), np.zeros(6), np.concatenate([p[0], v[0]])
        )
        blocks.append(RowBlock("initial", self._initial_binding))
        u_nom = max(s.nominal_acceleration - tight, 0.5 * s.nominal_acceleration)
        blocks.append(
            RowBlock("inputs", prog.AddBoundingBoxConstraint(-u_nom, u_nom, u.ravel()), ((N, 3), 0))
        )
        if N >= 2:
            v_lim = max(s.max_speed - tight, 0.0)
            binding = prog.AddBoundingBoxConstraint(-v_lim, v_lim, v[1:N].ravel())
            blocks.append(RowBlock("speeds", binding, ((N - 1, 3), 0)))
        blocks.append(RowBlock("rest", prog.AddBoundingBoxConstraint(0.0, 0.0, v[N])))

        # Arena rows on every p_k.
        arena_rows = sp.kron(sp.identity(N + 1), sp.csr_matrix(self._arena_A)).tocsc()
        upper = (self._arena_limits - tight).ravel()
        binding = prog.AddLinearConstraint(
            arena_rows, np.full(upper.shape, -np.inf), upper, p.ravel()
        )
        blocks.append(RowBlock("arena", binding, ((N + 1, len(self._arena_A)), 0)))

        # Goal point and terminal error point.
        binding = prog.AddLinearConstraint(
            self._goal_A, np.full(len(self._goal_b), -np.inf), self._goal_b, y
        )
        blocks.append(RowBlock("goal", binding))
        binding = prog.AddLinearConstraint(
            self._error_directions,
            np.full(len(self._error_support), -np.inf),
            self._error_support,
            e,
        )
        blocks.append(RowBlock("terminal_error", binding))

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
            blocks.append(RowBlock("obstacles", self._obstacle_binding, ((M, N, 2), 1)))
        else:
            self._obstacle_binding = None

        # Costs.
        eye = np.eye(3)
        goal_costs = []  # (binding, Q): the goal terms, zeroed while a target is tracked
        if s.goal_weight > 0:
            # ||p_N + e − y||² over [p_N, e, y]
            G = np.hstack([eye, eye, -eye])
            Q = 2 * s.goal_weight * G.T @ G
            binding = prog.AddQuadraticCost(Q, np.zeros(9), np.concatenate([p[N], e, y]), True)
            goal_costs.append((binding, Q))
        if s.running_goal_weight > 0:
            R = np.hstack([eye, -eye])
            Q = 2 * s.running_goal_weight * R.T @ R
            for k in range(1, N + 1):
                binding = prog.AddQuadraticCost(Q, np.zeros(6), np.concatenate([p[k], y]), True)
                goal_costs.append((binding, Q))
        self._goal_costs = goal_costs
        self._target_binding = None
        if self._target_tracking:
            # Σ_k w_k ||p_k − r||² over p_1..p_N (w_k: running weight, plus the terminal one at
            # N), zero until a target is given. Its Hessian lies on diagonal entries that the
            # goal terms already fill, so the workspace's P keeps its pattern.
            weights = np.full(N, s.running_goal_weight)
            weights[-1] += s.goal_weight
            self._target_weights = weights
            self._target_binding = prog.AddQuadraticCost(
                np.zeros((3 * N, 3 * N)), np.zeros(3 * N), p[1:].ravel(), True
            )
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
        self._row_blocks = blocks
        self._program_target = None
        self._workspace_tracking = False
        if s.solver_backend == "osqp":
            self._workspace = OsqpWorkspace(
                prog,
                blocks,
                (self._obstacle_rows, self._obstacle_cols) if M else None,
                self._osqp_options,
            )
            if self._target_tracking:
                # Both objectives read from the program: the goal one as set up, the target
                # one (at r = 0; q and the constant are affine in r) after switching the
                # terms' coefficients, then back.
                self._goal_objective = program_costs(prog)
                self._set_program_target(np.zeros(3))
                self._target_objective = program_costs(prog)
                self._set_program_target(None)

    def _set_program_target(self, target: np.ndarray | None) -> None:
        """Sets the goal and target terms' coefficients in the program (``target=None``: the
        goal terms as built, the target terms zero)."""
        scale = 1.0 if target is None else 0.0
        for binding, Q in self._goal_costs:
            binding.evaluator().UpdateCoefficients(scale * Q, np.zeros(len(Q)), 0.0, True)
        if self._target_binding is not None:
            N = self._horizon
            if target is None:
                Q, b, c = np.zeros((3 * N, 3 * N)), np.zeros(3 * N), 0.0
            else:
                weights = self._target_weights
                Q = np.diag(np.repeat(2.0 * weights, 3))
                b = (-2.0 * weights[:, None] * target[None, :]).ravel()
                c = float(weights.sum() * (target @ target))
            self._target_binding.evaluator().UpdateCoefficients(Q, b, c, True)
        self._program_target = None if target is None else target.copy()

    def _set_workspace_target(self, target: np.ndarray | None) -> None:
        """Writes the objective for ``target`` into the persistent workspace (P's values only
        when the mode changes; q and the constant each tracking tick)."""
        workspace = self._workspace
        if target is None:
            if self._workspace_tracking:
                workspace.set_costs(*self._goal_objective)
                self._workspace_tracking = False
            return
        P, q, constant = self._target_objective
        weights = self._target_weights
        q = q.copy()
        q[self._slices["p"][3:]] += (-2.0 * weights[:, None] * target[None, :]).ravel()
        constant = constant + float(weights.sum() * (target @ target))
        if self._workspace_tracking:
            workspace.set_linear_cost(q, constant)
        else:
            workspace.set_costs(P, q, constant)
            self._workspace_tracking = True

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
        return self._last_verified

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
        """The MathematicalProgram (for inspection), holding the last tick's coefficients
        and bounds; it is the single definition of the QP that both backends solve."""
        if self._program_update is not None:
            self._update_program(*self._program_update)
            self._program_update = None
        if not _same_target(self._program_target, self._target):
            self._set_program_target(self._target)
        return self._prog

    @property
    def solver_backend(self) -> str:
        """``"osqp"`` (persistent workspace) or ``"drake"`` (Drake's OsqpSolver)."""
        return self._settings.solver_backend

    def reset(self) -> None:
        """Forgets the previous plan (the next tick starts from the initial guess)."""
        self._previous = None
        self._last_verified = None
        self._hold_point = None
        self._previous_solution = None
        self._previous_duals = None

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

    def solve(self, state: np.ndarray, time: float = 0.0, target: np.ndarray | None = None) -> Plan:
        """Plans from ``state`` (``[p; v]``, shape (6,)) at absolute time ``time`` (s).

        Returns a verified plan, or the fallback (the last verified plan shifted, then a
        position hold; see the module docstring) with ``fallback=True``. Consecutive calls
        are expected ``time_step`` apart; the shift of a plan is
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
        self._target = target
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
        coefficients = lower = None
        if M:
            # Rows 2(iN + k) + s hold a_ik^T p_{k+s}: coefficients in (i, k, s, d) order.
            coefficients = np.broadcast_to(
                selection.normals.transpose(1, 0, 2)[:, :, None, :], (M, N, 2, 3)
            ).ravel()
            lower = np.repeat(selection.offsets.T, 2, axis=1) + s.constraint_tightening
            lower[~active] = -np.inf
            lower = lower.ravel()
        workspace = self._workspace
        if workspace is None:
            self._update_program(coefficients, lower, state)
            if self._target_tracking and not _same_target(self._program_target, target):
                self._set_program_target(target)
        else:
            if self._target_tracking:
                self._set_workspace_target(target)
            # The program itself is brought up to date only when it is looked at.
            self._program_update = (coefficients, lower, state)
            if M:
                workspace.set_obstacle_coefficients(coefficients)
                workspace.lower[workspace.block_rows["obstacles"]] = lower
            initial_rows = workspace.block_rows["initial"]
            workspace.lower[initial_rows] = state
            workspace.upper[initial_rows] = state

        facets = np.where(active[None, :], selection.indices, -1)
        status = ""
        solver_ms = 0.0
        iterations = -1
        plan: Plan | None = None
        if self._failure_injector is not None and self._failure_injector(tick):
            status = "injected failure"
        else:
            solve_start = _time.perf_counter()
            answer = self._solve_qp(guess, time, selection.indices, active)
            iterations = answer.iterations
            outcome, status = self._checked(answer, state, selection, active)
            if (
                outcome is None
                and s.refinement_iterations > 0
                and answer.solution is not None
                and (answer.solved or answer.iteration_limit)
            ):
                # The answer is not usable as it stands (typically a row violated by about the
                # solver tolerance, see ``MpcSettings.refinement_iterations``): continue from
                # it at a tighter tolerance, with polishing, and check again.
                refined = self._solve_qp(guess, time, selection.indices, active, answer)
                iterations += max(refined.iterations, 0)
                outcome, refined_status = self._checked(refined, state, selection, active)
                if outcome is None:
                    status = f"{status}; refinement: {refined_status}"
                else:
                    answer, status = refined, f"refined; {refined_status}"
            solver_ms = 1e3 * (_time.perf_counter() - solve_start)
            if outcome is not None:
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
                    separating_normals=selection.normals,
                    separating_offsets=selection.offsets,
                    active_obstacles=active,
                    status=status,
                    solver_ms=solver_ms,
                    iterations=iterations,
                )
                self._previous_solution = answer.solution
                self._last_verified = plan
                self._hold_point = None
                if answer.duals is not None:
                    self._previous_duals = (
                        time,
                        answer.duals,
                        selection.indices.copy(),
                        active.copy(),
                    )
        if plan is None:
            plan = self._fallback(state, time, start, status, solver_ms, iterations)
        self._previous = plan
        return plan

    def _checked(
        self, answer: QpAnswer, state: np.ndarray, selection: Any, active: np.ndarray
    ) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
        """``((states, inputs), status)`` when the answer's exact rollout passes every check,
        else ``(None, why)``. The inputs are clipped to U ⊖ W and rolled out from ``state``."""
        s = self._settings
        N, h = self._horizon, self._time_step
        accepted = answer.solution is not None and (
            answer.solved or (s.accept_iteration_limit and answer.iteration_limit)
        )
        if not accepted:
            return None, f"solver: {answer.status}"
        inputs = answer.solution[self._slices["u"]].reshape(N, 3)
        # Remove the solver's residual in v_N = v_0 + h Σ u_k (spread evenly; the QP's input
        # bounds are tightened so this stays inside U ⊖ W), then clip.
        residual = state[3:] + h * inputs.sum(axis=0)
        inputs = np.clip(
            inputs - residual / (N * h), -s.nominal_acceleration, s.nominal_acceleration
        )
        states = rollout(state, inputs, h)
        problems = self._violations(states, inputs, selection, active)
        if problems:
            return None, "check failed: " + "; ".join(problems[:3])
        return (states, inputs), ("solved" if answer.solved else "iteration limit; checked")

    def _update_program(
        self, coefficients: np.ndarray | None, lower: np.ndarray | None, state: np.ndarray
    ) -> None:
        """Writes a tick's obstacle rows and initial state into the MathematicalProgram."""
        N, M = self._horizon, self._num_obstacles
        if M:
            A = sp.csc_matrix(
                (coefficients[self._obstacle_perm], self._obstacle_indices, self._obstacle_indptr),
                shape=(2 * N * M, 3 * (N + 1)),
            )
            self._obstacle_binding.evaluator().UpdateCoefficients(
                A, lower, np.full(2 * N * M, np.inf)
            )
        self._initial_binding.evaluator().set_bounds(state, state)

    def _solve_qp(
        self,
        guess: np.ndarray,
        time: float,
        facets: np.ndarray,
        active: np.ndarray,
        refine: QpAnswer | None = None,
    ) -> QpAnswer:
        """Solves the tick's QP with the configured backend; with ``refine`` (an earlier
        answer of this tick), the refinement solve: warm-started from it, at
        ``refinement_tolerance`` with polishing."""
        workspace = self._workspace
        if workspace is None:
            options = self._options if refine is None else self._refinement_options
            result = self._solver.Solve(self._prog, guess, options)
            try:
                iterations = int(result.get_solver_details().iter)
            except Exception:  # pragma: no cover - details always exist for OSQP
                iterations = -1
            outcome = result.get_solution_result()
            return QpAnswer(
                solution=result.GetSolution(),
                duals=None,
                cost=float(result.get_optimal_cost()),
                iterations=iterations,
                solved=result.is_success(),
                iteration_limit=outcome == SolutionResult.kIterationLimit,
                status=outcome.name,
            )
        if refine is not None:
            return workspace.solve(refine.solution, refine.duals, self._refinement_overrides)
        if not self._settings.warm_start:
            return workspace.solve(None, None)
        return workspace.solve(guess, self._shifted_duals(time, facets, active))

    def _shifted_duals(
        self, time: float, facets: np.ndarray, active: np.ndarray
    ) -> np.ndarray | None:
        """The last solve's duals moved to ``time``; an obstacle row's dual is kept only where
        the same facet of the same (active) obstacle is imposed again."""
        if self._previous_duals is None or self._workspace is None:
            return None
        N = self._horizon
        then, duals, old_facets, old_active = self._previous_duals
        shift = int(round((time - then) / self._time_step))
        if shift < 0 or shift > N:
            return None
        shifted = self._workspace.shift_duals(duals, shift)
        if self._num_obstacles:
            moved = np.full_like(old_facets, -2)
            moved[: N - shift] = old_facets[shift:]
            keep = (moved == facets) & (active & old_active)[None, :]  # (N, M)
            rows = self._workspace.block_rows["obstacles"]
            shifted[rows] *= np.repeat(keep.T, 2, axis=1).ravel()
        return shifted

    def _fallback(
        self,
        state: np.ndarray,
        time: float,
        start: float,
        status: str,
        solver_ms: float,
        iterations: int,
    ) -> Plan:
        """The last verified plan shifted to ``time`` while it lasts, then a position hold at
        its rest point (see ``hold_envelope``); a hold at the current position when no plan
        was ever verified."""
        self._fallback_count += 1
        N, M, h = self._horizon, self._num_obstacles, self._time_step
        verified = self._last_verified
        shift = -1
        if verified is not None:
            shift = int(round((time - verified.times[0]) / h))
        hold_point = None
        if verified is not None and 0 <= shift < N:
            states, inputs = self._shifted(verified, shift)
            status = f"{status}; fallback: last verified plan shifted by {shift}"
        elif verified is not None and shift >= N:
            hold_point = verified.positions[-1].copy()
            states, inputs = self._hold_rollout(state, hold_point)
            status = (
                f"{status}; fallback: position hold at the last verified plan's rest point, "
                f"{shift - N} ticks past its end"
            )
        else:
            if self._hold_point is None:
                self._hold_point = state[:3].copy()
            hold_point = self._hold_point.copy()
            states, inputs = self._hold_rollout(state, hold_point)
            status = f"{status}; fallback: no verified plan, position hold"
        if verified is not None and shift >= 0:
            step = min(shift, N)

            def pad(array: np.ndarray) -> np.ndarray:
                rest = np.repeat(array[-1:], step, axis=0)
                return np.concatenate([array[step:], rest], axis=0)

            facets = pad(verified.separating_facets)
            normals = pad(verified.separating_normals)
            offsets = pad(verified.separating_offsets)
            active = verified.active_obstacles.copy()
        else:
            facets = np.full((N, M), -1)
            normals = np.zeros((N, M, 3))
            offsets = np.full((N, M), -np.inf)
            active = np.zeros(M, dtype=bool)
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
            hold_point=hold_point,
        )

    def _hold_rollout(
        self, state: np.ndarray, hold_point: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1, 6) and inputs (N, 3) of the hold law in closed loop from ``state``
        (nominal: no error); only ``inputs[0]``, the law at the measured state, is applied."""
        s = self._settings
        N, h = self._horizon, self._time_step
        stiffness, damping = s.hold_gains
        states = np.empty((N + 1, 6))
        inputs = np.empty((N, 3))
        states[0] = state
        for k in range(N):
            inputs[k] = hold_input(
                states[k], hold_point, stiffness, damping, s.nominal_acceleration
            )
            states[k + 1] = rollout(states[k], inputs[k][None], h)[-1]
        return states, inputs

    def _violations(
        self, states: np.ndarray, inputs: np.ndarray, selection: Any, active: np.ndarray
    ) -> list[str]:
        """Exact check of a rolled-out plan against the untightened constraints."""
        s = self._settings
        positions, velocities = states[:, :3], states[:, 3:]
        problems = []
        if not np.isfinite(states).all():
            return ["non-finite plan"]
        if np.abs(inputs).max() > s.nominal_acceleration:
            problems.append("input bound")
        if np.abs(velocities[1:]).max() > s.max_speed:
            problems.append("speed bound")
        rest = np.abs(velocities[-1]).max()
        if rest > s.rest_tolerance:
            problems.append(f"terminal rest ({rest:.3g} m/s)")
        arena = (positions @ self._arena_A.T - self._arena_limits).max()
        if arena > 0:
            problems.append(f"arena (by {arena:.3g} m)")
        if self._num_obstacles and active.any():
            # heights[k, i, s] = a_ki^T p_{k+s}: both ends of every segment, one batched product.
            ends = np.stack((positions[:-1], positions[1:]), axis=2)  # (N, 3, 2)
            heights = np.matmul(selection.normals, ends)  # (N, M, 2)
            slack = np.minimum(heights[..., 0], heights[..., 1]) - selection.offsets
            worst = slack[:, active].min()
            if worst < 0:
                problems.append(f"separating half-space (by {-worst:.3g} m)")
        return problems
