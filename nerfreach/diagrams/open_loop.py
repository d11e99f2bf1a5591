"""The open-loop baseline's diagram: a fixed input schedule drives the same plant under W.

::

    OpenLoopController ──u──► Multiplexer ──[u; w]──► plant (LinearSystem) ──x──► state log
    BoxNoiseSource ──w──────────┘

No state feedback, no reachable sets: the schedule of
:func:`nerfreach.planning.paths.gcs_open_loop.plan_gcs_open_loop` is played as it is, and the
actuation error (seeded as in the navigation diagram, so a seed draws the same ``w``) makes
the robot drift from the planned path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Multiplexer, VectorLogSink

from nerfreach.diagrams.navigation import Trajectory, actuation_error_source, logged_states
from nerfreach.planning.paths.gcs_open_loop import OpenLoopPlan
from nerfreach.scenarios import ResolvedScenario
from nerfreach.systems import (
    AdversarialActuationError,
    BoxNoiseSource,
    make_double_integrator_plant,
)
from nerfreach.systems.open_loop_controller import OpenLoopController

__all__ = ["OpenLoopDiagram", "build_open_loop_diagram", "read_open_loop_trajectory"]


@dataclass
class OpenLoopDiagram:
    """The built open-loop diagram and handles to its parts."""

    diagram: Diagram
    resolved: ResolvedScenario
    plant: object
    controller: OpenLoopController
    actuation_error: BoxNoiseSource | AdversarialActuationError
    state_log: VectorLogSink
    estimator: None = None
    corridor_planner: None = None

    def set_initial_state(self, context: Context) -> None:
        """Puts the scenario's start state into the plant's part of the root ``context``."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        plant_context.SetContinuousState(np.asarray(self.resolved.start_state, dtype=float))


def build_open_loop_diagram(
    resolved: ResolvedScenario, plan: OpenLoopPlan, seed: int | None = None
) -> OpenLoopDiagram:
    """Wires the open-loop diagram: ``plan``'s inputs plus the scenario's simulated W
    (random and seeded, or adversarial: ``dynamics.errors``, ``dynamics.error_scale``)."""
    seed = resolved.seed if seed is None else int(seed)
    period = float(plan.time_step)
    builder = DiagramBuilder()
    plant = builder.AddSystem(make_double_integrator_plant(3, with_actuation_error=True))
    error_source = builder.AddNamedSystem(
        "actuation_error", actuation_error_source(resolved, period, seed)
    )
    if isinstance(error_source, AdversarialActuationError):
        builder.Connect(plant.get_output_port(), error_source.get_state_input_port())
    controller = builder.AddNamedSystem("open_loop_controller", OpenLoopController(plan))
    applied = builder.AddNamedSystem("applied_input", Multiplexer([3, 3]))
    builder.Connect(controller.get_control_output_port(), applied.get_input_port(0))
    builder.Connect(error_source.get_noise_output_port(), applied.get_input_port(1))
    builder.Connect(applied.get_output_port(0), plant.get_input_port())
    state_log = LogVectorOutput(plant.get_output_port(), builder, period)
    state_log.set_name("state_log")
    diagram = builder.Build()
    diagram.set_name(f"open_loop_{resolved.name}")
    return OpenLoopDiagram(
        diagram=diagram,
        resolved=resolved,
        plant=plant,
        controller=controller,
        actuation_error=error_source,
        state_log=state_log,
    )


def read_open_loop_trajectory(navigation: OpenLoopDiagram, context: Context) -> Trajectory:
    """The executed trajectory at the ticks (plus the final state), with the schedule's
    inputs and the error source's draws held on ``[t_k, t_{k+1})``."""
    times, states = logged_states(navigation.state_log, navigation.plant, context)
    period = navigation.controller.control_period
    ticks = [int(np.floor(time / period + 1e-9)) for time in times]
    plan = navigation.controller.plan
    controls = np.array([plan.input_at(tick) for tick in ticks]).reshape(-1, 3)
    source = navigation.actuation_error
    errors = np.array(
        [source.held_error(tick, state) for tick, state in zip(ticks, states, strict=True)]
    ).reshape(-1, 3)
    return Trajectory(times=times, states=states, controls=controls, actuation_errors=errors)
