"""The MPC's quadratic program: built once as a Drake MathematicalProgram, updated per tick.

``MpcProgram`` holds the single definition of the QP (DESIGN §6) and its solver backends
(``MpcSettings.solver_backend``):

* ``"osqp"`` (default): the program's matrices are read once into one persistent OSQP
  workspace (``nerfreach.planning.osqp_workspace``), updated in place and warm-started from
  the shifted previous primal and dual solution each tick; the MathematicalProgram itself is
  brought up to date lazily (``MpcProgram.program``).
* ``"drake"``: Drake's ``OsqpSolver`` on the MathematicalProgram (Drake 1.51 sets OSQP up anew
  on every solve and ignores the initial guess).
* ``"cvxpy"``: ``nerfreach.planning.cvxpy_backend.solve_qp_cvxpy(P, q, A, l, u)`` on the same
  stacked matrices as the workspace (``MpcProgram.qp_matrices``).

Per tick, with ``x_0 = [p_0; v_0]`` the current state::

    minimize    goal_weight ||p_N − c_G||²    + running_goal_weight Σ_{k=1..N} ||p_k − y||²
              + input_weight Σ_k ||u_k||²     + velocity_weight Σ_k ||v_k||²
    subject to  p_{k+1} = p_k + h v_k + h²/2 u_k,  v_{k+1} = v_k + h u_k   (exact ZOH)
                |u_k,i| <= u_max − w_max            (u ∈ U ⊖ W, room for actuation error)
                |v_k,i| <= v_max (k = 1..N−1),  v_N = 0   (terminal rest)
                y ∈ G,  e ∈ Π E(t_N)               (c_G: G's Chebyshev centre)
                a^T p_k <= arena limit_k(a)        for each arena facet a
                a_rk^T p_k >= l_rk,  a_rk^T p_{k+1} >= l_rk   (the tick's separation rows)

Positions are centred on the tick's measured position ``c = p_0``: the program's variables are
``p̃_k = p_k − c`` and ``ỹ = y − c`` (velocities, inputs and e as they are), so every row's
value is a displacement of at most the horizon's reach rather than an absolute coordinate.
OSQP's stopping rule scales with the largest row value (``eps_abs + eps_rel ·
max(||Ax||∞, ||z||∞)``), so far from the origin uncentred answers miss the exact check by
about the tightening and need the refinement; centred, they rarely do. Each tick writes the
bounds that depend on c (initial state, arena, goal, separation rows) and the linear cost
terms (regularization, target); the answer's ``p̃`` and ``ỹ`` are shifted back by c.

The separation rows (``R`` rows per segment, coefficients and lower bounds set each tick) are
the obstacle facets of mode ``"facets"`` or the region rows of mode ``"corridor"``
(``nerfreach.planning.constraints``); a row with ``l = −inf`` is inactive. Every inequality
row is tightened by ``constraint_tightening`` (the exact check of ``plan_check`` is not).

Warm start: the primal from the shifted previous plan; the duals shifted along the horizon
(``OsqpWorkspace.shift_duals``). In mode ``"corridor"`` the duals start at zero (``shift_duals``
gives None; the separation rows' duals are zeroed whatever the caller passes) and each solve
starts from the options' rho (OSQP's default 0.1) rather than the one the adaptive rule left:
the active region rows sit at the plan's end, which moves with the horizon rather than with
time, so shifted region-row duals are worse than none, and the other rows' shifted duals
gain nothing over zero. Only the warm start changes; the answer is checked as
before. Also in mode ``"corridor"``, of two equal region rows on the
same point (segments k−1 and k in one region, both on ``p_k``) the weaker is dropped from the
QP (``drop_repeated_rows``). In mode ``"facets"`` neither change gave a clear gain, so it
keeps the shifted duals and every row.

Target tracking (``target_tracking=True``): ``set_target(r)`` makes the goal terms pull toward
the point ``r`` instead, ``goal_weight ||p_N − r||² + running_goal_weight Σ_k ||p_k − r||²``
(y and e then only keep to their sets). The program holds both sets of cost terms; a switch
sets their coefficients (``UpdateCoefficients``; for the workspace P's values at a mode
switch, q each tracking tick).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram, OsqpSolver, SolutionResult, SolverOptions

from nerfreach.errors import NerfreachError
from nerfreach.planning.osqp_workspace import (
    SEPARATION_BLOCK,
    OsqpWorkspace,
    QpAnswer,
    RowBlock,
    osqp_options,
    program_costs,
    refinement_overrides,
)
from nerfreach.planning.separation_block import (
    INACTIVE_ROW_BOUND,
    drop_repeated_rows,
    separation_pattern,
)
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "INACTIVE_ROW_BOUND",
    "NON_FINAL_ITERATION_FRACTION",
    "MpcProgram",
    "QpMatrices",
    "drop_repeated_rows",
    "separation_pattern",
]

NON_FINAL_ITERATION_FRACTION = 0.5
"""Share of ``MpcSettings.max_iterations`` that a solve with ``final=False`` may use (another
row set follows it this tick): nearly every route-reference solve that gives a verified plan
takes at most half the iterations, and those that reach the cap are almost all infeasible
assignments that fail the check."""


@dataclass(frozen=True)
class QpMatrices:
    """The tick's QP as OSQP takes it: minimize ``0.5 x'Px + q'x + constant`` subject to
    ``l <= A x <= u`` (P: upper triangle, CSC)."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    lower: np.ndarray
    upper: np.ndarray
    constant: float


