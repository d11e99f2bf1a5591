"""The MPC on the condensed QP and an exact solver (``MpcSettings.backend``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.planning import MpcSettings
from nerfreach.planning.qp import QpResult, QpStatus, make_backend


def _run(scene, problem, ticks, seed=0):
    """Closed loop: plan.inputs[0] + w (w uniform in W), exactly integrated."""
    rng = np.random.default_rng(seed)
    s = problem.settings
    state = scene.start.copy()
    plans, states = [], [state]
    for tick in range(ticks):
        plan = problem.solve(state, tick * s.time_step)
        plans.append((plan, state))
        w = rng.uniform(-s.actuation_error, s.actuation_error, 3)
        state = scene.exact_step(state, plan.inputs[0] + w, s.time_step)
        states.append(state)
    return plans, np.array(states)


@pytest.mark.parametrize("backend", ["daqp", "piqp"])
def test_condensed_plans_keep_every_constraint_and_reach_the_goal(mpc_scene, backend):
    """Facets mode on an exact solver: every plan passes the constraints re-derived from the
    settings and error sets (independent of the MPC's rows), no tick falls back, and the
    robot ends in the goal."""
    problem = mpc_scene.problem(replace(mpc_scene.settings, backend=backend))
    plans, states = _run(mpc_scene, problem, 70)
    for plan, state in plans:
        assert not plan.fallback, plan.status
        mpc_scene.check_plan_constraints(problem, plan, state)
    assert mpc_scene.goal.contains(states[-1][:3])
    assert "refine" not in " ".join(plan.status for plan, _ in plans)


def test_condensed_corridor_plans_keep_to_their_regions(corridor_scene):
    """Corridor mode on DAQP: both ends of every segment of every plan lie in its assigned
    region shrunk by the segment's tube (re-derived here), and the robot turns the corner."""
    settings = replace(corridor_scene.settings, backend="daqp")
    problem = corridor_scene.problem(settings)
    plans, states = _run(corridor_scene, problem, 110)
    es = corridor_scene.error_sets(settings)
    hold = problem.hold_envelope.position_bound
    eps = settings.exact_chord_deviation
    for plan, _ in plans:
        if plan.fallback:
            continue
        sigma = plan.separation.region_indices
        assert np.all(np.diff(sigma) >= 0)
        for k, index in enumerate(sigma):
            region = corridor_scene.regions[index]
            A = region.A / np.linalg.norm(region.A, axis=1, keepdims=True)
            b = region.b / np.linalg.norm(region.A, axis=1)
            tube = np.asarray(es.position_tube_support(A)).reshape(settings.horizon, -1)[k]
            if k == settings.horizon - 1:
                tube = np.maximum(tube, np.abs(A) @ hold)
            limit = b - tube - np.abs(A).sum(axis=1) * eps
            for point in (plan.positions[k], plan.positions[k + 1]):
                assert np.all(A @ point <= limit + 1e-9), k
    assert sum(plan.fallback for plan, _ in plans) <= 2
    assert corridor_scene.goal.contains(states[-1][:3])


def test_condensed_qp_is_the_programs_qp(mpc_scene):
    """At tight tolerances the uncondensed program (OSQP, 1e-7) and the condensed QP (DAQP)
    give the same first plan from the same state: the same rows, costs and centring."""
    precise = MpcSettings.preset("precise")
    settings = replace(mpc_scene.settings, solver_tolerance=1e-7, constraint_tightening=1e-5)
    assert precise.solver_tolerance == settings.solver_tolerance
    state = mpc_scene.start + np.array([0.0, 0.0, 0.0, 0.3, -0.2, 0.1])
    program = mpc_scene.problem(settings).solve(state)
    condensed = mpc_scene.problem(replace(settings, backend="daqp")).solve(state)
    assert program.success and condensed.success
    np.testing.assert_allclose(condensed.inputs, program.inputs, atol=2e-3)
    assert condensed.cost == pytest.approx(program.cost, rel=1e-3)


class _Corrupting:
    """An injected backend: DAQP's answers, with the inputs of chosen solves pushed out of
    U ⊖ W (a solver bug the exact check must catch)."""

    name = "corrupting"

    def __init__(self, bad: set[int]) -> None:
        self.inner, self.bad, self.calls = make_backend("daqp"), bad, 0

    def solve(self, H, f, A, lower, upper, bounds, warm_start=None) -> QpResult:
        result = self.inner.solve(H, f, A, lower, upper, bounds, warm_start)
        self.calls += 1
        if self.calls in self.bad and result.x is not None:
            result.x = result.x.copy()
            result.x[0] += 5.0
        return result


def test_an_injected_backend_that_lies_is_caught_by_the_check(mpc_scene):
    """A backend whose answers are corrupted on some solves: those ticks fall back to the last
    verified plan (never an unverified input), the others plan as usual."""
    backend = _Corrupting({3, 4, 9})
    settings = replace(mpc_scene.settings, backend="daqp")
    problem = mpc_scene.problem(settings, backend=backend)
    plans, _ = _run(mpc_scene, problem, 12)
    fallbacks = [tick for tick, (plan, _) in enumerate(plans) if plan.fallback]
    assert fallbacks == [2, 3, 8]
    for tick in fallbacks:
        assert "check failed" in plans[tick][0].status
    for plan, _ in plans:
        assert np.all(np.abs(plan.inputs) <= settings.nominal_acceleration + 1e-12)


def test_an_unknown_backend_names_the_field():
    with pytest.raises(NerfreachError, match="MpcSettings.backend: expected") as error:
        MpcSettings(backend="qpoases")
    assert "\n" not in str(error.value)
    assert QpStatus.OPTIMAL == "optimal"
