"""The persistent OSQP backend of the MPC (``MpcSettings.solver_backend == "osqp"``).

``OsqpWorkspace`` reads P, q, A, l, u once from the MathematicalProgram's bindings (given as
``RowBlock`` s) into one persistent ``osqp.OSQP`` workspace (set up at the first tick); each
tick writes the separation rows' coefficients (obstacle facets or region rows) into the
preallocated CSC data array (one indexed assignment; ``update(Ax=..., Ax_idx=...)`` only when
a row changed), the initial-state and separation bounds (``update(l=..., u=...)``), and
warm-starts from the shifted previous primal (the shifted plan) and dual solution (duals of
step-indexed rows moved along the horizon; separation rows keep theirs only where the same
row is imposed again). Mode "corridor" warm-starts the primal only and resets rho before
each solve (``solve(..., reset_rho=True)``; see ``nerfreach.planning.qp.program``).

Both backends (this one and Drake's ``OsqpSolver``) use the same OSQP options
(``osqp_options``: ``_OSQP_BASE_OPTIONS``, then the settings' tolerances and
``solver_options``; ``refinement_overrides`` for the refinement solve), and either returns a
``QpAnswer`` for one solve.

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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import BoundingBoxConstraint, LinearConstraint, MathematicalProgram

from nerfreach.errors import NerfreachError
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "SEPARATION_BLOCK",
    "OsqpWorkspace",
    "QpAnswer",
    "RowBlock",
    "osqp_options",
    "program_costs",
    "refinement_overrides",
]


SEPARATION_BLOCK = "separation"
"""Name of the row block whose coefficients change each tick (the obstacle facets of mode
"facets", the region rows of mode "corridor"); its pattern is given to the workspace."""

# OSQP settings used by both backends unless MpcSettings overrides them (tolerances,
# max_iter, solver_options); tuned on benchmarks/bench_mpc.py. A fixed adaptive-rho interval
# keeps the iteration counts deterministic (OSQP's default ties it to the measured setup
# time); checking termination every 5 iterations instead of 25 stops warm-started solves
# early; polishing is off because every answer is checked exactly anyway (and the QP's
# rows are tightened by ``constraint_tightening`` for that check). Every tick writes new
# separation rows into A (facets or region rows), and OSQP then recomputes its Ruiz
# equilibration before refactoring: 2 passes instead of OSQP's 10 make that update cheaper
# and the solves shorter (docs/notes/planning-tuning.md has the figures).
_OSQP_BASE_OPTIONS: dict[str, float | int] = {
    "verbose": 0,
    "polishing": 0,
    "warm_starting": 1,
    "check_termination": 5,
    "adaptive_rho": 1,
    "adaptive_rho_interval": 50,
    "adaptive_rho_tolerance": 2.0,
    "scaling": 2,
}


_DEFAULT_RHO = 0.1
"""OSQP's default step size rho (used when the options do not set one)."""

_INTEGER_OPTIONS = frozenset(
    {
        "verbose",
        "warm_starting",
        "scaling",
        "polishing",
        "adaptive_rho",
        "adaptive_rho_interval",
        "max_iter",
        "scaled_termination",
        "check_termination",
        "polish_refine_iter",
    }
)
"""OSQP options that take integers (a whole float such as 25.0 is passed as 25)."""


def program_costs(prog: MathematicalProgram) -> tuple[sp.csc_matrix, np.ndarray, float]:
    """``(P, q, constant)`` of the program's costs, ``0.5 x'Px + q'x + constant``, with P's
    upper triangle (CSC) as OSQP takes it; only quadratic and linear costs are accepted."""
    known_costs = len(prog.quadratic_costs()) + len(prog.linear_costs())
    if known_costs != len(prog.GetAllCosts()):
        raise NerfreachError("program: the osqp backend takes quadratic and linear costs only")
    n = prog.num_vars()
    hessian = np.zeros((n, n))
    linear = np.zeros(n)
    constant = 0.0
    for binding in prog.quadratic_costs():
        cost = binding.evaluator()
        index = np.asarray(prog.FindDecisionVariableIndices(binding.variables()), dtype=int)
        hessian[np.ix_(index, index)] += cost.Q()
        linear[index] += cost.b()
        constant += float(cost.c())
    for binding in prog.linear_costs():
        cost = binding.evaluator()
        index = np.asarray(prog.FindDecisionVariableIndices(binding.variables()), dtype=int)
        linear[index] += cost.a()
        constant += float(cost.b())
    hessian = 0.5 * (hessian + hessian.T)
    return sp.triu(sp.csc_matrix(hessian), format="csc"), linear, constant


