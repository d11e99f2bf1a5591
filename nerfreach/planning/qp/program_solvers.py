"""The solves of ``MpcProgram`` other than the persistent workspace's: Drake's
``OsqpSolver`` on the MathematicalProgram, and a stacked-matrix solver (cvxpy) on the QP as
the workspace holds it (``QpMatrices``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram, SolutionResult, SolverOptions

from nerfreach.errors import NerfreachError
from nerfreach.planning.qp.osqp_workspace import QpAnswer

__all__ = [
    "QpMatrices",
    "load_cvxpy_solve",
    "solve_drake_osqp",
    "solve_stacked_cvxpy",
]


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


def solve_drake_osqp(
    solver: Any, prog: MathematicalProgram, guess: np.ndarray, options: SolverOptions
) -> QpAnswer:
    """Drake's ``OsqpSolver`` on ``prog`` (it sets OSQP up anew and ignores ``guess``)."""
    result = solver.Solve(prog, guess, options)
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


def solve_stacked_cvxpy(
    solve: Callable[..., QpAnswer], qp: QpMatrices, options: dict[str, float | int]
) -> QpAnswer:
    """``solve(P, q, A, l, u, ...)`` (``qp.cvxpy_backend.solve_qp_cvxpy``) at the OSQP
    ``options``' tolerances, iterations and polishing; the cost with ``qp``'s constant."""
    answer = solve(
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


def load_cvxpy_solve() -> Callable[..., QpAnswer]:
    """``qp.cvxpy_backend.solve_qp_cvxpy``, or a one-line error naming the setting and the
    package."""
    try:
        from nerfreach.planning.qp.cvxpy_backend import solve_qp_cvxpy
    except ImportError as error:
        raise NerfreachError(
            'MpcSettings.solver_backend: "cvxpy" needs the cvxpy package (pip install cvxpy); '
            f'use "osqp" or "drake" ({error})'
        ) from error
    return solve_qp_cvxpy
