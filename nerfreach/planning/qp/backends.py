"""QP solvers behind one protocol: ``min ½ x'Hx + f'x  s.t.  lower <= A x <= upper, lb <= x <= ub``.

Rows with ``lower == upper`` are equalities; ``±inf`` marks a missing side. Each backend
takes dense H and A (the condensed MPC QP is small and dense: ``nerfreach.planning.qp.
condensed``) and returns a ``QpResult`` with a normalized status:

* ``"daqp"``: DAQP, a dual active-set solver (exact up to round-off; warm-started from the
  previous active set through the primal guess);
* ``"piqp"``: PIQP's dense proximal interior-point solver (set up once per problem size,
  updated in place);
* ``"osqp"``: OSQP (ADMM) on a persistent workspace, updated in place and warm-started;
* ``"drake-clarabel"``, ``"drake-osqp"``: Drake's ``ClarabelSolver`` / ``OsqpSolver`` on a
  fresh ``MathematicalProgram`` per solve;
* ``"cvxpy"``: the fair CVXPY baseline (``nerfreach.planning.qp.cvxpy_fair``: built once with
  parameters, DPP).

``make_backend(name)`` builds one; a missing package or an unknown name is a one-line
``NerfreachError``.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp

from nerfreach.errors import NerfreachError

__all__ = [
    "BACKEND_NAMES",
    "DaqpBackend",
    "DrakeBackend",
    "OsqpBackend",
    "PiqpBackend",
    "QpBackend",
    "QpResult",
    "QpStatus",
    "make_backend",
    "require",
]


class QpStatus:
    """The normalized statuses of a ``QpResult``."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    FAILED = "failed"
    """Anything else (numerical trouble, unbounded, solver error)."""


@dataclass
class QpResult:
    """What a backend returns for one solve."""

    status: str
    """One of ``QpStatus``."""
    x: np.ndarray | None
    """The primal solution (None when the solver gave none)."""
    iterations: int
    """The solver's iteration count (-1: not reported)."""
    solve_seconds: float
    """Wall time of the call into the solver, its setup or update included."""
    raw_status: str = ""
    """The solver's own status."""

    @property
    def optimal(self) -> bool:
        """The solver reports an optimal solution."""
        return self.status == QpStatus.OPTIMAL


class QpBackend(Protocol):
    """A QP solver: ``min ½ x'Hx + f'x`` s.t. ``lower <= A x <= upper`` and ``bounds``."""

    name: str

    def solve(
        self,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray],
        warm_start: np.ndarray | None = None,
    ) -> QpResult:
        """Solves the QP (H symmetric positive semidefinite; positive definite for DAQP)."""
        ...


def require(module: str, package: str, backend: str) -> Any:
    """Imports ``module`` or raises a one-line NerfreachError naming the pip ``package``."""
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise NerfreachError(
            f'QP backend "{backend}": needs the {package} package (pip install {package})'
        ) from error


class DaqpBackend:
    """DAQP (dual active set, dense). ``warm_start``: its primal guess sets the initial active
    set (rows within ``primal_tol`` of a bound)."""

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-6, iter_limit: int = 1000) -> None:
        self._daqp = require("daqp", "daqp", self.name)
        self._options = {"primal_tol": float(primal_tol), "iter_limit": int(iter_limit)}
        self._sense: np.ndarray | None = None

    def solve(self, H, f, A, lower, upper, bounds, warm_start=None) -> QpResult:
        lb, ub = bounds
        n = len(f)
        blower = np.concatenate([lb, lower])
        bupper = np.concatenate([ub, upper])
        sense = np.where(blower == bupper, 5, 0).astype(np.int32)  # 5: equality
        options: dict[str, Any] = dict(self._options)
        if warm_start is not None:
            options["primal_start"] = np.ascontiguousarray(warm_start, dtype=float)
        began = time.perf_counter()
        x, _, flag, info = self._daqp.solve(
            np.array(H, dtype=float),  # DAQP's buffers must be writable
            np.ascontiguousarray(f, dtype=float),
            np.ascontiguousarray(A, dtype=float).reshape(-1, n),
            bupper,
            blower,
            sense,
            **options,
        )
        seconds = time.perf_counter() - began
        status = {1: QpStatus.OPTIMAL, 2: QpStatus.OPTIMAL, -1: QpStatus.INFEASIBLE}.get(
            int(flag), QpStatus.ITERATION_LIMIT if int(flag) == -4 else QpStatus.FAILED
        )
        solution = np.array(x, dtype=float) if status == QpStatus.OPTIMAL else None
        return QpResult(status, solution, int(info["iterations"]), seconds, f"exitflag {flag}")