class MpcProgram:
    """The MPC's QP for one problem: variables, fixed rows, per-tick rows, costs, backends.

    Args:
        settings: the MPC settings (horizon, weights, bounds, tightening, backend).
        arena_rows: ``(A, limits)``: ``A p_k <= limits[k]`` for k = 0..N (untightened).
        goal_rows: ``(A, b)``: the goal point y keeps to ``A y <= b``.
        goal_center: c_G, G's Chebyshev centre: the terminal goal term's point (the
            regularization pulls y toward it too).
        error_template: ``(D, ρ)``: the terminal error point e keeps to ``D e <= ρ``.
        separation_rows: ``R``, rows per segment of the separation block (0: none).
        target_tracking: also build the target cost terms.
        answer_hook: test hook applied to every backend answer before it is returned.
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena_rows: tuple[np.ndarray, np.ndarray],
        goal_rows: tuple[np.ndarray, np.ndarray],
        goal_center: np.ndarray,
        error_template: tuple[np.ndarray, np.ndarray],
        separation_rows: int,
        *,
        target_tracking: bool = False,
        answer_hook: Callable[[QpAnswer], QpAnswer] | None = None,
    ) -> None:
        self._settings = settings
        self._horizon = settings.horizon
        self._arena_A, self._arena_limits = arena_rows
        self._goal_A, self._goal_b = goal_rows
        self._goal_center = np.asarray(goal_center, dtype=float)
        self._error_directions, self._error_support = error_template
        self._num_separation = int(separation_rows)
        self._target_tracking = bool(target_tracking)
        self._answer_hook = answer_hook
        self._pattern = separation_pattern(self._num_separation, self._horizon)
        self._osqp_options = osqp_options(settings)
        self._refinement_overrides = refinement_overrides(settings)
        self._non_final_overrides: dict[str, float | int] = {
            "max_iter": max(1, int(NON_FINAL_ITERATION_FRACTION * settings.max_iterations))
        }
        # Mode "corridor" (see the module docstring): no dual warm start, each solve from the
        # options' rho, repeated and unreachable region rows dropped, no arena rows.
        self._corridor = settings.mode == "corridor"
        self._solver = OsqpSolver()
        self._options = SolverOptions()
        self._refinement_options = SolverOptions()
        solver_id = self._solver.id()
        for name, value in self._osqp_options.items():
            self._options.SetOption(solver_id, name, value)
        for name, value in {**self._osqp_options, **self._refinement_overrides}.items():
            self._refinement_options.SetOption(solver_id, name, value)
        self._cvxpy_solve: Callable[..., QpAnswer] | None = None
        if settings.solver_backend == "cvxpy":
            try:
                from nerfreach.planning.cvxpy_backend import solve_qp_cvxpy
            except ImportError as error:
                raise NerfreachError(
                    'MpcSettings.solver_backend: "cvxpy" needs nerfreach.planning.cvxpy_backend '
                    f'and the cvxpy package ({error}); use "osqp" or "drake"'
                ) from error
            self._cvxpy_solve = solve_qp_cvxpy
        self._target: np.ndarray | None = None
        self._program_target: np.ndarray | None = None
        self._pending: tuple[np.ndarray | None, np.ndarray | None, np.ndarray] | None = None
        self._center = np.zeros(3)
        self._beyond_reach: str | None = None
        self._reach_terms: tuple[np.ndarray, ...] | None = None
        self.build()

    # ----------------------------------------------------------------- construction

    def build(self) -> None:
        """Builds a fresh MathematicalProgram (and workspace): every row at its build value."""
        s = self._settings
        N, h, R = self._horizon, s.time_step, self._num_separation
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
            # Twice the tightening: the exact rollout of the inputs accumulates the solver's
            # dynamics residuals along the horizon, so answers at full speed otherwise miss
            # the check's speed bound by a few mm/s and need the refinement.
            v_lim = max(s.max_speed - 2.0 * tight, 0.0)
            binding = prog.AddBoundingBoxConstraint(-v_lim, v_lim, v[1:N].ravel())
            blocks.append(RowBlock("speeds", binding, ((N - 1, 3), 0)))
        blocks.append(RowBlock("rest", prog.AddBoundingBoxConstraint(0.0, 0.0, v[N])))

        # Arena rows on every p_k (mode "corridor": implied by the region rows, see
        # ``arena_in_qp``).
        upper = (self._arena_limits - tight).ravel()
        self._arena_upper = upper
        self._arena_binding = None
        if self.arena_in_qp:
            arena_rows = sp.kron(sp.identity(N + 1), sp.csr_matrix(self._arena_A)).tocsc()
            self._arena_binding = prog.AddLinearConstraint(
                arena_rows, np.full(upper.shape, -np.inf), upper, p.ravel()
            )
            layout = ((N + 1, len(self._arena_A)), 0)
            blocks.append(RowBlock("arena", self._arena_binding, layout))

        # Goal point and terminal error point.
        self._goal_binding = prog.AddLinearConstraint(
            self._goal_A, np.full(len(self._goal_b), -np.inf), self._goal_b, y
        )
        blocks.append(RowBlock("goal", self._goal_binding))
        binding = prog.AddLinearConstraint(
            self._error_directions,
            np.full(len(self._error_support), -np.inf),
            self._error_support,
            e,
        )
        blocks.append(RowBlock("terminal_error", binding))

        # Separation rows: coefficients and lower bounds set each tick.
        self._separation_binding = None
        if R:
            pattern_rows, pattern_cols = self._pattern
            marker = sp.coo_matrix(
                (np.arange(1, len(pattern_rows) + 1, dtype=float), (pattern_rows, pattern_cols)),
                shape=(2 * N * R, num_p),
            ).tocsc()
            self._separation_perm = marker.data.astype(int) - 1
            self._separation_indices = marker.indices.copy()
            self._separation_indptr = marker.indptr.copy()
            A0 = sp.csc_matrix(
                (np.zeros(len(pattern_rows)), self._separation_indices, self._separation_indptr),
                shape=(2 * N * R, num_p),
            )
            self._separation_binding = prog.AddLinearConstraint(
                A0, np.full(2 * N * R, -np.inf), np.full(2 * N * R, np.inf), p.ravel()
            )
            blocks.append(RowBlock(SEPARATION_BLOCK, self._separation_binding, ((R, N, 2), 1)))

        # Costs.
        eye = np.eye(3)
        goal_costs = []  # (binding, Q): the goal terms, zeroed while a target is tracked
        self._terminal_binding = None
        if s.goal_weight > 0:
            # ||p_N − c_G||² over p_N (``MpcSettings.goal_weight``); its linear term follows
            # the tick's centring (``_terminal_linear``).
            Q = 2 * s.goal_weight * eye
            constant = s.goal_weight * float(self._goal_center @ self._goal_center)
            binding = prog.AddQuadraticCost(Q, -Q @ self._goal_center, constant, p[N], True)
            self._terminal_binding = binding
            goal_costs.append((binding, Q))
        if s.running_goal_weight > 0:
            Rm = np.hstack([eye, -eye])
            Q = 2 * s.running_goal_weight * Rm.T @ Rm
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
        self._regularization_binding = None
        if s.regularization_weight > 0:
            weight = 2 * s.regularization_weight
            prog.AddQuadraticCost(weight * eye, np.zeros(3), e, True)
            self._regularization_binding = prog.AddQuadraticCost(
                weight * eye, -weight * self._goal_center, y, True
            )
        if s.velocity_weight > 0:
            prog.AddQuadraticCost(
                2 * s.velocity_weight * np.eye(3 * N), np.zeros(3 * N), v[1:].ravel(), True
            )
        self._prog = prog
        self._row_blocks = tuple(blocks)
        self._program_target = None
        self._workspace_tracking = False
        self._pending = None
        self._workspace: OsqpWorkspace | None = None
        self._program_center = np.zeros(3)
        if s.solver_backend in ("osqp", "cvxpy"):
            self._workspace = OsqpWorkspace(
                prog, list(blocks), self._pattern if R else None, self._osqp_options
            )
            # Both objectives read from the program at c = 0: the goal one as set up, the
            # target one (at r = 0; q and the constant are affine in r and c) after switching
            # the terms' coefficients, then back.
            self._goal_objective = program_costs(prog)
            if self._target_tracking:
                self._set_program_target(np.zeros(3))
                self._target_objective = program_costs(prog)
                self._set_program_target(None)

    # ----------------------------------------------------------------- per tick

    @property
    def num_vars(self) -> int:
        """Number of decision variables."""
        return self._num_vars

    @property
    def num_separation_rows(self) -> int:
        """``R``: separation rows per segment."""
        return self._num_separation

    @property
    def arena_in_qp(self) -> bool:
        """Whether the QP has the arena rows. Mode "corridor" with region rows leaves them
        out: every region lies in Ω ⊖ S (the corridor's contract: Iris grows each region
        inside the free arena), and the Pontryagin difference is monotone, so a point in a
        region shrunk by a segment's tube and chord margin is in Ω ⊖ S shrunk by the same,
        i.e. meets the arena rows of that segment; ``p_k`` meets the region rows of both
        adjacent segments, which is what the arena rows ask of it. Fewer rows for OSQP (fewer
        iterations); the exact check
        still tests every arena row, so a region outside the arena costs availability (the
        fallback), never safety."""
        return not (self._corridor and self._num_separation > 0)

    def variable_indices(self, name: str) -> np.ndarray:
        """Indices in the decision vector of the variable block ``name`` ("p", "v", "u", "y",
        "e"; each raveled row-major, e.g. ``p`` as ``(N+1, 3)``)."""
        if name not in self._slices:
            raise NerfreachError(f"variable: expected one of {sorted(self._slices)}, got {name!r}")
        return self._slices[name]

    @property
    def row_blocks(self) -> tuple[RowBlock, ...]:
        """The program's constraint bindings, in the order of the stacked rows."""
        return self._row_blocks

    def set_tick(
        self, coefficients: np.ndarray | None, lower: np.ndarray | None, state: np.ndarray
    ) -> None:
        """Writes a tick's separation rows (``coefficients`` in the pattern's ``(r, k, s, d)``
        order, ``lower`` per row in absolute coordinates, tightened; None when ``R == 0``),
        the initial state, the bounds centred on its position, and the costs (with the
        target of ``set_target``)."""
        center = np.asarray(state[:3], dtype=float).copy()
        self._center = center
        self._beyond_reach = None
        if self._num_separation and coefficients is not None and lower is not None:
            lower = lower - coefficients.reshape(-1, 3) @ center
            if self._corridor:  # mode "corridor" (see the module docstring)
                lower = drop_repeated_rows(coefficients, lower, self._num_separation, self._horizon)
                self._beyond_reach = self._unreachable_row(coefficients, lower, state)
        workspace = self._workspace
        if workspace is None:
            self._update_program(coefficients, lower, state)
            return
        self._pending = (coefficients, lower, state)  # the program, when looked at
        if self._num_separation and coefficients is not None and lower is not None:
            if self._corridor:
                # Inactive rows (dropped, unreachable, padding) as zero rows with a finite
                # bound (see INACTIVE_ROW_BOUND): the same QP, and no row changes its kind.
                inactive = np.isneginf(lower)
                coefficients = np.where(np.repeat(inactive, 3), 0.0, coefficients)
                lower = np.where(inactive, -INACTIVE_ROW_BOUND, lower)
            workspace.set_separation_coefficients(coefficients)
            workspace.lower[workspace.block_slices[SEPARATION_BLOCK]] = lower
        initial = workspace.block_slices["initial"]
        workspace.lower[initial] = workspace.upper[initial] = self._initial_bounds(state)
        if self._arena_binding is not None:
            workspace.upper[workspace.block_slices["arena"]] = self._centered_arena_upper(center)
        workspace.upper[workspace.block_slices["goal"]] = self._goal_b - self._goal_A @ center
        self._write_workspace_costs()

    def set_target(self, target: np.ndarray | None) -> None:
        """Sets the point the goal terms pull toward (None: the goal set), in absolute
        coordinates; it takes effect with the next ``set_tick``."""
        if target is not None and not self._target_tracking:
            raise NerfreachError("target: this MpcProblem was built without target_tracking=True")
        self._target = None if target is None else np.asarray(target, dtype=float).copy()

    def centered(self, vector: np.ndarray) -> np.ndarray:
        """A decision vector in absolute coordinates (p, y) moved to the tick's centred ones."""
        out = np.array(vector, dtype=float)
        out[self._slices["p"]] -= np.tile(self._center, self._horizon + 1)
        out[self._slices["y"]] -= self._center
        return out

    def absolute(self, solution: np.ndarray) -> np.ndarray:
        """An answer's decision vector with p and y moved back to absolute coordinates."""
        out = np.array(solution, dtype=float)
        out[self._slices["p"]] += np.tile(self._center, self._horizon + 1)
        out[self._slices["y"]] += self._center
        return out

    def solve(
        self,
        guess: np.ndarray,
        duals: np.ndarray | None,
        refine: QpAnswer | None = None,
        *,
        final: bool = True,
    ) -> QpAnswer:
        """Solves the tick's QP with the configured backend, warm-started from ``guess`` and
        ``duals`` (the persistent workspace only); with ``refine`` (an earlier answer of this
        tick), the refinement solve: warm-started from it, at ``refinement_tolerance`` with
        polishing. ``final=False``: another row set follows this tick if this one gives no
        verified plan, so the solve stops at ``NON_FINAL_ITERATION_FRACTION`` of
        ``max_iterations`` (osqp and cvxpy backends): such a QP is often infeasible, and OSQP
        spends its whole budget before saying so."""
        if self._beyond_reach is not None and refine is None:
            # No plan that the exact check could accept exists: the QP is not solved.
            return QpAnswer(
                solution=None,
                duals=None,
                cost=float("inf"),
                iterations=0,
                solved=False,
                iteration_limit=False,
                status=f"infeasible (not solved): {self._beyond_reach}",
            )
        answer = self._solve(self.centered(guess), duals, refine, final)
        if not final and refine is None and answer.solved and answer.status != "OSQP_SOLVED":
            # Stopped at the cap with OSQP's low-accuracy test passed ("solved inaccurate"):
            # an iteration-limit answer, so that the caller tries the next row set instead of
            # refining this one (the check still accepts it if it passes).
            cap = int(self._non_final_overrides["max_iter"])
            if answer.iterations >= cap:
                answer.solved, answer.iteration_limit = False, True
        if self._answer_hook is not None:
            answer = self._answer_hook(answer)
        return answer

    def _solve(
        self,
        guess: np.ndarray,
        duals: np.ndarray | None,
        refine: QpAnswer | None,
        final: bool = True,
    ) -> QpAnswer:
        workspace = self._workspace
        cap = None if final or refine is not None else self._non_final_overrides
        if self._cvxpy_solve is not None:
            qp = self.qp_matrices()
            options = dict(self._osqp_options)
            if refine is not None:
                options.update(self._refinement_overrides)
            if cap is not None:
                options.update(cap)
            answer = self._cvxpy_solve(
                qp.P,
                qp.q,
                qp.A,
                qp.lower,
                qp.upper,
                eps_abs=float(options["eps_abs"]),
                eps_rel=float(options["eps_rel"]),
                max_iter=int(options["max_iter"]),
                polish=bool(options["polishing"]),
            )
            answer.cost = float(answer.cost) + qp.constant
            return answer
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
            return workspace.solve(None, None, cap, reset_rho=self._corridor)
        if duals is not None and self._num_separation:
            rows = workspace.block_slices[SEPARATION_BLOCK]
            duals = duals.copy()
            if self._corridor:
                duals[rows] = 0.0
            else:
                duals[rows][np.isneginf(workspace.lower[rows])] = 0.0  # inactive rows (a view)
        return workspace.solve(guess, duals, cap, reset_rho=self._corridor)

    def shift_duals(self, duals: np.ndarray, shift: int) -> np.ndarray | None:
        """``duals`` of a solve ``shift`` steps ago moved along the horizon (None without a
        persistent workspace)."""
        if self._workspace is None or self._corridor:
            return None  # mode "corridor": no dual warm start (see the module docstring)
        return self._workspace.shift_duals(duals, shift)

    def separation_row_indices(self) -> np.ndarray:
        """Indices of the separation rows in the stacked constraints (empty without any)."""
        if self._workspace is None or not self._num_separation:
            return np.zeros(0, dtype=int)
        return self._workspace.block_rows[SEPARATION_BLOCK]

    # ----------------------------------------------------------------- inspection

    @property
    def program(self) -> MathematicalProgram:
        """The MathematicalProgram, holding the last tick's coefficients and bounds; it is the
        single definition of the QP that every backend solves."""
        if self._pending is not None:
            self._update_program(*self._pending)
            self._pending = None
        return self._prog

    def qp_matrices(self) -> QpMatrices:
        """The tick's stacked QP (P, q, A, l, u, constant), rows in ``row_blocks`` order, as
        the persistent workspace holds it (read from the program for the "drake" backend)."""
        workspace = self._workspace
        if workspace is None:
            prog = self.program
            workspace = OsqpWorkspace(
                prog,
                list(self._row_blocks),
                self._pattern if self._num_separation else None,
                self._osqp_options,
            )
            if self._num_separation:
                binding = self._separation_binding
                assert binding is not None
                matrix = binding.evaluator().get_sparse_A().tocsc()
                workspace.set_separation_coefficients(
                    np.asarray(matrix[self._pattern[0], self._pattern[1]]).ravel()
                )
        return QpMatrices(
            P=workspace.P(),
            q=workspace.q(),
            A=workspace.A(),
            lower=workspace.lower.copy(),
            upper=workspace.upper.copy(),
            constant=workspace.cost_constant,
        )

    # ----------------------------------------------------------------- helpers

    def _unreachable_row(
        self, coefficients: np.ndarray, lower: np.ndarray, state: np.ndarray
    ) -> str | None:
        """A description of a separation row that no plan the exact check accepts can meet
        (None: every row is within reach); ``lower`` centred and tightened.

        A checked plan has ``|u_k,i| <= u_max − w_max`` and ``|v_k,i| <= v_max`` (k >= 1) and
        starts at the measured state, so ``p̃_j = p_j − p_0`` lies per axis in
        ``j h v̂_0 ± (u_max − w_max) h² j²/2`` (exact ZOH: ``Σ_{m<j} (j − m − ½) = j²/2``) and
        in ``± (h (|v̂_0,i| + v_max)/2 + (j − 1) h v_max)`` (``p_{m+1} − p_m = h (v_m +
        v_{m+1})/2``). A row ``a^T p̃_j >= l`` whose maximum over that box is below the
        untightened ``l − constraint_tightening`` fails the check for every such plan: such
        an assignment (typically one that enters a region the robot cannot reach in time)
        is refused at once instead of spending OSQP's iterations on an infeasible QP."""
        s = self._settings
        N, R, h = self._horizon, self._num_separation, s.time_step
        if self._reach_terms is None:
            # Per row end (k, s), the point p_j with j = k + s: j h, the box half-widths
            # from the inputs, and the speed bound's part that does not depend on v̂_0.
            j = (np.arange(N)[:, None] + np.arange(2)[None, :]).reshape(-1, 1).astype(float)
            moved = j >= 1
            self._reach_terms = (
                j * h,
                0.5 * s.nominal_acceleration * h * h * j * j,
                np.where(moved, 0.5 * h * s.max_speed + (j - 1) * h * s.max_speed, 0.0),
                np.where(moved, 0.5 * h, 0.0),
            )
        jh, half, speed_base, speed_slope = self._reach_terms
        velocity = np.asarray(state[3:], dtype=float)
        middle = jh * velocity  # (2N, 3)
        speed = speed_base + speed_slope * np.abs(velocity)
        low = np.maximum(middle - half, -speed)
        high = np.minimum(middle + half, speed)
        normals = coefficients.reshape(R, 2 * N, 3)
        # max of a^T x over the box [low, high] (per row end): a^T centre + |a|^T half-width
        best = np.einsum("rpd,pd->rp", normals, 0.5 * (low + high))
        best += np.einsum("rpd,pd->rp", np.abs(normals), 0.5 * (high - low))
        gap = best.ravel() - (lower - s.constraint_tightening)
        worst = int(np.argmin(gap))
        if gap[worst] >= 0:
            return None
        r, rest = divmod(worst, 2 * N)
        return f"row {r} of segment {rest // 2} beyond reach by {-gap[worst]:.3g} m"

    def _initial_bounds(self, state: np.ndarray) -> np.ndarray:
        """[p̃_0; v_0] = [0; v̂_0]."""
        return np.concatenate([np.zeros(3), np.asarray(state[3:], dtype=float)])

    def _centered_arena_upper(self, center: np.ndarray) -> np.ndarray:
        return self._arena_upper - np.tile(self._arena_A @ center, self._horizon + 1)

    def _update_program(
        self, coefficients: np.ndarray | None, lower: np.ndarray | None, state: np.ndarray
    ) -> None:
        """Writes a tick's separation rows (centred lower bounds), the initial state, the
        centred arena and goal bounds and the costs into the MathematicalProgram."""
        N, R = self._horizon, self._num_separation
        center = np.asarray(state[:3], dtype=float)
        if R and coefficients is not None and lower is not None:
            assert self._separation_binding is not None
            A = sp.csc_matrix(
                (
                    coefficients[self._separation_perm],
                    self._separation_indices,
                    self._separation_indptr,
                ),
                shape=(2 * N * R, 3 * (N + 1)),
            )
            self._separation_binding.evaluator().UpdateCoefficients(
                A, lower, np.full(2 * N * R, np.inf)
            )
        bounds = self._initial_bounds(state)
        self._initial_binding.evaluator().set_bounds(bounds, bounds)
        if self._arena_binding is not None:
            self._arena_binding.evaluator().UpdateUpperBound(self._centered_arena_upper(center))
        self._goal_binding.evaluator().UpdateUpperBound(self._goal_b - self._goal_A @ center)
        if self._regularization_binding is not None:
            weight = 2 * self._settings.regularization_weight
            self._regularization_binding.evaluator().UpdateCoefficients(
                weight * np.eye(3), -weight * (self._goal_center - center), 0.0, True
            )
        self._program_center = center.copy()
        target = None if self._target is None else self._target - center
        if self._target_tracking and not _same_target(self._program_target, target):
            self._set_program_target(target)
        elif self._program_target is None and self._terminal_binding is not None:
            Q = 2 * self._settings.goal_weight * np.eye(3)
            self._terminal_binding.evaluator().UpdateCoefficients(Q, *self._terminal_terms(), True)

    def _terminal_terms(self) -> tuple[np.ndarray, float]:
        """The linear coefficients and the constant of ``goal_weight ||p̃_N − (c_G − c)||²``
        at the program's centre c."""
        offset = self._goal_center - self._program_center
        weight = self._settings.goal_weight
        return -2 * weight * offset, weight * float(offset @ offset)

    def _set_program_target(self, target: np.ndarray | None) -> None:
        """Sets the goal and target terms' coefficients in the program (``target=None``: the
        goal terms as built, the target terms zero)."""
        scale = 1.0 if target is None else 0.0
        for binding, Q in self._goal_costs:
            terminal = binding is self._terminal_binding
            linear, constant = self._terminal_terms() if terminal else (np.zeros(len(Q)), 0.0)
            binding.evaluator().UpdateCoefficients(
                scale * Q, scale * linear, scale * constant, True
            )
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

    def _write_workspace_costs(self) -> None:
        """Writes the tick's objective into the persistent workspace: the goal or the target
        one (P's values only when that changes), with the linear terms of the centre
        (regularization) and of the target ``r − c`` (q and the constant each tick)."""
        workspace = self._workspace
        assert workspace is not None
        center = self._center
        tracking = self._target is not None
        P, q, constant = self._target_objective if tracking else self._goal_objective
        q = q.copy()
        if self._settings.regularization_weight > 0:
            q[self._slices["y"]] += 2 * self._settings.regularization_weight * center
        if not tracking:  # the terminal term's linear part and constant at c (built at c = 0)
            weight = self._settings.goal_weight
            q[self._slices["p"][3 * self._horizon :]] += 2 * weight * center
            offset = self._goal_center - center
            constant += weight * float(offset @ offset - self._goal_center @ self._goal_center)
        if tracking:
            assert self._target is not None
            target = self._target - center
            weights = self._target_weights
            q[self._slices["p"][3:]] += (-2.0 * weights[:, None] * target[None, :]).ravel()
            constant = constant + float(weights.sum() * (target @ target))
        if tracking == self._workspace_tracking:
            workspace.set_linear_cost(q, constant)
        else:
            workspace.set_costs(P, q, constant)
            self._workspace_tracking = tracking


def _same_target(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b))
