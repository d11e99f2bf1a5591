"""The MPC's QP written in CVXPY and solved with OSQP: the baseline backend ``"cvxpy"``.

``solve_qp_cvxpy`` takes the tick's stacked QP exactly as the persistent OSQP workspace holds
it (``nerfreach.planning.qp.program.MpcProgram.qp_matrices``)::

    minimize 0.5 x'Px + q'x   subject to   l <= A x <= u      (P: upper triangle or full)

and states it as a fresh ``cvxpy.Problem`` on every call, as a user of a modelling language
would per tick: CVXPY canonicalizes the problem and calls OSQP, which starts cold. Rows with
``l == u`` become equalities, infinite bounds are dropped. The answer is a
:class:`~nerfreach.planning.qp.osqp_workspace.QpAnswer` with the primal solution and the duals
in OSQP's convention (one per row, ``y = λ_upper − λ_lower``), so the MPC checks and uses it
exactly as the default backend's.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from nerfreach.errors import NerfreachError
from nerfreach.planning.qp.osqp_workspace import QpAnswer

__all__ = ["solve_qp_cvxpy"]


def _full_symmetric(P: sp.spmatrix | np.ndarray) -> sp.csc_matrix:
    """The full symmetric matrix of ``P`` given as its upper triangle (or already full)."""
    P = sp.csc_matrix(P, dtype=float)
    if sp.tril(P, k=-1).nnz == 0:  # an upper triangle, as OSQP takes it
        return sp.csc_matrix(P + sp.triu(P, k=1).T)
    if abs(P - P.T).max() > 1e-12 * max(1.0, abs(P).max()):
        raise NerfreachError("solve_qp_cvxpy: P must be symmetric or an upper triangle")
    return P


def solve_qp_cvxpy(
    P: sp.spmatrix | np.ndarray,
    q: np.ndarray,
    A: sp.spmatrix | np.ndarray,
    l: np.ndarray,  # noqa: E741 - OSQP's name for the lower bounds
    u: np.ndarray,
    *,
    eps_abs: float = 1e-3,
    eps_rel: float = 1e-3,
    max_iter: int = 4000,
    polish: bool = True,
) -> QpAnswer:
    """Solves ``min 0.5 x'Px + q'x  s.t.  l <= Ax <= u`` through CVXPY with OSQP.

    Args:
        P: ``(n, n)`` cost matrix (upper triangle, as OSQP takes it, or full symmetric).
        q: ``(n,)`` linear cost.
        A: ``(m, n)`` constraint matrix.
        l: ``(m,)`` lower bounds (``-inf``: none).
        u: ``(m,)`` upper bounds (``inf``: none).
        eps_abs: OSQP's absolute tolerance.
        eps_rel: OSQP's relative tolerance.
        max_iter: OSQP's iteration limit.
        polish: OSQP's solution polishing.

    Returns:
        The answer: ``solution`` (None when CVXPY returned none), ``duals`` (one per row),
        ``cost`` (``0.5 x'Px + q'x``), ``iterations``, ``solved``, ``iteration_limit``,
        ``status`` (CVXPY's).
    """
    import cvxpy as cp

    q = np.asarray(q, dtype=float).ravel()
    n = q.size
    A = sp.csr_matrix(A)
    lower = np.asarray(l, dtype=float).ravel()
    upper = np.asarray(u, dtype=float).ravel()
    if A.shape != (lower.size, n) or upper.shape != lower.shape:
        raise NerfreachError(
            f"solve_qp_cvxpy: expected A (m, {n}) and bounds (m,), got A {A.shape}, "
            f"l {lower.shape}, u {upper.shape}"
        )
    P_full = _full_symmetric(P)
    if P_full.shape != (n, n):
        raise NerfreachError(f"solve_qp_cvxpy: expected P ({n}, {n}), got {P_full.shape}")

    equal = np.isfinite(lower) & np.isfinite(upper) & (lower == upper)
    has_upper = np.isfinite(upper) & ~equal
    has_lower = np.isfinite(lower) & ~equal
    x = cp.Variable(n)
    constraints = []
    groups = []
    for mask, kind in ((equal, "eq"), (has_upper, "upper"), (has_lower, "lower")):
        rows = np.flatnonzero(mask)
        if rows.size == 0:
            continue
        block = A[rows]
        if kind == "eq":
            constraints.append(block @ x == upper[rows])
        elif kind == "upper":
            constraints.append(block @ x <= upper[rows])
        else:
            constraints.append(block @ x >= lower[rows])
        groups.append((rows, kind))
    objective = cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(P_full)) + q @ x)
    problem = cp.Problem(objective, constraints)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "may be inaccurate": see ``status``
            problem.solve(
                solver=cp.OSQP,
                eps_abs=float(eps_abs),
                eps_rel=float(eps_rel),
                max_iter=int(max_iter),
                polishing=bool(polish),
                warm_starting=False,
                verbose=False,
            )
    except cp.error.SolverError as error:
        return QpAnswer(
            solution=None,
            duals=None,
            cost=float("inf"),
            iterations=-1,
            solved=False,
            iteration_limit=False,
            status=f"solver error: {error}",
        )
    status = str(problem.status)
    solution = None if x.value is None else np.asarray(x.value, dtype=float).copy()
    duals = None
    if solution is not None:
        duals = np.zeros(lower.size)
        for (rows, kind), constraint in zip(groups, constraints, strict=True):
            value = np.asarray(constraint.dual_value, dtype=float).ravel()
            # CVXPY's duals are >= 0 for inequalities; OSQP's y is λ_upper − λ_lower. The
            # equalities' sign is fixed below by stationarity, P x + q + A' y = 0.
            duals[rows] += value if kind in ("eq", "upper") else -value
        if any(kind == "eq" for _, kind in groups):
            duals = _equality_sign(P_full, q, A, solution, duals, groups)
    stats = problem.solver_stats
    iterations = int(getattr(stats, "num_iters", None) or -1)
    cost = float("inf")
    if solution is not None:
        cost = float(0.5 * solution @ (P_full @ solution) + q @ solution)
    solved = status == cp.OPTIMAL
    return QpAnswer(
        solution=solution,
        duals=duals,
        cost=cost,
        iterations=iterations,
        solved=solved,
        iteration_limit=status == cp.OPTIMAL_INACCURATE and iterations >= int(max_iter),
        status=status,
    )


def _equality_sign(P_full, q, A, solution, duals, groups) -> np.ndarray:
    """Chooses the equality duals' sign that satisfies stationarity ``Px + q + A'y = 0``."""
    rows = next(rows for rows, kind in groups if kind == "eq")
    flipped = duals.copy()
    flipped[rows] = -flipped[rows]
    gradient = P_full @ solution + q
    keep = np.linalg.norm(gradient + A.T @ duals)
    flip = np.linalg.norm(gradient + A.T @ flipped)
    return duals if keep <= flip else flipped