class PiqpBackend:
    """PIQP's dense solver; set up at the first solve of a size, updated in place after."""

    name = "piqp"

    def __init__(self, eps_abs: float = 1e-8, eps_rel: float = 1e-9, max_iter: int = 250) -> None:
        self._piqp = require("piqp", "piqp", self.name)
        self._settings = {"eps_abs": eps_abs, "eps_rel": eps_rel, "max_iter": int(max_iter)}
        self._solver: Any = None
        self._key: tuple | None = None

    def solve(self, H, f, A, lower, upper, bounds, warm_start=None) -> QpResult:
        piqp = self._piqp
        equal = lower == upper
        A = np.asarray(A, dtype=float)
        data = {
            "P": np.asfortranarray(H),
            "c": np.asarray(f, dtype=float),
            "A": np.asfortranarray(A[equal]),
            "b": np.asarray(upper[equal], dtype=float),
            "G": np.asfortranarray(A[~equal]),
            "h_l": np.asarray(lower[~equal], dtype=float),
            "h_u": np.asarray(upper[~equal], dtype=float),
            "x_l": np.asarray(bounds[0], dtype=float),
            "x_u": np.asarray(bounds[1], dtype=float),
        }
        key = (len(f), int(equal.sum()), int((~equal).sum()))
        began = time.perf_counter()
        if self._solver is None or key != self._key:
            self._solver = piqp.DenseSolver()
            for name, value in self._settings.items():
                setattr(self._solver.settings, name, value)
            self._solver.setup(**data)
            self._key = key
        else:
            self._solver.update(**data)
        outcome = self._solver.solve()
        seconds = time.perf_counter() - began
        status = {
            piqp.PIQP_SOLVED: QpStatus.OPTIMAL,
            piqp.PIQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
            piqp.PIQP_MAX_ITER_REACHED: QpStatus.ITERATION_LIMIT,
        }.get(outcome, QpStatus.FAILED)
        result = self._solver.result
        solution = np.array(result.x, dtype=float) if status == QpStatus.OPTIMAL else None
        return QpResult(status, solution, int(result.info.iter), seconds, str(outcome))


class OsqpBackend:
    """OSQP on one persistent workspace: the sparsity pattern of A is the union of the
    patterns seen at this size (a solve whose A leaves it sets the workspace up anew); the
    values, bounds and f are updated in place and the solve is warm-started from the guess."""

    name = "osqp"

    def __init__(
        self,
        eps_abs: float = 1e-6,
        eps_rel: float = 1e-6,
        max_iter: int = 4000,
        polishing: bool = True,
        **options: float | int,
    ) -> None:
        self._osqp = require("osqp", "osqp", self.name)
        self._options: dict[str, Any] = {
            "verbose": False,
            "eps_abs": eps_abs,
            "eps_rel": eps_rel,
            "max_iter": int(max_iter),
            "polishing": bool(polishing),
            "warm_starting": True,
            **options,
        }
        self._solver: Any = None
        self._pattern: np.ndarray | None = None
        self._H: np.ndarray | None = None

    def solve(self, H, f, A, lower, upper, bounds, warm_start=None) -> QpResult:
        osqp = self._osqp
        n = len(f)
        stacked = np.vstack([np.eye(n), np.asarray(A, dtype=float).reshape(-1, n)])
        l_all = np.concatenate([bounds[0], lower])
        u_all = np.concatenate([bounds[1], upper])
        began = time.perf_counter()
        nonzero = stacked != 0.0
        fresh = (
            self._solver is None
            or self._pattern is None
            or self._pattern.shape != nonzero.shape
            or bool(np.any(nonzero & ~self._pattern))
        )
        if fresh:
            if self._pattern is not None and self._pattern.shape == nonzero.shape:
                nonzero |= self._pattern
            self._pattern = nonzero
            self._solver = osqp.OSQP()
            self._solver.setup(
                sp.triu(sp.csc_matrix(H), format="csc"),
                np.asarray(f, dtype=float),
                _with_pattern(stacked, self._pattern),
                l_all,
                u_all,
                **self._options,
            )
            self._H = np.array(H)
        else:
            assert self._pattern is not None
            values = stacked.T[self._pattern.T]  # CSC order: column by column
            if self._H is None or not np.array_equal(self._H, H):
                self._solver.update(Px=sp.triu(sp.csc_matrix(H), format="csc").data)
                self._H = np.array(H)
            self._solver.update(q=np.asarray(f, dtype=float), l=l_all, u=u_all, Ax=values)
        if warm_start is not None:
            self._solver.warm_start(x=np.asarray(warm_start, dtype=float))
        result = self._solver.solve(raise_error=False)
        seconds = time.perf_counter() - began
        raw = osqp.SolverStatus(result.info.status_val)
        status = {
            osqp.SolverStatus.OSQP_SOLVED: QpStatus.OPTIMAL,
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QpStatus.INFEASIBLE,
            osqp.SolverStatus.OSQP_MAX_ITER_REACHED: QpStatus.ITERATION_LIMIT,
        }.get(raw, QpStatus.FAILED)
        solution = np.array(result.x, dtype=float) if status == QpStatus.OPTIMAL else None
        return QpResult(status, solution, int(result.info.iter), seconds, raw.name)


