"""The navigation diagram: NeRF geometry, reachable sets, MPC and the double integrator.

::

    NerfGeometrySource(body, goal, obstacle_i) ──polytopes──────────────────────┐
    ActuationErrorSource ──w──┐                                                 ▼
    MpcController ──u──► Multiplexer ──[u; w]──► plant (LinearSystem) ──x──► Adder ──x̂──► MPC
          ▲   └──plan──► NavigationVisualizer     estimation error ──n──┘        │
          │                  ▲                                                   ▼
          └──────E(t_k)──────┴──R(T)─────────────────────── ReachableSetEstimator

The controller and the estimator see ``x̂ = x + n`` with ``n`` a seeded error inside E0; the
logged trajectory is the true state ``x``.

:func:`build_navigation_diagram` wires it from a resolved scenario; :func:`simulate` runs a
scenario file and writes a run folder (see its docstring). The safety figures of a run
(``min_clearance_m``, ``collisions``) come from the independent
:func:`nerfreach.planning.verification.check_clearance` of the executed continuous-time
trajectory, never from the planner.
"""

from __future__ import annotations

import dataclasses
import io
import os
import time as wall_clock
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import Adder, LogVectorOutput, Multiplexer, VectorLogSink

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.planning import MpcProblem
from nerfreach.reach import Box, LinearSystem
from nerfreach.scenarios import ResolvedScenario, Scenario, load_scenario, resolve_scenario
from nerfreach.systems import (
    ActuationErrorSource,
    MpcController,
    NavigationVisualizer,
    NerfGeometrySource,
    ReachableSetEstimator,
    make_double_integrator_plant,
    read_point_cloud,
)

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
MEASUREMENT_SEED_OFFSET = 7919
"""Offset of the measurement error's seed from the actuation error's, so the two differ."""
"""Speed (m/s) under which the robot counts as at rest for the early stop."""

FIGURE_REACH_PERIOD_S = 2.0
"""Seconds between the reachable sets R(T) drawn in trajectory.png."""


