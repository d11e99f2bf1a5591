"""The MPC's quadratic program: built once as a Drake MathematicalProgram, updated per tick.

``MpcProgram`` holds the single definition of the QP (DESIGN §6) and its solver backends
(``MpcSettings.solver_backend``): ``"osqp"`` (default), one persistent OSQP workspace read
once from the program's matrices, updated in place and warm-started each tick
(``nerfreach.planning.qp.osqp_workspace``; the MathematicalProgram is brought up to date
lazily, ``MpcProgram.program``); ``"drake"``, Drake's ``OsqpSolver`` on the program (set up
anew each solve); ``"cvxpy"`` on the workspace's stacked matrices (``qp_matrices``).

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
OSQP's stopping rule scales with the largest row value, so uncentred answers far from the
origin miss the exact check by about the tightening; centred, they rarely do. Each tick writes the
bounds that depend on c (initial state, arena, goal, separation rows) and the linear cost
terms (regularization, target); the answer's ``p̃`` and ``ỹ`` are shifted back by c.

The separation rows (``R`` rows per segment, coefficients and lower bounds set each tick) are
the obstacle facets of mode ``"facets"`` or the region rows of mode ``"corridor"``
(``nerfreach.planning.mpc.constraints``); a row with ``l = −inf`` is inactive. Every inequality
row is tightened by ``constraint_tightening`` (the exact check of ``plan_check`` is not).
Warm start: ``qp.osqp_workspace``; target tracking: ``qp.program_rows``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.solvers import MathematicalProgram, OsqpSolver, SolverOptions

from nerfreach.errors import NerfreachError
from nerfreach.planning.qp.beyond_reach import unreachable_row
from nerfreach.planning.qp.osqp_workspace import (
    SEPARATION_BLOCK,
    OsqpWorkspace,
    QpAnswer,
    RowBlock,
    osqp_options,
    program_costs,
    refinement_overrides,
)
from nerfreach.planning.qp.program_rows import (
    ProgramInputs,
    add_rows_and_costs,
    set_target_terms,
    terminal_terms,
    workspace_objective,
    write_program_tick,
)
from nerfreach.planning.qp.program_solvers import (
    QpMatrices,
    load_cvxpy_solve,
    solve_drake_osqp,
    solve_stacked_cvxpy,
)
from nerfreach.planning.qp.separation_block import (
    INACTIVE_ROW_BOUND,
    drop_repeated_rows,
    separation_pattern,
)
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "NON_FINAL_ITERATION_FRACTION",
    "MpcProgram",
]

NON_FINAL_ITERATION_FRACTION = 0.5
"""Share of ``MpcSettings.max_iterations`` that a solve with ``final=False`` may use (another
row set follows it this tick): nearly every route-reference solve that gives a verified plan
takes at most half the iterations, and those that reach the cap are almost all infeasible
assignments that fail the check."""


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
        self._goal_rows = goal_rows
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
        self._cvxpy_solve = load_cvxpy_solve() if settings.solver_backend == "cvxpy" else None
        self._target: np.ndarray | None = None
        self._program_target: np.ndarray | None = None
        self._pending: tuple[np.ndarray | None, np.ndarray | None, np.ndarray] | None = None
        self._center = np.zeros(3)
        self._beyond_reach: str | None = None
        self.build()

    # ----------------------------------------------------------------- construction

    def build(self) -> None:
        """Builds a fresh MathematicalProgram (and workspace): every row at its build value."""
        s = self._settings
        N, R = self._horizon, self._num_separation
        prog = MathematicalProgram()
        p = prog.NewContinuousVariables(N + 1, 3, "p")
        v = prog.NewContinuousVariables(N + 1, 3, "v")
        u = prog.NewContinuousVariables(N, 3, "u")
        y = prog.NewContinuousVariables(3, "y")
        e = prog.NewContinuousVariables(3, "e")
        self._num_vars = prog.num_vars()
        # Index arrays of each (row-major raveled) variable block in the decision vector.
        self._slices = {
            name: np.asarray(prog.FindDecisionVariableIndices(block.ravel()), dtype=int)
            for name, block in (("p", p), ("v", v), ("u", u), ("y", y), ("e", e))
        }

        parts = add_rows_and_costs(
            prog,
            ProgramInputs(
                settings=s,
                variables=(p, v, u, y, e),
                arena_normals=self._arena_A,
                arena_limits=self._arena_limits,
                goal_normals=self._goal_A,
                goal_b=self._goal_b,
                goal_center=self._goal_center,
                error_directions=self._error_directions,
                error_support=self._error_support,
                num_separation=R,
                pattern=self._pattern,
                target_tracking=self._target_tracking,
                arena_in_qp=self.arena_in_qp,
            ),
        )
        self._parts = parts
        blocks = list(parts.blocks)
        self._initial_binding = parts.initial_binding
        self._arena_upper = parts.arena_upper
        self._arena_binding = parts.arena_binding
        self._goal_binding = parts.goal_binding
        self._separation_binding = parts.separation_binding
        self._separation_perm = parts.separation_perm
        self._separation_indices = parts.separation_indices
        self._separation_indptr = parts.separation_indptr
        self._terminal_binding = parts.terminal_binding
        self._goal_costs = parts.goal_costs
        self._target_binding = parts.target_binding
        self._target_weights = parts.target_weights
        self._regularization_binding = parts.regularization_binding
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
                self._beyond_reach = unreachable_row(
                    self._settings, self._num_separation, coefficients, lower, state
                )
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
            options = dict(self._osqp_options)
            options.update({} if refine is None else self._refinement_overrides)
            options.update(cap or {})
            return solve_stacked_cvxpy(self._cvxpy_solve, self.qp_matrices(), options)
        if workspace is None:
            options = self._options if refine is None else self._refinement_options
            return solve_drake_osqp(self._solver, self._prog, guess, options)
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

    def _initial_bounds(self, state: np.ndarray) -> np.ndarray:
        """[p̃_0; v_0] = [0; v̂_0]."""
        return np.concatenate([np.zeros(3), np.asarray(state[3:], dtype=float)])

    def _centered_arena_upper(self, center: np.ndarray) -> np.ndarray:
        return self._arena_upper - np.tile(self._arena_A @ center, self._horizon + 1)

    def _update_program(
        self, coefficients: np.ndarray | None, lower: np.ndarray | None, state: np.ndarray
    ) -> None:
        """Writes a tick's rows, bounds and costs into the MathematicalProgram
        (``program_rows.write_program_tick``)."""
        center = np.asarray(state[:3], dtype=float)
        bounds = (self._initial_bounds(state), self._centered_arena_upper(center))
        separation = None
        if self._num_separation and coefficients is not None and lower is not None:
            separation = (coefficients, lower)
        write_program_tick(self._parts, self._settings, self._goal_rows, separation, bounds, center)
        self._program_center = center.copy()
        target = None if self._target is None else self._target - center
        if self._target_tracking and not _same_target(self._program_target, target):
            self._set_program_target(target)
        elif self._program_target is None and self._terminal_binding is not None:
            Q = 2 * self._settings.goal_weight * np.eye(3)
            self._terminal_binding.evaluator().UpdateCoefficients(Q, *self._terminal_terms(), True)

    def _terminal_terms(self) -> tuple[np.ndarray, float]:
        return terminal_terms(self._settings.goal_weight, self._goal_center, self._program_center)

    def _set_program_target(self, target: np.ndarray | None) -> None:
        """Sets the goal and target terms' coefficients (``program_rows.set_target_terms``)."""
        set_target_terms(self._parts, self._horizon, self._terminal_terms(), target)
        self._program_target = None if target is None else target.copy()

    def _write_workspace_costs(self) -> None:
        """Writes the tick's objective into the persistent workspace (P's values only when
        the objective switches between goal and target)."""
        workspace = self._workspace
        assert workspace is not None
        tracking = self._target is not None
        objective = self._target_objective if tracking else self._goal_objective
        P, q, constant = workspace_objective(
            objective,
            self._settings,
            self._slices,
            self._goal_center,
            self._center,
            self._target,
            self._target_weights,
        )
        if tracking == self._workspace_tracking:
            workspace.set_linear_cost(q, constant)
        else:
            workspace.set_costs(P, q, constant)
            self._workspace_tracking = tracking


def _same_target(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b))