def _with_pattern(matrix: np.ndarray, pattern: np.ndarray) -> sp.csc_matrix:
    """``matrix`` as CSC with every entry of ``pattern`` stored (zeros included)."""
    cols, rows = np.nonzero(pattern.T)  # column-major order
    indptr = np.concatenate([[0], np.cumsum(pattern.sum(axis=0))])
    return sp.csc_matrix((matrix[rows, cols], rows, indptr), shape=matrix.shape)


class DrakeBackend:
    """One of Drake's QP solvers on a fresh ``MathematicalProgram`` per solve."""

    def __init__(self, solver: str = "clarabel") -> None:
        solvers = require("pydrake.solvers", "drake", f"drake-{solver}")
        factories: dict[str, Callable[[], Any]] = {
            "clarabel": solvers.ClarabelSolver,
            "osqp": solvers.OsqpSolver,
        }
        if solver not in factories:
            raise NerfreachError(
                f"drake solver: expected one of {sorted(factories)}, got {solver!r}"
            )
        self.name = f"drake-{solver}"
        self._solvers = solvers
        self._solver = factories[solver]()
        if not self._solver.available():
            raise NerfreachError(f'QP backend "{self.name}": this Drake build lacks the solver')

    def solve(self, H, f, A, lower, upper, bounds, warm_start=None) -> QpResult:
        solvers = self._solvers
        began = time.perf_counter()
        prog = solvers.MathematicalProgram()
        x = prog.NewContinuousVariables(len(f), "x")
        prog.AddQuadraticCost(np.asarray(H), np.asarray(f, dtype=float), x, True)
        prog.AddBoundingBoxConstraint(bounds[0], bounds[1], x)
        if len(lower):
            prog.AddLinearConstraint(np.asarray(A, dtype=float), lower, upper, x)
        guess = None if warm_start is None else np.asarray(warm_start, dtype=float)
        result = self._solver.Solve(prog, guess, None)
        seconds = time.perf_counter() - began
        outcome = result.get_solution_result()
        status = {
            solvers.SolutionResult.kSolutionFound: QpStatus.OPTIMAL,
            solvers.SolutionResult.kInfeasibleConstraints: QpStatus.INFEASIBLE,
            solvers.SolutionResult.kIterationLimit: QpStatus.ITERATION_LIMIT,
        }.get(outcome, QpStatus.FAILED)
        solution = np.array(result.GetSolution(x)) if status == QpStatus.OPTIMAL else None
        return QpResult(status, solution, -1, seconds, outcome.name)


def _cvxpy(**options: Any) -> QpBackend:
    from nerfreach.planning.qp.cvxpy_fair import CvxpyBackend

    return CvxpyBackend(**options)


_FACTORIES: dict[str, Callable[..., QpBackend]] = {
    "daqp": DaqpBackend,
    "piqp": PiqpBackend,
    "osqp": OsqpBackend,
    "drake-clarabel": lambda **options: DrakeBackend("clarabel", **options),
    "drake-osqp": lambda **options: DrakeBackend("osqp", **options),
    "cvxpy": _cvxpy,
}

BACKEND_NAMES: tuple[str, ...] = tuple(_FACTORIES)
"""The names ``make_backend`` knows."""


def make_backend(name: str, **options: Any) -> QpBackend:
    """The backend called ``name`` (one of ``BACKEND_NAMES``) with its ``options``."""
    if name not in _FACTORIES:
        raise NerfreachError(
            f"QP backend: expected one of {', '.join(BACKEND_NAMES)}, got {name!r}"
        )
    return _FACTORIES[name](**options)
