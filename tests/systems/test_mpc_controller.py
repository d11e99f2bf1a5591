"""MpcController: a periodic tick, the control as a zero-order hold, plan and statistics."""

import functools

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.planning.paths.guide import GuideSettings
from nerfreach.reach import Box, LinearSystem, error_sets
from nerfreach.systems import MpcController

SETTINGS = MpcSettings(
    horizon=10, time_step=0.1, max_acceleration=2.0, max_speed=1.5, actuation_error=0.1
)
ARENA = Polytope.box([0.0] * 3, [8.0] * 3)
BODY = Polytope.box([-0.1] * 3, [0.1] * 3)
GOAL = Polytope.box([6.0] * 3, [6.5] * 3)
OBSTACLES = [Polytope.box([3.0, 3.0, 3.0], [4.0, 4.0, 4.0]), Polytope.box([1, 5, 1], [2, 6, 2])]
STATE = np.array([1.0, 1.0, 1.0, 0.2, 0.0, -0.1])


def _error_sets():
    return error_sets(
        LinearSystem.double_integrator(3),
        Box.symmetric([0.0] * 6),
        Box.symmetric([SETTINGS.actuation_error] * 3),
        SETTINGS.time_step,
        SETTINGS.horizon,
    )


def _fixed_controller(problem_factory=MpcProblem):
    """The controller alone in a diagram, with every input fixed; returns (sim, ctrl, log)."""
    builder = DiagramBuilder()
    controller = builder.AddSystem(MpcController(SETTINGS, ARENA, problem_factory=problem_factory))
    log = LogVectorOutput(controller.get_control_output_port(), builder, 0.05)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = controller.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    controller.get_state_input_port().FixValue(context, STATE)
    controller.get_body_input_port().FixValue(context, BODY)
    controller.get_goal_input_port().FixValue(context, GOAL)
    controller.get_obstacles_input_port().FixValue(context, OBSTACLES)
    controller.get_error_sets_input_port().FixValue(context, _error_sets())
    return simulator, controller, log


def test_first_tick_applies_the_plans_first_input():
    simulator, controller, _ = _fixed_controller()
    simulator.AdvanceTo(0.01)
    context = controller.GetMyContextFromRoot(simulator.get_context())
    reference = MpcProblem(SETTINGS, ARENA, BODY, GOAL, OBSTACLES, _error_sets()).solve(STATE, 0.0)
    plan = controller.get_plan_output_port().Eval(context)
    assert plan.success and not plan.fallback
    np.testing.assert_allclose(plan.positions[0], STATE[:3])
    np.testing.assert_allclose(plan.inputs, reference.inputs, atol=1e-6)
    control = controller.get_control_output_port().Eval(context)
    np.testing.assert_allclose(control, plan.inputs[0])
    # The first input respects U minus W.
    assert np.all(np.abs(control) <= SETTINGS.max_acceleration - SETTINGS.actuation_error + 1e-9)


def test_control_is_a_zero_order_hold_and_ticks_are_counted():
    simulator, controller, log = _fixed_controller()
    simulator.AdvanceTo(0.35)
    root = simulator.get_context()
    context = controller.GetMyContextFromRoot(root)
    statistics = controller.get_statistics(context)
    np.testing.assert_allclose(statistics.times, [0.0, 0.1, 0.2, 0.3])
    assert statistics.num_ticks == 4 and statistics.num_fallbacks == 0
    assert len(statistics.solve_ms) == 4 and min(statistics.solve_ms) > 0.0
    summary = statistics.solve_ms_summary()
    assert summary["median"] <= summary["p95"] <= summary["max"]
    # Logged every 0.05 s (a publish at a tick's time sees the value before that tick's
    # update): tick k's control is held on (0.1 k, 0.1 (k + 1)].
    found = log.FindLog(root)
    times, data = np.asarray(found.sample_times()), np.asarray(found.data()).T
    controls = np.asarray(statistics.controls)
    for k in range(3):
        for t in (0.1 * k + 0.05, 0.1 * (k + 1)):
            np.testing.assert_allclose(data[np.isclose(times, t)][0], controls[k])


def test_injected_failures_fall_back_to_the_shifted_plan():
    failing = functools.partial(MpcProblem, failure_injector=lambda tick: tick >= 1)
    simulator, controller, _ = _fixed_controller(failing)
    simulator.AdvanceTo(0.01)
    context = controller.GetMyContextFromRoot(simulator.get_context())
    first = controller.get_plan(context)
    simulator.AdvanceTo(0.25)
    context = controller.GetMyContextFromRoot(simulator.get_context())
    statistics = controller.get_statistics(context)
    assert statistics.fallbacks == (False, True, True)
    assert statistics.num_fallbacks == 2
    plan = controller.get_plan(context)
    assert plan.fallback
    # The fallback at t = 0.2 applies the first plan's input for its third step.
    np.testing.assert_allclose(
        controller.get_control_output_port().Eval(context), first.inputs[2], atol=1e-12
    )


def test_initialization_rebuilds_the_problem_for_a_new_simulation():
    simulator, controller, _ = _fixed_controller()
    simulator.AdvanceTo(0.15)
    first_problem = controller.problem
    simulator.get_mutable_context().SetTime(0.0)
    simulator.Initialize()
    assert controller.problem is not first_problem
    context = controller.GetMyContextFromRoot(simulator.get_context())
    assert controller.get_statistics(context).num_ticks == 0


def test_guide_progress_is_held_in_the_context():
    """With a global guide the progress along its path is abstract state: it equals the
    projection of the (fixed) state on the path, and a new initialization clears it."""
    builder = DiagramBuilder()
    controller = builder.AddSystem(
        MpcController(
            SETTINGS,
            ARENA,
            global_guide=True,
            guide_settings=GuideSettings(max_regions=6, num_samples=400),
            guide_lookahead=0.5,
        )
    )
    simulator = Simulator(builder.Build())
    context = controller.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    controller.get_state_input_port().FixValue(context, STATE)
    controller.get_body_input_port().FixValue(context, BODY)
    controller.get_goal_input_port().FixValue(context, GOAL)
    controller.get_obstacles_input_port().FixValue(context, OBSTACLES)
    simulator.AdvanceTo(0.25)
    guide = controller.guide
    assert guide is not None and guide.success, guide.status
    context = controller.GetMyContextFromRoot(simulator.get_context())
    assert controller.get_guide_progress(context) == pytest.approx(guide.project(STATE[:3]))
    clone = controller.GetMyContextFromRoot(simulator.get_context().Clone())
    simulator.get_mutable_context().SetTime(0.0)
    simulator.Initialize()
    context = controller.GetMyContextFromRoot(simulator.get_context())
    assert controller.get_guide_progress(context) == 0.0
    assert controller.get_guide_progress(clone) == pytest.approx(guide.project(STATE[:3]))