@dataclass
class NavigationDiagram:
    """The built diagram and handles to its parts."""

    diagram: Diagram
    resolved: ResolvedScenario
    plant: object
    controller: MpcController
    estimator: ReachableSetEstimator
    actuation_error: ActuationErrorSource
    body_source: NerfGeometrySource
    goal_source: NerfGeometrySource
    obstacle_sources: list[NerfGeometrySource]
    visualizer: NavigationVisualizer | None
    state_log: VectorLogSink
    meshcat: Meshcat | None = None

    def set_initial_state(self, context: Context) -> None:
        """Puts the scenario's start state into the plant's part of the root ``context``."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        plant_context.SetContinuousState(np.asarray(self.resolved.start_state, dtype=float))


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

    Args:
        resolved_scenario: the scenario as polytopes (:func:`nerfreach.scenarios.resolve_scenario`).
        meshcat: draw into this Meshcat (None: no visualizer).
        seed: seed of the actuation error (default the scenario's seed).
        problem_factory: builds the MPC problem (see :class:`~nerfreach.systems.MpcController`).
        recording: whether the visualizer draws per-tick objects for a recording.
        actuation_error: whether the simulated plant gets a random error inside W (when
            false the error is zero; the planner still plans for W).
        estimation_error: whether the controller and estimator see the state with a random
            measurement error inside E0 (the logged trajectory and the clearance check use
            the true state).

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
    error_half_width = dynamics.actuation_error if actuation_error else 0.0
    error_source = builder.AddNamedSystem(
        "actuation_error",
        ActuationErrorSource([error_half_width] * 3, period=control_period, seed=seed),
    )
    body_cloud, goal_cloud = _point_clouds(resolved.scenario)
    body_source = builder.AddSystem(
        NerfGeometrySource(resolved.body, "ego", point_cloud=body_cloud, name="body")
    )
    goal_source = builder.AddSystem(
        NerfGeometrySource(resolved.goal, "goal", point_cloud=goal_cloud, name="goal")
    )
    obstacle_sources = [
        builder.AddSystem(NerfGeometrySource(obstacle, "obstacle", name=f"obstacle_{index}"))
        for index, obstacle in enumerate(resolved.obstacles)
    ]
    estimator = builder.AddNamedSystem(
        "reachable_set_estimator",
        ReachableSetEstimator(
            system=LinearSystem.double_integrator(3),
            input_set=Box.symmetric([dynamics.max_acceleration] * 3),
            estimation_error=Box.symmetric(
                [dynamics.estimation_error_position] * 3 + [dynamics.estimation_error_velocity] * 3
            ),
            actuation_error=Box.symmetric([dynamics.actuation_error] * 3),
            time_step=control_period,
            num_steps=horizon,
            lookahead=resolved.reach_lookahead_s,
        ),
    )
    controller = builder.AddNamedSystem(
        "mpc_controller",
        MpcController(
            settings,
            resolved.arena,
            num_obstacles=len(obstacle_sources),
            problem_factory=problem_factory,
            global_guide=bool(resolved.mpc.global_guide),
        ),
    )
    applied = builder.AddNamedSystem("applied_input", Multiplexer([3, 3]))
    estimation_half_widths = [dynamics.estimation_error_position] * 3 + [
        dynamics.estimation_error_velocity
    ] * 3
    measurement_error = builder.AddNamedSystem(
        "estimation_error",
        ActuationErrorSource(
            estimation_half_widths if estimation_error else [0.0] * 6,
            period=control_period,
            seed=seed + MEASUREMENT_SEED_OFFSET,
            port_name="estimation_error",
        ),
    )
    measured = builder.AddNamedSystem("measured_state", Adder(2, 6))
    builder.Connect(plant.get_output_port(), measured.get_input_port(0))
    builder.Connect(measurement_error.get_output_port(), measured.get_input_port(1))

    builder.Connect(controller.get_control_output_port(), applied.get_input_port(0))
    builder.Connect(error_source.get_actuation_error_output_port(), applied.get_input_port(1))
    builder.Connect(applied.get_output_port(0), plant.get_input_port())
    builder.Connect(measured.get_output_port(), estimator.get_state_input_port())
    builder.Connect(measured.get_output_port(), controller.get_state_input_port())
    builder.Connect(body_source.get_polytope_output_port(), controller.get_body_input_port())
    builder.Connect(goal_source.get_polytope_output_port(), controller.get_goal_input_port())
    for index, source in enumerate(obstacle_sources):
        builder.Connect(
            source.get_polytope_output_port(), controller.get_obstacle_input_port(index)
        )
    builder.Connect(estimator.get_error_sets_output_port(), controller.get_error_sets_input_port())

    visualizer = None
    if meshcat is not None:
        visualizer = builder.AddNamedSystem(
            "visualizer",
            NavigationVisualizer(
                meshcat,
                num_obstacles=len(obstacle_sources),
                arena=resolved.arena,
                publish_period=control_period,
                recording=recording,
            ),
        )
        builder.Connect(plant.get_output_port(), visualizer.get_state_input_port())
        builder.Connect(body_source.get_polytope_output_port(), visualizer.get_body_input_port())
        builder.Connect(goal_source.get_polytope_output_port(), visualizer.get_goal_input_port())
        for index, source in enumerate(obstacle_sources):
            builder.Connect(
                source.get_polytope_output_port(), visualizer.get_obstacle_input_port(index)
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
        body_source=body_source,
        goal_source=goal_source,
        obstacle_sources=obstacle_sources,
        visualizer=visualizer,
        state_log=state_log,
        meshcat=meshcat,
    )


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


def read_trajectory(navigation: NavigationDiagram, context: Context) -> Trajectory:
    """Collects the executed trajectory from the root ``context``.

    States come from the state log at the control ticks (plus the final state when the run
    ended between ticks). The inputs held on ``[t_k, t_{k+1})`` come from the controller's
    statistics (the tick at ``t_k``) and the actuation-error source's draw for tick ``k``: a
    log published at ``t_k`` would show the values from before that tick's update, since
    Drake handles publish events at the end of a step and updates at the start of the next.
    """
    log = navigation.state_log.FindLog(context)
    times = np.asarray(log.sample_times(), dtype=float)
    states = np.asarray(log.data(), dtype=float).T.reshape(-1, 6)
    final_time = context.get_time()
    if len(times) == 0 or final_time > times[-1] + 1e-9:
        plant_context = navigation.plant.GetMyContextFromRoot(context)
        times = np.append(times, final_time)
        states = np.vstack([states, plant_context.get_continuous_state_vector().CopyToVector()])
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
        errors[row] = navigation.actuation_error.draw(int(round(time / period)))
    return Trajectory(times=times, states=states, controls=controls, actuation_errors=errors)


def simulate(
    scenario_path: str | os.PathLike | Scenario | ResolvedScenario,
    out_dir: str | os.PathLike,
    meshcat: bool = False,
    seed: int | None = None,
    duration_s: float | None = None,
    problem_factory=MpcProblem,
    figures: bool = True,
) -> dict:
    """Simulates a scenario and writes a run folder.

    Writes into ``out_dir`` (each file atomically): ``recording.html`` (Meshcat
    ``StaticHtml()`` of the whole run; opens offline), ``trajectory.csv``
    (:data:`TRAJECTORY_COLUMNS`), ``scene.json`` (arena, body, goal and obstacles as
    ``A``, ``b``, ``vertices``), ``metrics.json``, ``trajectory.png`` and ``timeseries.png``
    (:mod:`nerfreach.plots`), and ``diagram.dot`` (the diagram's Graphviz text).

    The run stops at ``duration_s``, or earlier once the robot is within the goal tolerance
    and at rest (speed below :data:`REST_SPEED`).

    Args:
        scenario_path: a scenario YAML file (or a loaded / resolved scenario).
        out_dir: the run folder (created).
        meshcat: serve a live Meshcat viewer (its URL is printed) and run in real time.
        seed: override the scenario's seed (random obstacles and actuation error).
        duration_s: override the scenario's duration (seconds).
        problem_factory: builds the MPC problem (tests inject solver failures with it).
        figures: whether to draw ``trajectory.png`` and ``timeseries.png``.

    Returns:
        The metrics (also in ``metrics.json``): ``goal_reached``, ``time_to_goal_s``
        (None when not reached), ``min_clearance_m``, ``collisions``, ``mpc_solve_ms``
        ``{median, p95, max}``, ``fallbacks``, ``sim_wall_s``, and more; with
        ``mpc.global_guide`` also ``guide_status``, ``guide_regions``,
        ``guide_path_length_m`` (None when no path was found) and ``guide_build_s``.
    """
    resolved = _resolve(scenario_path, seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    duration = float(resolved.duration_s if duration_s is None else duration_s)
    if not duration > 0:
        raise NerfreachError(f"duration_s: expected a positive number of seconds, got {duration}")

    viewer = make_meshcat(live=meshcat)
    if meshcat:
        print(f"Meshcat: {viewer.web_url()}", flush=True)
    navigation = build_navigation_diagram(resolved, meshcat=viewer, problem_factory=problem_factory)
    simulator = Simulator(navigation.diagram)
    context = simulator.get_mutable_context()
    navigation.set_initial_state(context)
    if meshcat:
        simulator.set_target_realtime_rate(1.0)
    monitor = GoalMonitor(navigation)
    simulator.set_monitor(monitor)

    control_period = float(resolved.mpc.control_period_s)
    viewer.StartRecording(frames_per_second=1.0 / control_period)
    start = wall_clock.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    sim_wall_s = wall_clock.perf_counter() - start
    viewer.StopRecording()
    viewer.PublishRecording()

    trajectory = read_trajectory(navigation, context)
    statistics = navigation.controller.get_statistics(
        navigation.controller.GetMyContextFromRoot(context)
    )
    metrics, report = _metrics(
        resolved, trajectory, statistics, sim_wall_s, context.get_time(), dense=figures
    )
    guide = navigation.controller.guide
    if guide is not None:
        metrics["guide_status"] = guide.status
        metrics["guide_regions"] = guide.num_regions
        metrics["guide_path_length_m"] = guide.path_length if guide.success else None
        metrics["guide_build_s"] = float(guide.build_s)

    atomic_write_text(out_dir / "recording.html", viewer.StaticHtml())
    atomic_write_text(out_dir / "trajectory.csv", trajectory.to_csv())
    scene = resolved.scene_dict()
    scene["goal_tolerance_m"] = float(resolved.goal_tolerance_m)
    atomic_write_json(out_dir / "scene.json", scene)
    atomic_write_text(out_dir / "diagram.dot", navigation.diagram.GetGraphvizString())
    if figures:
        _draw_figures(out_dir, resolved, trajectory, navigation, report)
    atomic_write_json(out_dir / "metrics.json", metrics)
    if meshcat:
        metrics["meshcat_url"] = viewer.web_url()
    return metrics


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


def _resolve(
    scenario: str | os.PathLike | Scenario | ResolvedScenario, seed: int | None
) -> ResolvedScenario:
    if isinstance(scenario, ResolvedScenario):
        if seed is not None and seed != scenario.seed:
            return resolve_scenario(dataclasses.replace(scenario.scenario, seed=int(seed)))
        return scenario
    if isinstance(scenario, Scenario):
        if seed is not None:
            scenario = dataclasses.replace(scenario, seed=int(seed))
        return resolve_scenario(scenario)
    return resolve_scenario(load_scenario(scenario, seed=seed))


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


def _metrics(
    resolved, trajectory: Trajectory, statistics, sim_wall_s: float, end_time: float, dense: bool
):
    from nerfreach.planning.verification import check_clearance

    report = check_clearance(
        trajectory.times,
        trajectory.positions,
        trajectory.velocities,
        trajectory.applied_inputs,
        resolved.body,
        resolved.obstacles,
        arena=resolved.arena,
        dense_clearances=dense,
    )
    reached = [resolved.goal_reached(position) for position in trajectory.positions]
    time_to_goal = float(trajectory.times[reached.index(True)]) if any(reached) else None
    min_clearance = report.min_clearance_m
    metrics = {
        "scenario": resolved.name,
        "seed": int(resolved.seed),
        "goal_reached": bool(reached[-1]),
        "time_to_goal_s": time_to_goal,
        "min_clearance_m": float(min_clearance) if np.isfinite(min_clearance) else None,
        "collisions": int(report.collisions),
        "mpc_solve_ms": statistics.solve_ms_summary(),
        "fallbacks": statistics.num_fallbacks,
        "mpc_ticks": statistics.num_ticks,
        "sim_time_s": float(end_time),
        "sim_wall_s": float(sim_wall_s),
        "realtime_factor": float(end_time / sim_wall_s) if sim_wall_s > 0 else None,
        "final_goal_distance_m": float(resolved.goal_distance(trajectory.positions[-1])),
        "final_speed_mps": float(np.linalg.norm(trajectory.velocities[-1])),
        "arena_violations": int(report.arena_violations),
        "max_integration_gap_m": float(report.max_integration_gap_m),
    }
    return metrics, report


def _draw_figures(out_dir: Path, resolved, trajectory: Trajectory, navigation, report) -> None:
    """Draws trajectory.png (with R(T) every :data:`FIGURE_REACH_PERIOD_S`) and timeseries.png."""
    from nerfreach.plots import plot_timeseries, plot_trajectory_3d

    estimator = navigation.estimator
    estimator_context = estimator.CreateDefaultContext()
    reachable_sets = []
    next_time = 0.0
    for time, state in zip(trajectory.times, trajectory.states, strict=True):
        if time + 1e-9 >= next_time:
            estimator.get_state_input_port().FixValue(estimator_context, state)
            reachable_set = estimator.get_reachable_set_output_port().Eval(estimator_context)
            reachable_sets.append((float(time), reachable_set))
            next_time += FIGURE_REACH_PERIOD_S
    title = f"{resolved.name}, seed {resolved.seed}"
    plot_trajectory_3d(
        out_dir / "trajectory.png",
        resolved.arena,
        resolved.obstacles,
        resolved.goal,
        resolved.body,
        trajectory.positions,
        reachable_sets=reachable_sets,
        title=f"{title}: path and R(T = {estimator.lookahead:g} s)",
    )
    plot_timeseries(
        out_dir / "timeseries.png",
        trajectory.times,
        trajectory.velocities,
        trajectory.applied_inputs[:-1],
        report.dense_clearance_m,
        clearance_times=report.dense_times,
        title=title,
        input_limit=float(resolved.dynamics.max_acceleration),
    )
