"""Planner variants: the no-tube settings, the CVXPY backend, the open-loop GCS schedule."""

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from nerfreach.campaigns.variants import no_tube_settings, zero_error_sets
from nerfreach.geometry import Polytope
from nerfreach.planning import MpcSettings
from nerfreach.planning.paths.gcs_open_loop import (
    path_corners,
    plan_gcs_open_loop,
    rest_to_rest_inputs,
)
from nerfreach.planning.qp.cvxpy_backend import solve_qp_cvxpy
from nerfreach.planning.safety.verification import check_clearance


def _zoh(start, inputs, h):
    """Step-by-step exact ZOH of the double integrator (independent of the project's)."""
    p, v = np.array(start[:3], float), np.array(start[3:], float)
    states = [np.concatenate([p, v])]
    for u in inputs:
        p = p + h * v + 0.5 * h * h * u
        v = v + h * u
        states.append(np.concatenate([p, v]))
    return np.array(states)


def test_no_tube_settings_drop_the_chord_margin_and_the_tightening():
    settings = MpcSettings(horizon=12, actuation_error=0.1)
    ablated = no_tube_settings(settings)
    assert settings.chord_deviation > 0 and ablated.chord_deviation == 0.0
    assert ablated.constraint_tightening == 1e-5 < settings.constraint_tightening
    assert ablated.solver_tolerance == ablated.refinement_tolerance == 1e-7
    assert ablated.horizon == 12 and ablated.actuation_error == 0.1
    assert ablated.nominal_acceleration == settings.nominal_acceleration
    zero = zero_error_sets(settings)
    directions = np.random.default_rng(0).normal(size=(20, 3))
    support = zero.position_support(directions)
    assert support.shape == (settings.horizon + 1, 20)
    np.testing.assert_allclose(support, 0.0, atol=1e-12)
    np.testing.assert_allclose(zero.position_tube_support(directions), 0.0, atol=1e-12)


def _random_qp(seed, n=12, m=20):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    q = rng.normal(size=n)
    A = rng.normal(size=(m, n))
    lower, upper = -rng.uniform(0.2, 1.0, m), rng.uniform(0.2, 1.0, m)
    lower[:3] = upper[:3] = rng.uniform(-0.2, 0.2, 3)  # equalities
    upper[3:6] = np.inf
    lower[6:9] = -np.inf
    return P, q, A, lower, upper


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cvxpy_backend_matches_osqp_on_the_same_matrices(seed):
    P, q, A, lower, upper = _random_qp(seed)
    answer = solve_qp_cvxpy(
        sp.triu(P).tocsc(), q, sp.csc_matrix(A), lower, upper, eps_abs=1e-8, eps_rel=1e-8
    )
    solver = osqp.OSQP()
    solver.setup(
        sp.triu(P).tocsc(),
        q,
        sp.csc_matrix(A),
        lower,
        upper,
        eps_abs=1e-8,
        eps_rel=1e-8,
        polishing=True,
        verbose=False,
    )
    reference = solver.solve()
    assert answer.solved and answer.status == "optimal"
    np.testing.assert_allclose(answer.solution, reference.x, atol=1e-5)
    np.testing.assert_allclose(answer.cost, reference.info.obj_val, rtol=1e-6, atol=1e-8)
    # Duals in OSQP's convention: stationarity P x + q + A' y = 0.
    np.testing.assert_allclose(P @ answer.solution + q + A.T @ answer.duals, 0.0, atol=1e-5)
    np.testing.assert_allclose(answer.duals, reference.y, atol=1e-4)


def test_cvxpy_backend_solves_an_equality_qp_in_closed_form():
    # minimize 0.5 |x|^2 - c'x  subject to  1'x = 1: x = c - (1'c - 1)/n 1 (a projection).
    c = np.array([0.3, -0.2, 0.9, 0.1])
    n = c.size
    answer = solve_qp_cvxpy(
        sp.eye(n), -c, np.ones((1, n)), [1.0], [1.0], eps_abs=1e-10, eps_rel=1e-10
    )
    np.testing.assert_allclose(answer.solution, c - (c.sum() - 1.0) / n, atol=1e-7)


