"""The fair CVXPY baseline: the QP stated once with parameters (DPP), re-solved per tick.

``nerfreach.planning.qp.cvxpy_backend`` builds a new ``cvxpy.Problem`` on every call, so each
tick pays CVXPY's whole canonicalization. Here the problem is built once per shape (number
of variables, of equality and of inequality rows) and fixed H, with ``cp.Parameter`` s for
everything that changes per tick (f, A's rows, their bounds, the variable bounds). The
problem is DPP, so CVXPY canonicalizes it once and each solve only maps the parameter values
into the solver's data (``problem.is_dpp()`` is checked at build).

Parameters cannot be infinite: a missing bound is written as ``±BIG_BOUND`` (far beyond any
position, speed or input of the MPC, so the row can never be active).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.planning.qp.backends import QpResult, QpStatus, require

__all__ = ["BIG_BOUND", "CvxpyBackend"]

BIG_BOUND = 1.0e6
"""The finite stand-in for an infinite bound in a parameter."""


class CvxpyBackend:
    """A ``QpBackend`` through CVXPY, built once per shape and H (DPP parameters).

    Args:
        solver: the CVXPY solver name (``"OSQP"``, ``"CLARABEL"``, ...).
        solver_options: passed to ``problem.solve``.
    """

    def __init__(self, solver: str = "CLARABEL", **solver_options: Any) -> None:
        self._cp = require("cvxpy", "cvxpy", "cvxpy")
        if solver not in self._cp.installed_solvers():
            raise NerfreachError(
                f"cvxpy solver: expected one of {', '.join(self._cp.installed_solvers())}, "
                f"got {solver!r}"
            )
        self.name = f"cvxpy-{solver.lower()}"
        self._solver = solver
        self._solver_options = dict(solver_options)
        self._built: dict[tuple, dict[str, Any]] = {}

    def _build(self, H: np.ndarray, n: int, equalities: int, inequalities: int) -> dict:
        cp = self._cp
        x = cp.Variable(n)
        f = cp.Parameter(n)
        lb, ub = cp.Parameter(n), cp.Parameter(n)
        parts: dict[str, Any] = {"x": x, "f": f, "lb": lb, "ub": ub}
        constraints = [x >= lb, x <= ub]
        if equalities:
            parts["A_eq"] = cp.Parameter((equalities, n))
            parts["b_eq"] = cp.Parameter(equalities)
            constraints.append(parts["A_eq"] @ x == parts["b_eq"])
        if inequalities:
            parts["G"] = cp.Parameter((inequalities, n))
            parts["h_l"] = cp.Parameter(inequalities)
            parts["h_u"] = cp.Parameter(inequalities)
            constraints += [parts["G"] @ x <= parts["h_u"], parts["G"] @ x >= parts["h_l"]]
        objective = cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(H)) + f @ x)
        problem = cp.Problem(objective, constraints)
        if not problem.is_dpp():  # pragma: no cover - the statement above is DPP
            raise NerfreachError("cvxpy backend: the parametrized QP is not DPP")
        parts["problem"] = problem
        return parts

    def solve(self, H, f, A, lower, upper, bounds, warm_start=None) -> QpResult:
        cp = self._cp
        n = len(f)
        A = np.asarray(A, dtype=float).reshape(-1, n)
        equal = lower == upper
        key = (n, int(equal.sum()), int((~equal).sum()), np.asarray(H).tobytes())
        began = time.perf_counter()
        parts = self._built.get(key)
        if parts is None:
            parts = self._build(np.array(H), n, int(equal.sum()), int((~equal).sum()))
            self._built[key] = parts
        parts["f"].value = np.asarray(f, dtype=float)
        parts["lb"].value = np.clip(bounds[0], -BIG_BOUND, BIG_BOUND)
        parts["ub"].value = np.clip(bounds[1], -BIG_BOUND, BIG_BOUND)
        if "A_eq" in parts:
            parts["A_eq"].value = A[equal]
            parts["b_eq"].value = upper[equal]
        if "G" in parts:
            parts["G"].value = A[~equal]
            parts["h_l"].value = np.clip(lower[~equal], -BIG_BOUND, BIG_BOUND)
            parts["h_u"].value = np.clip(upper[~equal], -BIG_BOUND, BIG_BOUND)
        if warm_start is not None:
            parts["x"].value = np.asarray(warm_start, dtype=float)
        problem = parts["problem"]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(
                    solver=self._solver,
                    warm_start=warm_start is not None,
                    verbose=False,
                    **self._solver_options,
                )
        except cp.error.SolverError as error:
            seconds = time.perf_counter() - began
            return QpResult(QpStatus.FAILED, None, -1, seconds, f"solver error: {error}")
        seconds = time.perf_counter() - began
        raw = str(problem.status)
        status = {
            cp.OPTIMAL: QpStatus.OPTIMAL,
            cp.INFEASIBLE: QpStatus.INFEASIBLE,
            cp.INFEASIBLE_INACCURATE: QpStatus.INFEASIBLE,
            cp.USER_LIMIT: QpStatus.ITERATION_LIMIT,
        }.get(raw, QpStatus.FAILED)
        x = parts["x"].value
        solution = None if x is None or status != QpStatus.OPTIMAL else np.array(x, dtype=float)
        iterations = int(getattr(problem.solver_stats, "num_iters", None) or -1)
        return QpResult(status, solution, iterations, seconds, raw)
