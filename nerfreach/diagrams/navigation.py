"""The navigation diagram: NeRF geometry, reachable sets, MPC and the double integrator.

::

    NerfGeometrySource(body, goal), GeometrySetSource(obstacles) ──polytopes────┐
    BoxNoiseSource ──w──┐                                                       ▼
    MpcController ──u──► Multiplexer ──[u; w]──► plant (LinearSystem) ──x──► Adder ──x̂──► MPC
       ▲  ▲   └──plan──► NavigationVisualizer  BoxNoiseSource ──n──┘          │
       │  │                  ▲   ▲                                            ▼
       │  └──E(t_k)──────────┼───┴──R(T)──────────────────── ReachableSetEstimator
       └──corridor── CorridorPlanner ──route, corridor──┘   (mode corridor; reads x̂, polytopes)

The controller, the estimator and the corridor planner see ``x̂ = x + n`` with ``n`` a
seeded error inside E0; the logged trajectory is the true state ``x``. With
``dynamics.errors: adversarial`` the two sources read the true state ``x`` and apply the
worst corners of W and E0 against the nearest obstacle instead
(:mod:`nerfreach.systems.adversarial_errors`); ``dynamics.error_scale`` scales the simulated
boxes, never the planner's.

With ``agents:`` each agent is a double-integrator plant with its own
:class:`~nerfreach.systems.agents.AgentController` (which reads the robot's true state);
an :class:`~nerfreach.systems.agents.AgentEstimator` measures them all for the MPC (its
``agents`` input, through :class:`~nerfreach.agents.AgentRows`) and an
:class:`~nerfreach.systems.agent_visualizer.AgentVisualizer` draws them and their
reachable sets. Their states are logged at the control ticks (``agent_log``).

:func:`build_navigation_diagram` wires it from a resolved scenario; :func:`read_trajectory`
collects the executed trajectory and :class:`GoalMonitor` stops a run at rest in the goal.
Running a scenario, its metrics and its run folder are :mod:`nerfreach.runs`.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus, System
from pydrake.systems.primitives import Adder, LogVectorOutput, Multiplexer, VectorLogSink

from nerfreach.agents import AgentRows
from nerfreach.planning import MpcProblem
from nerfreach.reach import Box, LinearSystem
from nerfreach.scenarios import ResolvedScenario, Scenario
from nerfreach.systems import (
    AdversarialActuationError,
    AdversarialEstimationError,
    BoxNoiseSource,
    CorridorPlanner,
    GeometrySetSource,
    MpcController,
    NavigationVisualizer,
    NerfGeometrySource,
    ReachableSetEstimator,
    make_double_integrator_plant,
    read_point_cloud,
)
from nerfreach.systems.agent_visualizer import AgentVisualizer
from nerfreach.systems.agents import AgentController, AgentEstimator

TRAJECTORY_COLUMNS = (
    "t",
    "px",
    "py",
    "pz",
    "vx",
    "vy",
    "vz",
    "ux",
    "uy",
    "uz",
    "wx",
    "wy",
    "wz",
)
"""Columns of ``trajectory.csv``: time, position, velocity, commanded input u, and the
actuation error w (the plant applies ``u + w`` on ``[t_k, t_{k+1})``)."""

REST_SPEED = 0.05
"""Speed (m/s) under which the robot counts as at rest for the early stop."""

MEASUREMENT_SEED_OFFSET = 7919
"""Offset of the measurement error's seed from the actuation error's, so the two differ."""


@dataclass
class NavigationDiagram:
    """The built diagram and handles to its parts."""

    diagram: Diagram
    resolved: ResolvedScenario
    plant: object
    controller: MpcController
    estimator: ReachableSetEstimator
    actuation_error: BoxNoiseSource | AdversarialActuationError
    estimation_error: BoxNoiseSource | AdversarialEstimationError
    body_source: NerfGeometrySource
    goal_source: NerfGeometrySource
    obstacle_source: GeometrySetSource
    visualizer: NavigationVisualizer | None
    state_log: VectorLogSink
    meshcat: Meshcat | None = None
    corridor_planner: CorridorPlanner | None = None
    """The route and corridor planner (``mpc.mode: corridor`` only)."""
    agent_plants: tuple = ()
    """One double-integrator plant per agent (``agents:``)."""
    agent_log: VectorLogSink | None = None
    """The agents' states ``[x_0; ...]`` at the control ticks (None without agents)."""

    def set_initial_state(self, context: Context) -> None:
        """Puts the scenario's start states (robot and agents) into the root ``context``."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        plant_context.SetContinuousState(np.asarray(self.resolved.start_state, dtype=float))
        for plant, agent in zip(self.agent_plants, self.resolved.agents, strict=True):
            agent_context = plant.GetMyMutableContextFromRoot(context)
            agent_context.SetContinuousState(np.asarray(agent.start_state, dtype=float))


def build_navigation_diagram(
    resolved_scenario: ResolvedScenario,
    meshcat: Meshcat | None = None,
    seed: int | None = None,
    problem_factory=MpcProblem,
    recording: bool = True,
    actuation_error: bool = True,
    estimation_error: bool = True,
) -> NavigationDiagram:
    """Wires the navigation diagram of a resolved scenario.

    In corridor mode (``mpc.mode: corridor``) a :class:`~nerfreach.systems.CorridorPlanner`
    reads the measured state and the geometry and feeds its corridor to the controller (and
    its route and corridor to the visualizer).

    Args:
        resolved_scenario: the scenario as polytopes (:func:`nerfreach.scenarios.resolve_scenario`).
        meshcat: draw into this Meshcat (None: no visualizer).
        seed: seed of the actuation error (default the scenario's seed).
        problem_factory: builds the MPC problem (see :class:`~nerfreach.systems.MpcController`).
        recording: whether the visualizer draws per-tick objects for a recording.
        actuation_error: whether the simulated plant gets an error inside W ×
            ``dynamics.error_scale``, random or adversarial as ``dynamics.errors`` says (when
            false the error is zero; the planner still plans for W).
        estimation_error: whether the controller and estimator see the state with a
            measurement error inside E0 × ``dynamics.error_scale``, likewise (the logged
            trajectory and the clearance check use the true state).

    Returns:
        The :class:`NavigationDiagram`.
    """
    resolved = resolved_scenario
    settings = resolved.mpc_settings()
    dynamics = resolved.dynamics
    control_period = float(resolved.mpc.control_period_s)
    horizon = int(resolved.mpc.horizon)
    seed = resolved.seed if seed is None else int(seed)

    builder = DiagramBuilder()
    plant = builder.AddSystem(make_double_integrator_plant(3, with_actuation_error=True))
    error_source = builder.AddNamedSystem(
        "actuation_error",
        actuation_error_source(resolved, control_period, seed, enabled=actuation_error),
    )
    estimation_half_widths = [dynamics.estimation_error_position] * 3 + [
        dynamics.estimation_error_velocity
    ] * 3
    simulated_half_widths = np.asarray(estimation_half_widths) * float(dynamics.error_scale)
    if not estimation_error:
        simulated_half_widths = np.zeros(6)
    measurement_error: BoxNoiseSource | AdversarialEstimationError
    if dynamics.errors == "adversarial":
        measurement_error = AdversarialEstimationError(
            resolved.cspace_obstacles(), simulated_half_widths
        )
    else:
        measurement_error = BoxNoiseSource(
            simulated_half_widths,
            period=control_period,
            seed=seed + MEASUREMENT_SEED_OFFSET,
            port_name="estimation_error",
        )
    builder.AddNamedSystem("estimation_error", measurement_error)
    _connect_state(builder, plant, error_source)
    _connect_state(builder, plant, measurement_error)
    body_cloud, goal_cloud = _point_clouds(resolved.scenario)
    body_source = builder.AddSystem(
        NerfGeometrySource(resolved.body, "ego", point_cloud=body_cloud, name="body")
    )
    goal_source = builder.AddSystem(
        NerfGeometrySource(resolved.goal, "goal", point_cloud=goal_cloud, name="goal")
    )
    obstacle_source = builder.AddSystem(
        GeometrySetSource(resolved.obstacles, "obstacle", name="obstacles")
    )
    estimator = builder.AddNamedSystem(
        "reachable_set_estimator",
        ReachableSetEstimator(
            system=LinearSystem.double_integrator(3),
            input_set=Box.symmetric([dynamics.max_acceleration] * 3),
            estimation_error=Box.symmetric(estimation_half_widths),
            actuation_error=Box.symmetric([dynamics.actuation_error] * 3),
            time_step=control_period,
            num_steps=horizon,
            lookahead=resolved.reach_lookahead_s,
        ),
    )
    models = [agent.model for agent in resolved.agents]

    def agent_rows(body, goal):
        return AgentRows(
            models, body, goal.center(), horizon, control_period, settings.nominal_acceleration,
            settings.max_speed,
        )  # fmt: skip

    controller = builder.AddNamedSystem(
        "mpc_controller",
        MpcController(
            settings,
            resolved.arena,
            problem_factory=problem_factory,
            global_guide=bool(resolved.mpc.global_guide),
            agent_rows=agent_rows if models else None,
        ),
    )
    applied = builder.AddNamedSystem("applied_input", Multiplexer([3, 3]))
    measured = builder.AddNamedSystem("measured_state", Adder(2, 6))
    builder.Connect(plant.get_output_port(), measured.get_input_port(0))
    builder.Connect(measurement_error.get_noise_output_port(), measured.get_input_port(1))

    builder.Connect(controller.get_control_output_port(), applied.get_input_port(0))
    builder.Connect(error_source.get_noise_output_port(), applied.get_input_port(1))
    builder.Connect(applied.get_output_port(0), plant.get_input_port())
    builder.Connect(measured.get_output_port(), estimator.get_state_input_port())
    builder.Connect(measured.get_output_port(), controller.get_state_input_port())
    builder.Connect(body_source.get_polytope_output_port(), controller.get_body_input_port())
    builder.Connect(goal_source.get_polytope_output_port(), controller.get_goal_input_port())
    builder.Connect(
        obstacle_source.get_polytopes_output_port(), controller.get_obstacles_input_port()
    )
    builder.Connect(estimator.get_error_sets_output_port(), controller.get_error_sets_input_port())

    corridor_planner = None
    if settings.mode == "corridor":
        corridor_planner = builder.AddNamedSystem(
            "corridor_planner",
            CorridorPlanner(
                resolved.arena,
                resolved.route_settings,
                resolved.corridor_settings,
                check_period=control_period,
            ),
        )
        builder.Connect(measured.get_output_port(), corridor_planner.get_state_input_port())
        builder.Connect(
            body_source.get_polytope_output_port(), corridor_planner.get_body_input_port()
        )
        builder.Connect(
            goal_source.get_polytope_output_port(), corridor_planner.get_goal_input_port()
        )
        builder.Connect(
            obstacle_source.get_polytopes_output_port(),
            corridor_planner.get_obstacles_input_port(),
        )
        builder.Connect(
            corridor_planner.get_corridor_output_port(), controller.get_corridor_input_port()
        )

    agent_plants, agent_log, agent_estimator, agent_states = _add_agents(
        builder, resolved, plant, controller, seed, estimation_error
    )

    visualizer = None
    if meshcat is not None and agent_estimator is not None:
        agent_visualizer = builder.AddNamedSystem(
            "agent_visualizer",
            AgentVisualizer(meshcat, models, control_period, horizon, recording=recording),
        )
        builder.Connect(
            agent_estimator.get_measurements_output_port(),
            agent_visualizer.get_measurements_input_port(),
        )
        builder.Connect(agent_states, agent_visualizer.get_agent_states_input_port())
    if meshcat is not None:
        visualizer = builder.AddNamedSystem(
            "visualizer",
            NavigationVisualizer(
                meshcat,
                arena=resolved.arena,
                publish_period=control_period,
                recording=recording,
            ),
        )
        builder.Connect(plant.get_output_port(), visualizer.get_state_input_port())
        builder.Connect(body_source.get_polytope_output_port(), visualizer.get_body_input_port())
        builder.Connect(goal_source.get_polytope_output_port(), visualizer.get_goal_input_port())
        builder.Connect(
            obstacle_source.get_polytopes_output_port(), visualizer.get_obstacles_input_port()
        )
        builder.Connect(controller.get_plan_output_port(), visualizer.get_plan_input_port())
        builder.Connect(
            estimator.get_reachable_set_output_port(), visualizer.get_reachable_set_input_port()
        )
        builder.Connect(
            body_source.get_point_cloud_output_port(),
            visualizer.get_body_point_cloud_input_port(),
        )
        builder.Connect(
            goal_source.get_point_cloud_output_port(),
            visualizer.get_goal_point_cloud_input_port(),
        )
        if corridor_planner is not None:
            builder.Connect(
                corridor_planner.get_route_output_port(), visualizer.get_route_input_port()
            )
            builder.Connect(
                corridor_planner.get_corridor_output_port(), visualizer.get_corridor_input_port()
            )

    state_log = LogVectorOutput(plant.get_output_port(), builder, control_period)
    state_log.set_name("state_log")

    diagram = builder.Build()
    diagram.set_name(f"navigation_{resolved.name}")
    return NavigationDiagram(
        diagram=diagram,
        resolved=resolved,
        plant=plant,
        controller=controller,
        estimator=estimator,
        actuation_error=error_source,
        estimation_error=measurement_error,
        body_source=body_source,
        goal_source=goal_source,
        obstacle_source=obstacle_source,
        visualizer=visualizer,
        state_log=state_log,
        meshcat=meshcat,
        corridor_planner=corridor_planner,
        agent_plants=agent_plants,
        agent_log=agent_log,
    )


def actuation_error_source(
    resolved: ResolvedScenario, period: float, seed: int, enabled: bool = True
) -> BoxNoiseSource | AdversarialActuationError:
    """The simulated actuation error of ``resolved``: W × ``dynamics.error_scale``, random
    (seeded, uniform) or adversarial as ``dynamics.errors`` says; zero when not ``enabled``.
    An adversarial source's ``state`` input must be connected to the plant's state
    (:func:`_connect_state`)."""
    dynamics = resolved.dynamics
    half_width = float(dynamics.actuation_error) * float(dynamics.error_scale)
    half_widths = [half_width if enabled else 0.0] * 3
    if dynamics.errors == "adversarial":
        return AdversarialActuationError(resolved.cspace_obstacles(), half_widths, period)
    return BoxNoiseSource(half_widths, period=period, seed=seed, port_name="actuation_error")


def _connect_state(builder: DiagramBuilder, plant, source: System) -> None:
    """Feeds the plant's true state to an adversarial error source (no-op for a random one)."""
    if isinstance(source, (AdversarialActuationError, AdversarialEstimationError)):
        builder.Connect(plant.get_output_port(), source.get_state_input_port())


def _add_agents(builder, resolved, plant, controller, seed: int, with_error: bool):
    """Adds each agent's plant and controller, their estimator and log; wires the
    estimator into the MPC. Returns ``(plants, log, estimator, states port)`` (the output
    port of all agents' states ``[x_0; ...]``); empty and Nones without agents."""
    agents = resolved.agents
    if not agents:
        return (), None, None, None
    period = float(resolved.mpc.control_period_s)
    mux = builder.AddNamedSystem("agent_states", Multiplexer([6] * len(agents)))
    plants = []
    for index, agent in enumerate(agents):
        agent_plant = builder.AddNamedSystem(
            f"agent_plant_{index}", make_double_integrator_plant(3)
        )
        agent_controller = builder.AddNamedSystem(
            f"agent_controller_{index}",
            AgentController(agent.model, agent.policy, agent.start_state, period),
        )
        builder.Connect(
            agent_plant.get_output_port(), agent_controller.get_agent_state_input_port()
        )
        builder.Connect(plant.get_output_port(), agent_controller.get_robot_state_input_port())
        builder.Connect(
            agent_controller.get_acceleration_output_port(), agent_plant.get_input_port()
        )
        builder.Connect(agent_plant.get_output_port(), mux.get_input_port(index))
        plants.append(agent_plant)
    estimator = builder.AddNamedSystem(
        "agent_estimator",
        AgentEstimator(
            [agent.model for agent in agents],
            period,
            seed=seed + 2 * MEASUREMENT_SEED_OFFSET,
            with_error=with_error,
        ),
    )
    builder.Connect(mux.get_output_port(0), estimator.get_agent_states_input_port())
    builder.Connect(estimator.get_measurements_output_port(), controller.get_agents_input_port())
    log = LogVectorOutput(mux.get_output_port(0), builder, period)
    log.set_name("agent_log")
    return tuple(plants), log, estimator, mux.get_output_port(0)


@dataclass(frozen=True)
class Trajectory:
    """The executed trajectory at the control ticks (plus the final state)."""

    times: np.ndarray
    """(K,) sample times (s)."""

    states: np.ndarray
    """(K, 6) states [p; v]."""

    controls: np.ndarray
    """(K, 3) commanded inputs u held on [t_k, t_{k+1})."""

    actuation_errors: np.ndarray
    """(K, 3) actuation errors w held on [t_k, t_{k+1})."""

    @property
    def positions(self) -> np.ndarray:
        """(K, 3) positions."""
        return self.states[:, :3]

    @property
    def velocities(self) -> np.ndarray:
        """(K, 3) velocities."""
        return self.states[:, 3:]

    @property
    def applied_inputs(self) -> np.ndarray:
        """(K, 3) accelerations the plant applied, u + w."""
        return self.controls + self.actuation_errors

    def to_csv(self) -> str:
        """The trajectory as CSV text with :data:`TRAJECTORY_COLUMNS`."""
        table = np.column_stack([self.times, self.states, self.controls, self.actuation_errors])
        stream = io.StringIO()
        stream.write(",".join(TRAJECTORY_COLUMNS) + "\n")
        np.savetxt(stream, table, delimiter=",", fmt="%.9g")
        return stream.getvalue()


def logged_states(
    state_log: VectorLogSink, plant: System, context: Context
) -> tuple[np.ndarray, np.ndarray]:
    """``(times, states)`` of the plant's state log in the root ``context``, plus the final
    state when the run ended between two samples."""
    log = state_log.FindLog(context)
    times = np.asarray(log.sample_times(), dtype=float)
    states = np.asarray(log.data(), dtype=float).T.reshape(-1, 6)
    final_time = context.get_time()
    if len(times) == 0 or final_time > times[-1] + 1e-9:
        plant_context = plant.GetMyContextFromRoot(context)
        times = np.append(times, final_time)
        states = np.vstack([states, plant_context.get_continuous_state_vector().CopyToVector()])
    return times, states


def read_trajectory(navigation: NavigationDiagram, context: Context) -> Trajectory:
    """Collects the executed trajectory from the root ``context``.

    States come from the state log at the control ticks (plus the final state when the run
    ended between ticks). The inputs held on ``[t_k, t_{k+1})`` come from the controller's
    statistics (the tick at ``t_k``) and the actuation-error source's draw for tick ``k``: a
    log published at ``t_k`` would show the values from before that tick's update, since
    Drake handles publish events at the end of a step and updates at the start of the next.
    """
    times, states = logged_states(navigation.state_log, navigation.plant, context)
    controller = navigation.controller
    controller_context = controller.GetMyContextFromRoot(context)
    statistics = controller.get_statistics(controller_context)
    held_control = np.asarray(controller.get_control_output_port().Eval(controller_context))
    tick_times = np.asarray(statistics.times, dtype=float)
    tick_controls = np.asarray(statistics.controls, dtype=float).reshape(-1, 3)
    period = controller.control_period
    controls = np.empty((len(times), 3))
    errors = np.empty((len(times), 3))
    for row, time in enumerate(times):
        match = np.flatnonzero(np.abs(tick_times - time) <= 1e-9)
        controls[row] = tick_controls[match[0]] if match.size else held_control
        errors[row] = navigation.actuation_error.held_error(int(round(time / period)), states[row])
    return Trajectory(times=times, states=states, controls=controls, actuation_errors=errors)


class GoalMonitor:
    """Simulator monitor: stops once the robot is within the goal tolerance and at rest."""

    def __init__(self, navigation: NavigationDiagram, rest_speed: float = REST_SPEED) -> None:
        self._navigation = navigation
        self._rest_speed = float(rest_speed)
        self.stop_time: float | None = None

    def __call__(self, context: Context) -> EventStatus:
        plant_context = self._navigation.plant.GetMyContextFromRoot(context)
        state = plant_context.get_continuous_state_vector().CopyToVector()
        resolved = self._navigation.resolved
        if resolved.goal_reached(state[:3]) and np.linalg.norm(state[3:]) <= self._rest_speed:
            self.stop_time = context.get_time()
            return EventStatus.ReachedTermination(
                self._navigation.diagram, "goal reached and at rest"
            )
        return EventStatus.Succeeded()


def make_meshcat(live: bool = False) -> Meshcat:
    """Returns a Meshcat served on loopback.

    A live viewer takes the first free port from 7000 (Drake's default, easy to open); a
    recording-only one takes an ephemeral port from the operating system (``port = 0``), so
    parallel runs and tests never clash.
    """
    params = MeshcatParams()
    params.host = "localhost"
    if not live:
        params.port = 0
    return Meshcat(params)


def _point_clouds(scenario: Scenario) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The point clouds beside the body's and the goal's ``hull.json`` (placed like them)."""
    clouds = []
    for spec in (scenario.body, scenario.goal):
        cloud = None
        if spec.kind == "hull" and spec.path:
            ply = Path(spec.path).with_name("point_cloud.ply")
            if ply.is_file():
                cloud = read_point_cloud(ply) * float(spec.scale) + np.asarray(spec.position)
        clouds.append(cloud)
    return clouds[0], clouds[1]