def test_path_corners_keep_the_turns_only():
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0], [1, 2, 3.0]])
    dense = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        dense += [a + t * (b - a) for t in np.linspace(0, 1, 7)[1:]]
    np.testing.assert_allclose(path_corners(np.array(dense)), corners, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_rest_to_rest_schedule_passes_every_corner_at_rest_within_the_bounds(seed):
    rng = np.random.default_rng(seed)
    corners = np.cumsum(rng.uniform(-2.0, 2.0, (5, 3)), axis=0)
    corners[1] = corners[0] + [0.01, 0.0, 0.0]  # a tiny segment
    u_max, v_max, h = 1.9, 1.5, 0.1
    inputs = rest_to_rest_inputs(corners, u_max, v_max, h)
    states = _zoh(np.concatenate([corners[0], np.zeros(3)]), inputs, h)
    assert np.all(np.abs(inputs) <= u_max + 1e-12)
    assert np.all(np.abs(states[:, 3:]) <= v_max + 1e-9)
    # The segment ends are visited in order, at rest; the path never leaves the segments.
    at_rest = np.flatnonzero(np.linalg.norm(states[:, 3:], axis=1) < 1e-9)
    visited = states[at_rest, :3]
    for corner in corners:
        assert np.min(np.linalg.norm(visited - corner, axis=1)) < 1e-9
    np.testing.assert_allclose(states[-1], np.concatenate([corners[-1], np.zeros(3)]), atol=1e-9)


def test_gcs_open_loop_nominal_path_is_collision_free_and_ends_at_the_goal():
    free = Polytope.box([0.0, 0.0, 0.0], [6.0, 4.0, 3.0])
    wall = Polytope.box([2.5, -1.0, -1.0], [3.5, 2.8, 4.0])  # pass at y > 2.8
    start, goal = np.array([0.5, 0.5, 1.5]), np.array([5.5, 0.5, 1.5])
    plan = plan_gcs_open_loop(
        free, [wall], start, goal, max_acceleration=1.8, max_speed=2.0, time_step=0.1
    )
    assert plan.success, plan.status
    assert plan.path_length > np.linalg.norm(goal - start) + 1.0
    states = _zoh(np.concatenate([start, np.zeros(3)]), plan.inputs, 0.1)
    np.testing.assert_allclose(states[-1, :3], goal, atol=1e-9)
    times = 0.1 * np.arange(len(states))
    point = Polytope.box([-1e-3] * 3, [1e-3] * 3)
    report = check_clearance(
        times,
        states[:, :3],
        states[:, 3:],
        np.vstack([plan.inputs, np.zeros((1, 3))]),
        point,
        [wall],
    )
    assert report.collisions == 0 and report.min_clearance_m > 0.05
    blocked = plan_gcs_open_loop(
        free,
        [Polytope.box([2.5, -1, -1], [3.5, 5, 4])],
        start,
        goal,
        max_acceleration=1.8,
        max_speed=2.0,
        time_step=0.1,
    )
    assert not blocked.success and len(blocked.inputs) == 0
    np.testing.assert_allclose(blocked.input_at(0), 0.0)


def test_every_variant_runs_through_the_campaign_runner():
    from nerfreach.campaigns.runner import SceneCache, execute_run
    from nerfreach.campaigns.schema import RunSpec
    from nerfreach.scenarios import scenario_path

    cache = SceneCache()
    rows = {}
    for variant in ("default", "no_tube", "cvxpy", "gcs_open_loop"):
        run = RunSpec("s2", str(scenario_path("s2")), 4, "facets", 1.0, 2.0, variant, 1.0)
        rows[variant] = execute_run(cache, run)
        assert rows[variant]["status"] == "ok", rows[variant].get("traceback")
        assert rows[variant]["metrics"]["seed"] == 4
    assert cache.resolved_count == 1  # the scene is resolved once for all four runs
    for variant in ("default", "no_tube", "cvxpy"):
        assert rows[variant]["metrics"]["mpc_ticks"] == len(rows[variant]["tick_ms"]) == 10
    open_loop = rows["gcs_open_loop"]["metrics"]
    assert open_loop["mpc_ticks"] == 0 and rows["gcs_open_loop"]["tick_ms"] == []
    assert open_loop["guide_status"].startswith("path through")


def test_open_loop_runs_under_the_adversarial_actuation_error():
    """The open loop's only error is W: the adversarial corner, logged as applied."""
    from nerfreach.campaigns.runner import SceneCache, execute_run
    from nerfreach.campaigns.schema import RunSpec
    from nerfreach.scenarios import scenario_path

    run = RunSpec(
        "s2", str(scenario_path("s2")), 4, "facets", 1.0, 1.0, "gcs_open_loop", 2.0,
        errors="adversarial", error_scale=2.0,
    )  # fmt: skip
    row = execute_run(SceneCache(), run)
    assert row["status"] == "ok", row.get("traceback")
    assert row["errors"] == "adversarial" and row["error_scale"] == 2.0
    assert row["metrics"]["max_integration_gap_m"] < 1e-9  # the logged w is what it applied