def osqp_options(settings: MpcSettings) -> dict[str, float | int]:
    """The OSQP options of ``settings`` (base options, tolerances, then ``solver_options``)."""
    options: dict[str, float | int] = dict(_OSQP_BASE_OPTIONS)
    if settings.mode == "corridor":
        # Corridor ticks take about 100 iterations (the region rows change with σ): a longer
        # interval halves the rho updates (each a refactorization) and shortens the slowest
        # solves.
        options["adaptive_rho_interval"] = 100
        # Each corridor solve starts from this rho (``reset_rho``); 0.15 rather than OSQP's
        # 0.1 takes fewer iterations on the hard scenes.
        options["rho"] = 0.15
    options["eps_abs"] = float(settings.solver_tolerance)
    options["eps_rel"] = float(settings.solver_tolerance)
    options["max_iter"] = int(settings.max_iterations)
    for name, value in settings.solver_options:
        integral = name in _INTEGER_OPTIONS or not isinstance(value, float)
        options[name] = int(value) if integral and float(value).is_integer() else value
    return options


def refinement_overrides(settings: MpcSettings) -> dict[str, float | int]:
    """The OSQP options that the refinement solve changes (tolerances, iterations, polishing)."""
    tolerance = min(float(settings.refinement_tolerance), 0.1 * float(settings.solver_tolerance))
    return {
        "eps_abs": tolerance,
        "eps_rel": tolerance,
        "max_iter": int(settings.refinement_iterations),
        "polishing": 1,
    }


@dataclass
class QpAnswer:
    """What a backend returns for one QP solve."""

    solution: np.ndarray | None
    """The primal solution (None when the solver returned none)."""
    duals: np.ndarray | None
    """The dual solution, one per row of the stacked constraints (None for Drake)."""
    cost: float
    iterations: int
    solved: bool
    """The solver reports convergence."""
    iteration_limit: bool
    """The solver stopped at max_iter."""
    status: str


@dataclass(frozen=True)
class RowBlock:
    """One constraint binding of the program, as rows of the stacked QP constraints.

    ``layout`` is ``(shape, time_axis)`` when the block's rows (raveled C-order from
    ``shape``) are indexed by horizon step along ``time_axis``; the dual warm start shifts
    those rows by the plan's shift. None: the rows are not step-indexed (kept as they are).
    """

    name: str
    binding: Any
    layout: tuple[tuple[int, ...], int] | None = None


