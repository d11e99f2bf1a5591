"""The condensed MPC QP and its backends against independent references.

References: the ZOH discretization by ``scipy.linalg.expm`` of the continuous double
integrator, simulated step by step; the uncondensed QP (states as variables, dynamics as
equality rows) written out here in CVXPY and solved by Clarabel at high accuracy.
"""

from __future__ import annotations

import sys

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg

from nerfreach.errors import NerfreachError
from nerfreach.planning.qp import (
    BACKEND_NAMES,
    CondensedCost,
    CondensedMpcQp,
    PositionRows,
    QpStatus,
    make_backend,
    prediction_matrices,
)

BOX = np.vstack([np.eye(3), -np.eye(3)])
U_MAX, V_MAX = 2.0, 1.5


def zoh(h: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of the 3-D double integrator from the matrix exponential."""
    Ac = np.zeros((9, 9))
    Ac[0:3, 3:6] = np.eye(3)
    Ac[3:6, 6:9] = np.eye(3)
    M = scipy.linalg.expm(Ac * h)
    return M[:6, :6], M[:6, 6:]


def test_prediction_matches_expm_simulation() -> None:
    rng = np.random.default_rng(0)
    for N, h in ((1, 0.3), (7, 0.05), (20, 0.1)):
        pred = prediction_matrices(N, h)
        Ad, Bd = zoh(h)
        x0 = rng.normal(size=6)
        U = rng.normal(size=3 * N)
        x = x0.copy()
        for k in range(N + 1):
            np.testing.assert_allclose(
                pred.position_state[k] @ x0 + pred.position_input[k] @ U, x[:3], atol=1e-12
            )
            np.testing.assert_allclose(
                pred.velocity_state[k] @ x0 + pred.velocity_input[k] @ U, x[3:], atol=1e-12
            )
            # causality: the state at k does not depend on u_k..u_{N−1}
            assert not np.any(pred.position_input[k][:, 3 * k :])
            if k < N:
                x = Ad @ x + Bd @ U[3 * k : 3 * k + 3]


def random_instance(seed: int, N: int = 12, h: float = 0.1, rows: int = 30):
    """A feasible instance: rows satisfied (with random slack) by a braking trajectory (its
    positions are returned last)."""
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(-0.8, 0.8, 3)
    x0 = np.concatenate([rng.uniform(-1, 1, 3), v0])
    delta = rng.uniform(-0.5, 0.5, (N, 3))
    delta -= delta.mean(axis=0)  # Σ δ_k = 0 keeps v_N = 0
    U = (np.tile(-v0 / (N * h), (N, 1)) + delta).ravel()
    pred = prediction_matrices(N, h)
    p = pred.position_state @ x0 + pred.position_input @ U
    step = rng.integers(1, N + 1, rows)
    normal = rng.normal(size=(rows, 3))
    value = np.einsum("md,md->m", normal, p[step])
    slack = rng.uniform(0.0, 0.3, rows)
    lower = np.where(rng.random(rows) < 0.7, value - slack, -np.inf)
    upper = np.where(np.isinf(lower), value + slack, np.inf)
    goal = rng.uniform(-3, 3, 3)
    goal_upper = np.concatenate([goal + 0.4, -(goal - 0.4)])
    error = (BOX, np.full(6, 0.05))
    return x0, PositionRows(step, normal, lower, upper), goal_upper, goal, error, p


def uncondensed(N, h, cost, x0, rows, goal_upper, error, goal_center, target):
    """The QP with the states as variables, solved by Clarabel: ``(U, objective)``."""
    Ad, Bd = zoh(h)
    x = cp.Variable((N + 1, 6))
    u = cp.Variable((N, 3))
    y, e = cp.Variable(3), cp.Variable(3)
    p, v = x[:, :3], x[:, 3:]
    cons = [x[0] == x0, cp.abs(u) <= U_MAX, v[N] == 0, BOX @ y <= goal_upper]
    cons += [error[0] @ e <= error[1]]
    cons += [x[1:] == x[:-1] @ Ad.T + u @ Bd.T, cp.abs(v[1:N]) <= V_MAX]
    R = np.zeros((rows.count, 3 * (N + 1)))
    for i, (j, a) in enumerate(zip(rows.step, rows.normal, strict=True)):
        R[i, 3 * j : 3 * j + 3] = a
    values = R @ cp.reshape(p, (3 * (N + 1),), order="C")
    low, high = np.isfinite(rows.lower), np.isfinite(rows.upper)
    cons += [values[low] >= rows.lower[low], values[high] <= rows.upper[high]]
    terms = [cost.input_weight * cp.sum_squares(u), cost.velocity_weight * cp.sum_squares(v[1:])]
    if target is None:
        terms.append(cost.goal_weight * cp.sum_squares(p[N] - goal_center))
        terms += [cost.running_goal_weight * cp.sum_squares(p[k] - y) for k in range(1, N + 1)]
    else:
        terms += [cost.running_goal_weight * cp.sum_squares(p[k] - target) for k in range(1, N + 1)]
        terms.append(cost.goal_weight * cp.sum_squares(p[N] - target))
    terms.append(cost.regularization_weight * (cp.sum_squares(e) + cp.sum_squares(y - goal_center)))
    problem = cp.Problem(cp.Minimize(sum(terms)), cons)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert problem.status == cp.OPTIMAL
    return u.value.ravel(), problem.value


@pytest.mark.parametrize(
    "seed, tracking, cost",
    [
        (0, False, CondensedCost()),
        (1, False, CondensedCost(velocity_weight=0.2, regularization_weight=0.01)),
        (2, True, CondensedCost(regularization_weight=0.01)),
        (3, False, CondensedCost(goal_weight=2.0, input_weight=0.05)),
    ],
)
def test_condensed_optimum_equals_uncondensed(seed: int, tracking: bool, cost) -> None:
    N, h = 12, 0.1
    x0, rows, goal_upper, goal, error, _ = random_instance(seed, N, h)
    target = goal + 0.5 if tracking else None
    qp_model = CondensedMpcQp(N, h, cost, U_MAX, V_MAX, BOX, error)
    qp = qp_model.qp(x0, rows, goal_upper, goal_center=goal, target=target)
    result = make_backend("daqp", primal_tol=1e-10).solve(
        qp.H, qp.f, qp.A, qp.lower, qp.upper, (qp.variable_lower, qp.variable_upper)
    )
    assert result.status == QpStatus.OPTIMAL
    U_ref, objective_ref = uncondensed(N, h, cost, x0, rows, goal_upper, error, goal, target)
    np.testing.assert_allclose(result.x[qp_model.u_slice], U_ref, atol=1e-6)
    assert qp.objective(result.x) == pytest.approx(objective_ref, abs=1e-6, rel=1e-8)
    assert qp.violation(result.x) <= 1e-9
    # some position rows are active, so the instance tests the rows, not only the cost
    values = (qp.A @ result.x)[qp_model.num_fixed_rows :]
    lower, upper = qp.lower[qp_model.num_fixed_rows :], qp.upper[qp_model.num_fixed_rows :]
    assert np.sum((values - lower < 1e-7) | (upper - values < 1e-7)) >= 1


ACCURATE_OPTIONS = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
    "daqp": {"primal_tol": 1e-10},
    "cvxpy": {"solver": "CLARABEL"},
}


@pytest.mark.parametrize("name", BACKEND_NAMES)
def test_backends_agree(name: str) -> None:
    N, h = 10, 0.1
    reference = make_backend("daqp", primal_tol=1e-10)
    backend = make_backend(name, **ACCURATE_OPTIONS.get(name, {}))
    for seed in range(3):
        x0, rows, goal_upper, goal, error, _ = random_instance(10 + seed, N, h, rows=20)
        qp = CondensedMpcQp(N, h, CondensedCost(), U_MAX, V_MAX, BOX, error).qp(
            x0, rows, goal_upper
        )
        bounds = (qp.variable_lower, qp.variable_upper)
        expected = reference.solve(qp.H, qp.f, qp.A, qp.lower, qp.upper, bounds)
        result = backend.solve(qp.H, qp.f, qp.A, qp.lower, qp.upper, bounds, expected.x)
        assert result.status == QpStatus.OPTIMAL, result.raw_status
        tolerance = 1e-4 if name == "drake-osqp" else 1e-6  # Drake's OSQP tolerances
        assert qp.objective(result.x) == pytest.approx(qp.objective(expected.x), abs=tolerance)
        np.testing.assert_allclose(result.x[: 3 * N], expected.x[: 3 * N], atol=100 * tolerance)


@pytest.mark.parametrize("name", BACKEND_NAMES)
def test_backends_report_infeasible(name: str) -> None:
    N, h = 10, 0.1
    x0, rows, goal_upper, goal, error, _ = random_instance(20, N, h, rows=5)
    far = PositionRows(
        np.concatenate([rows.step, [N]]),
        np.vstack([rows.normal, [[1.0, 0.0, 0.0]]]),
        np.concatenate([rows.lower, [50.0]]),  # 50 m away in 1 s at 2 m/s²: out of reach
        np.concatenate([rows.upper, [np.inf]]),
    )
    qp = CondensedMpcQp(N, h, CondensedCost(), U_MAX, V_MAX, BOX, error).qp(x0, far, goal_upper)
    backend = make_backend(name)
    result = backend.solve(
        qp.H, qp.f, qp.A, qp.lower, qp.upper, (qp.variable_lower, qp.variable_upper)
    )
    assert result.status == QpStatus.INFEASIBLE, result.raw_status
    assert result.x is None


def test_redundant_rows_are_met_by_every_admissible_input() -> None:
    N, h = 8, 0.1
    rng = np.random.default_rng(5)
    x0, rows, goal_upper, goal, error, feasible = random_instance(30, N, h, rows=10)
    # far rows: some hold over the whole reachable box, some do not
    step = rng.integers(1, N + 1, 200)
    normal = rng.normal(size=(200, 3))
    # met by the feasible trajectory, by 0-8 m
    lower = np.einsum("md,md->m", normal, feasible[step]) - rng.uniform(0.0, 8.0, 200)
    far = PositionRows(
        np.concatenate([rows.step, step]),
        np.vstack([rows.normal, normal]),
        np.concatenate([rows.lower, lower]),
        np.concatenate([rows.upper, np.full(200, np.inf)]),
    )
    model = CondensedMpcQp(N, h, CondensedCost(), U_MAX, V_MAX, BOX, error)
    kept = model.qp(x0, far, goal_upper)
    full = model.qp(x0, far, goal_upper, drop_redundant=False)
    dropped = np.setdiff1d(full.position_rows, kept.position_rows)
    assert 20 < len(dropped) < 190
    # Monte Carlo over the input box (corners included): every dropped row holds
    pred = prediction_matrices(N, h)
    U = rng.uniform(-U_MAX, U_MAX, (2000, 3 * N))
    U[:500] = U_MAX * np.sign(U[:500])
    p = np.einsum("jdc,sc->sjd", pred.position_input, U) + pred.position_state @ x0
    values = np.einsum("md,smd->sm", far.normal[dropped], p[:, far.step[dropped]])
    assert np.all(values >= far.lower[dropped])
    # the optimum is the same with and without them
    daqp = make_backend("daqp", primal_tol=1e-10)
    answers = [
        daqp.solve(qp.H, qp.f, qp.A, qp.lower, qp.upper, (qp.variable_lower, qp.variable_upper))
        for qp in (kept, full)
    ]
    assert all(answer.status == QpStatus.OPTIMAL for answer in answers)
    np.testing.assert_allclose(answers[0].x, answers[1].x, atol=1e-8)


def test_rows_on_the_initial_position_are_checked_not_solved() -> None:
    x0 = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    rows = PositionRows(np.array([0, 0, 3]), np.eye(3), np.array([0.5, -1, -1]), np.full(3, 2.0))
    model = CondensedMpcQp(5, 0.1, CondensedCost(), U_MAX, V_MAX, BOX, (BOX, np.ones(6)))
    qp = model.qp(x0, rows, np.ones(6), drop_redundant=False)
    assert qp.fixed_violation == 0.0 and list(qp.position_rows) == [2]
    violated = PositionRows(rows.step, rows.normal, np.array([1.25, -1, -1]), rows.upper)
    assert model.qp(x0, violated, np.ones(6)).fixed_violation == pytest.approx(0.25)


def test_unknown_backend_lists_the_known_ones() -> None:
    with pytest.raises(NerfreachError, match="expected one of daqp, piqp, osqp") as error:
        make_backend("qpoases")
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("name, package", [("daqp", "daqp"), ("piqp", "piqp"), ("osqp", "osqp")])
def test_missing_package_names_the_pip_package(monkeypatch, name: str, package: str) -> None:
    monkeypatch.setitem(sys.modules, package, None)  # import raises ImportError
    with pytest.raises(NerfreachError, match=f"pip install {package}") as error:
        make_backend(name)
    assert "\n" not in str(error.value)