class OsqpWorkspace:
    """A persistent ``osqp.OSQP`` workspace for the program's QP.

    P, q, A, l, u are read once from the MathematicalProgram's bindings (every cost and
    constraint of the program; anything that is not a linear constraint or a quadratic or
    linear cost is refused), rows stacked in the order of ``blocks``. Per tick only the
    separation block's coefficients (``set_separation_coefficients``) and the bounds of the
    initial-state and separation rows change; the workspace is set up at the first solve (so
    OSQP's scaling sees real row normals) and updated in place afterwards.
    """

    def __init__(
        self,
        prog: MathematicalProgram,
        blocks: list[RowBlock],
        separation_pattern: tuple[np.ndarray, np.ndarray] | None,
        options: dict[str, float | int],
    ) -> None:
        try:
            import osqp
        except ImportError as error:  # pragma: no cover - osqp is a dependency
            raise NerfreachError(
                'MpcSettings.solver_backend: "osqp" needs the osqp package '
                '(pip install osqp), or use "drake"'
            ) from error
        self._osqp = osqp
        self._options = dict(options)
        n = prog.num_vars()
        self.num_vars = n

        # Costs: 0.5 x'Px + q'x + constant.
        self._P, self._q, self.cost_constant = program_costs(prog)
        self._P.sort_indices()
        self._P_columns = np.repeat(np.arange(n), np.diff(self._P.indptr))
        self._cost_changed = {"P": False, "q": False}

        # Constraints: every binding of the program must be one of the blocks.
        if len(blocks) != len(prog.GetAllConstraints()):
            raise NerfreachError("program: every constraint must be listed for the osqp backend")
        rows, cols, data, source = [], [], [], []
        lower, upper = [], []
        self.block_rows: dict[str, np.ndarray] = {}
        self.block_slices: dict[str, slice] = {}  # the same rows, as slices
        shift_blocks: list[tuple[int, tuple[int, ...], int]] = []
        offset = 0
        for block in blocks:
            evaluator = block.binding.evaluator()
            index = np.asarray(
                prog.FindDecisionVariableIndices(block.binding.variables()), dtype=int
            )
            count = evaluator.num_constraints()
            if block.name == SEPARATION_BLOCK:
                assert separation_pattern is not None
                block_rows, block_cols = separation_pattern
                block_data = np.zeros(len(block_rows))
                block_source = np.arange(len(block_rows))
            elif isinstance(evaluator, BoundingBoxConstraint):
                block_rows = block_cols = np.arange(count)
                block_data = np.ones(count)
                block_source = np.full(count, -1)
            elif isinstance(evaluator, LinearConstraint):
                matrix = sp.coo_matrix(evaluator.get_sparse_A())
                block_rows, block_cols, block_data = matrix.row, matrix.col, matrix.data
                block_source = np.full(len(block_rows), -1)
            else:
                raise NerfreachError(
                    f"program: the osqp backend takes linear constraints only, got {block.name}"
                )
            rows.append(offset + np.asarray(block_rows))
            cols.append(index[np.asarray(block_cols)])
            data.append(np.asarray(block_data, dtype=float))
            source.append(block_source)
            lower.append(np.asarray(evaluator.lower_bound(), dtype=float))
            upper.append(np.asarray(evaluator.upper_bound(), dtype=float))
            self.block_rows[block.name] = np.arange(offset, offset + count)
            self.block_slices[block.name] = slice(offset, offset + count)
            if block.layout is not None:
                shape, axis = block.layout
                assert int(np.prod(shape)) == count
                shift_blocks.append((offset, shape, axis))
            offset += count
        self.num_rows = offset
        rows_all = np.concatenate(rows)
        cols_all = np.concatenate(cols)
        order = np.lexsort((rows_all, cols_all))  # CSC order: by column, then row
        rows_sorted, cols_sorted = rows_all[order], cols_all[order]
        duplicate = (np.diff(rows_sorted) == 0) & (np.diff(cols_sorted) == 0)
        if np.any(duplicate):  # pragma: no cover - bindings never repeat a variable
            raise NerfreachError("program: a constraint row uses a variable twice")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols_all, minlength=n))])
        self._A_data = np.concatenate(data)[order]
        self._A_indices = rows_sorted
        self._A_indptr = indptr
        source_sorted = np.concatenate(source)[order]
        mask = source_sorted >= 0
        self._separation_positions = np.empty(int(mask.sum()), dtype=np.int64)
        self._separation_positions[source_sorted[mask]] = np.flatnonzero(mask)
        self.lower = np.concatenate(lower)
        self.upper = np.concatenate(upper)
        self._shift_blocks = shift_blocks
        self._shift_sources: dict[int, np.ndarray] = {}
        self._solver: Any = None
        self._matrix_changed = False
        self._rho_adapted = False  # a solve since the last reset changed rho

    def A(self) -> sp.csc_matrix:
        """The stacked constraint matrix as it stands (a copy)."""
        return sp.csc_matrix(
            (self._A_data.copy(), self._A_indices, self._A_indptr),
            shape=(self.num_rows, self.num_vars),
        )

    def P(self) -> sp.csc_matrix:
        """The cost Hessian's upper triangle."""
        return self._P.copy()

    def q(self) -> np.ndarray:
        """The cost's linear term."""
        return self._q.copy()

    def set_costs(self, P: sp.csc_matrix, q: np.ndarray, constant: float) -> None:
        """Replaces the cost (P: upper triangle, as ``program_costs`` returns it). P's nonzeros
        must lie in the pattern read at construction (OSQP updates values, not patterns);
        entries of that pattern that P lacks become explicit zeros."""
        dense = sp.csc_matrix(P).toarray()
        values = dense[self._P.indices, self._P_columns]
        dense[self._P.indices, self._P_columns] = 0.0
        if np.any(dense != 0.0):
            raise NerfreachError("set_costs: P has nonzeros outside the workspace's pattern")
        if not np.array_equal(values, self._P.data):
            self._P = sp.csc_matrix((values, self._P.indices, self._P.indptr), shape=self._P.shape)
            self._cost_changed["P"] = True
        self.set_linear_cost(q, constant)

    def set_linear_cost(self, q: np.ndarray, constant: float) -> None:
        """Replaces the cost's linear term q and constant."""
        q = np.asarray(q, dtype=float).reshape(self.num_vars)
        if not np.array_equal(q, self._q):
            self._q = q.copy()
            self._cost_changed["q"] = True
        self.cost_constant = float(constant)

    def set_separation_coefficients(self, values: np.ndarray) -> None:
        """Writes the separation block's coefficients (in ``separation_pattern`` order)."""
        if len(self._separation_positions) == 0:
            return
        current = self._A_data[self._separation_positions]
        if not np.array_equal(current, values):
            self._A_data[self._separation_positions] = values
            self._matrix_changed = True

    def shift_duals(self, duals: np.ndarray, shift: int) -> np.ndarray:
        """``duals`` of a solve ``shift`` steps ago, moved along the horizon (vacated steps
        get zero); rows that are not step-indexed keep their values."""
        if shift <= 0:
            return duals.copy()
        if shift not in self._shift_sources:
            source = np.arange(self.num_rows)
            for offset, shape, axis in self._shift_blocks:
                size = int(np.prod(shape))
                grid = np.arange(offset, offset + size).reshape(shape)
                moved = np.full(shape, -1)
                steps = shape[axis]
                if shift < steps:
                    target = [slice(None)] * len(shape)
                    origin = [slice(None)] * len(shape)
                    target[axis] = slice(0, steps - shift)
                    origin[axis] = slice(shift, steps)
                    moved[tuple(target)] = grid[tuple(origin)]
                source[offset : offset + size] = moved.ravel()
            self._shift_sources[shift] = source
        source = self._shift_sources[shift]
        return np.where(source >= 0, duals[np.maximum(source, 0)], 0.0)

    def solve(
        self,
        primal: np.ndarray | None,
        duals: np.ndarray | None,
        overrides: dict[str, float | int] | None = None,
        *,
        reset_rho: bool = False,
    ) -> QpAnswer:
        """Solves with the current data, warm-started from ``primal``/``duals`` (None: the
        cold start, zero). ``overrides``: OSQP settings (updatable ones: tolerances,
        ``max_iter``, ``polishing``) used for this solve only. ``reset_rho``: start from the
        options' step size rho (OSQP's default 0.1) instead of the one that the adaptive rule
        left at the end of the previous solve (one refactorization, only when a solve since the
        last reset changed rho)."""
        osqp = self._osqp
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(self._P, self._q, self.A(), self.lower, self.upper, **self._options)
            self._matrix_changed = False
        else:
            if reset_rho and self._rho_adapted:
                self._solver.update_settings(rho=float(self._options.get("rho", _DEFAULT_RHO)))
                self._rho_adapted = False
            if self._matrix_changed:
                self._solver.update(
                    Ax=self._A_data[self._separation_positions], Ax_idx=self._separation_positions
                )
                self._matrix_changed = False
            self._solver.update(l=self.lower, u=self.upper)
            if self._cost_changed["P"]:
                self._solver.update(Px=self._P.data)
            if self._cost_changed["q"]:
                self._solver.update(q=self._q)
        self._cost_changed = {"P": False, "q": False}
        if primal is None:
            primal = np.zeros(self.num_vars)
        if duals is None:
            duals = np.zeros(self.num_rows)
        self._solver.warm_start(x=primal, y=duals)
        if overrides:
            self._solver.update_settings(**overrides)
        try:
            result = self._solver.solve(raise_error=False)
        finally:
            if overrides:
                self._solver.update_settings(**{name: self._options[name] for name in overrides})
        self._rho_adapted = self._rho_adapted or int(result.info.rho_updates) > 0
        status = osqp.SolverStatus(result.info.status_val)
        solved = status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        limit = status == osqp.SolverStatus.OSQP_MAX_ITER_REACHED
        has_solution = solved or limit
        return QpAnswer(
            solution=np.array(result.x, dtype=float) if has_solution else None,
            duals=np.array(result.y, dtype=float) if has_solution else None,
            cost=float(result.info.obj_val) + self.cost_constant,
            iterations=int(result.info.iter),
            solved=solved,
            iteration_limit=limit,
            status=status.name,
        )
