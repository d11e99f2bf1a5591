"""Runs of the navigation diagram: simulate a scenario, measure it, write its run folder.

:func:`run_navigation` builds the diagram of :mod:`nerfreach.diagrams.navigation`, simulates
it and measures the run (:class:`RunMetrics`) without writing anything; :func:`simulate`
does the same and writes the run folder (recording, trajectory, scene, metrics, figures,
diagram). :func:`run_open_loop` runs the open-loop GCS baseline
(:mod:`nerfreach.diagrams.open_loop`) and measures it the same way. Campaigns
(:mod:`nerfreach.campaigns`) call these per run.

The safety figures of a run (``min_clearance_m``, ``collisions``) come from the independent
:func:`nerfreach.planning.safety.verification.check_clearance` of the executed continuous-time
trajectory, never from the planner.
"""

from __future__ import annotations

import dataclasses
import os
import time as wall_clock
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context

from nerfreach.agents.check import check_agent_clearance
from nerfreach.diagrams.navigation import (
    GoalMonitor,
    NavigationDiagram,
    Trajectory,
    build_navigation_diagram,
    make_meshcat,
    read_trajectory,
)
from nerfreach.diagrams.open_loop import OpenLoopDiagram
from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.planning import MpcProblem
from nerfreach.planning.safety.verification import ClearanceReport, check_clearance
from nerfreach.scenarios import ResolvedScenario, Scenario, load_scenario, resolve_scenario

FIGURE_REACH_PERIOD_S = 2.0
"""Seconds between the reachable sets R(T) drawn in trajectory.png."""

RUN_FILES = (
    "recording.html",
    "trajectory.csv",
    "scene.json",
    "metrics.json",
    "trajectory.png",
    "timeseries.png",
    "diagram.dot",
)
"""The files :func:`simulate` writes into a run folder (the figures only with ``figures``)."""


@dataclass(frozen=True)
class SolveTimes:
    """Summary of the MPC's per-tick solve times (ms); zeros when there was no tick."""

    median: float
    p95: float
    max: float

    def to_dict(self) -> dict[str, float]:
        """``{"median", "p95", "max"}``."""
        return {"median": self.median, "p95": self.p95, "max": self.max}


@dataclass(frozen=True)
class GuideMetrics:
    """The optional global guide's figures (``mpc.global_guide``)."""

    status: str
    regions: int
    path_length_m: float | None
    """None when no path was found."""
    build_s: float


@dataclass(frozen=True)
class CorridorMetrics:
    """The route and corridor planner's figures (``mpc.mode: corridor``)."""

    route_status: str
    """The current route's status ("found", "no route", ...)."""
    route_detail: str
    """Why the route search ended as it did (grid spacing, what was not connected)."""
    corridor_status: str
    """The corridor's status: "ok", "corridor incomplete" (the regions stop short of the
    route's end, e.g. under the region budget) or the route's status."""
    route_ms: float
    """Wall time of the first route search (ms)."""
    corridor_regions: int
    """Regions of the corridor in use at the end of the run."""
    corridor_ms: float
    """Wall time of the first corridor along the route (ms)."""
    replans: int
    """Re-plans after the first plan."""


@dataclass(frozen=True)
class AgentMetrics:
    """The moving obstacles' figures (``agents:``; keys ``agent_*`` of ``metrics.json``)."""

    agent_count: int
    agent_collisions: int
    """Collisions with any agent, from the certified check of the two continuous motions."""
    agent_min_clearance_m: float | None
    agent_min_clearance_lower_m: float | None
    agent_uncertified_gaps: int
    agent_guarantee: str
    """What the planner guarantees about the agents (DESIGN §6c), stated per run."""
    agent_bound_violations: int
    """Samples at which an agent left its declared speed bound or confinement region (the
    guarantee assumes none)."""


AGENT_GUARANTEE_CONFINED = (
    "no collision with an agent whose motion stays within its declared bounds, at any time "
    "(every plan rests outside each agent's confinement region inflated)"
)
AGENT_GUARANTEE_PASSIVE = (
    "passive safety only for unconfined agents ({names}): no collision while the robot moves, "
    "with an agent whose motion stays within its declared bounds; a robot at rest may be hit"
)


def agent_guarantee(models) -> str:
    """The guarantee sentence for ``metrics.json`` (DESIGN §6c)."""
    loose = [model.name for model in models if model.confinement is None]
    if not loose:
        return AGENT_GUARANTEE_CONFINED
    return AGENT_GUARANTEE_PASSIVE.format(names=", ".join(loose))


@dataclass(frozen=True)
class RunMetrics:
    """The measured figures of one run; :meth:`to_dict` is ``metrics.json``."""

    scenario: str
    seed: int
    goal_reached: bool
    """Whether the final state is in the goal (within the tolerance)."""
    time_to_goal_s: float | None
    """First sample time in the goal; None when never reached."""
    min_clearance_m: float | None
    """Minimum distance of the executed body to the obstacles; None with no obstacle."""
    collisions: int
    mpc_solve_ms: SolveTimes
    fallbacks: int
    mpc_ticks: int
    sim_time_s: float
    sim_wall_s: float
    realtime_factor: float | None
    final_goal_distance_m: float
    final_speed_mps: float
    arena_violations: int
    max_integration_gap_m: float
    guide: GuideMetrics | None = None
    """Present with ``mpc.global_guide`` (keys ``guide_*`` of ``metrics.json``)."""
    mode: str = "facets"
    """The MPC's mode (``mpc.mode``): "facets" or "corridor"."""
    guarantee_from_tick: int | None = None
    """The first tick whose plan passed the exact check: from then on every applied input
    comes from a verified plan or the bounded hold after one (None: never)."""
    safe_fallback_ticks: int = 0
    """Fallback ticks from ``guarantee_from_tick`` on (backed by a verified plan)."""
    max_penetration_m: float = 0.0
    """Deepest penetration of the body's position into a C-space obstacle over the dense
    samples (m; 0 without a collision)."""
    corridor: CorridorMetrics | None = None
    """Present in corridor mode (keys ``route_status``, ``route_ms``, ``corridor_regions``,
    ``corridor_ms``, ``replans`` of ``metrics.json``)."""
    agents: AgentMetrics | None = None
    """Present with ``agents:`` (keys ``agent_*`` of ``metrics.json``)."""

    def to_dict(self) -> dict[str, Any]:
        """The metrics as written to ``metrics.json`` (``guide_*`` keys only with a guide)."""
        result: dict[str, Any] = {}
        for field in dataclasses.fields(self):
            if field.name in ("guide", "corridor", "agents"):
                continue
            value = getattr(self, field.name)
            result[field.name] = value.to_dict() if isinstance(value, SolveTimes) else value
        if self.guide is not None:
            result["guide_status"] = self.guide.status
            result["guide_regions"] = self.guide.regions
            result["guide_path_length_m"] = self.guide.path_length_m
            result["guide_build_s"] = self.guide.build_s
        if self.corridor is not None:
            result.update(dataclasses.asdict(self.corridor))
        if self.agents is not None:
            result.update(dataclasses.asdict(self.agents))
        return result

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunMetrics:
        """Reads :meth:`to_dict`'s output back (e.g. a stored ``metrics.json``)."""
        names = {field.name for field in dataclasses.fields(cls)} - {"guide", "corridor", "agents"}
        values = {name: data[name] for name in names if name in data}
        values["mpc_solve_ms"] = SolveTimes(**data["mpc_solve_ms"])
        if "guide_status" in data:
            values["guide"] = GuideMetrics(
                status=data["guide_status"],
                regions=data["guide_regions"],
                path_length_m=data["guide_path_length_m"],
                build_s=data["guide_build_s"],
            )
        if "route_status" in data:
            values["corridor"] = CorridorMetrics(
                **{field.name: data[field.name] for field in dataclasses.fields(CorridorMetrics)}
            )
        if "agent_count" in data:
            values["agents"] = AgentMetrics(
                **{field.name: data[field.name] for field in dataclasses.fields(AgentMetrics)}
            )
        return cls(**values)


@dataclass
class RunResult:
    """One simulated run: its metrics and what is needed to write or draw it."""

    metrics: RunMetrics
    trajectory: Trajectory
    navigation: NavigationDiagram | OpenLoopDiagram
    """The diagram and handles to its systems."""
    context: Context
    """The root context at the end of the run."""
    clearance: ClearanceReport
    solve_ms: np.ndarray
    """(ticks,) the MPC's solve time of every tick (ms)."""
    meshcat: Meshcat | None = None
    """The viewer the run drew into (with a recording when ``record``)."""


def run_navigation(
    resolved: ResolvedScenario,
    *,
    seed: int | None = None,
    meshcat: Meshcat | None = None,
    record: bool = False,
    duration_s: float | None = None,
    problem_factory=MpcProblem,
    dense_clearances: bool = False,
    realtime: bool = False,
) -> RunResult:
    """Simulates the navigation diagram of a resolved scenario; writes no file.

    The run stops at ``duration_s``, or earlier once the robot is within the goal tolerance
    and at rest (:class:`~nerfreach.diagrams.navigation.GoalMonitor`).

    Args:
        resolved: the scenario as polytopes (re-resolved when ``seed`` differs from its own).
        seed: override the scenario's seed (random obstacles and actuation error).
        meshcat: draw into this viewer (None: no visualizer unless ``record``).
        record: record the run into the viewer (one is made when ``meshcat`` is None).
        duration_s: override the scenario's duration (seconds).
        problem_factory: builds the MPC problem (tests inject solver failures with it).
        dense_clearances: whether the clearance check keeps its dense samples (figures).
        realtime: run at real-time rate (a live viewer).

    Returns:
        The :class:`RunResult`.
    """
    resolved = _resolve(resolved, seed)
    duration = float(resolved.duration_s if duration_s is None else duration_s)
    if not duration > 0:
        raise NerfreachError(f"duration_s: expected a positive number of seconds, got {duration}")
    if record and meshcat is None:
        meshcat = make_meshcat()
    navigation = build_navigation_diagram(
        resolved, meshcat=meshcat, problem_factory=problem_factory, recording=record
    )
    simulator = Simulator(navigation.diagram)
    context = simulator.get_mutable_context()
    navigation.set_initial_state(context)
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    simulator.set_monitor(GoalMonitor(navigation))

    if record:
        meshcat.StartRecording(frames_per_second=1.0 / float(resolved.mpc.control_period_s))
    start = wall_clock.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    sim_wall_s = wall_clock.perf_counter() - start
    if record:
        meshcat.StopRecording()
        meshcat.PublishRecording()

    trajectory = read_trajectory(navigation, context)
    controller = navigation.controller
    statistics = controller.get_statistics(controller.GetMyContextFromRoot(context))
    report = _clearance(resolved, trajectory, dense_clearances)
    metrics = _metrics(resolved, trajectory, statistics, report, sim_wall_s, context.get_time())
    guide = controller.guide
    if guide is not None:
        metrics = dataclasses.replace(
            metrics,
            guide=GuideMetrics(
                status=guide.status,
                regions=int(guide.num_regions),
                path_length_m=float(guide.path_length) if guide.success else None,
                build_s=float(guide.build_s),
            ),
        )
    planner = navigation.corridor_planner
    if planner is not None:
        planner_state = planner.get_planner_state(planner.GetMyContextFromRoot(context))
        first = planner_state.events[0]
        route = planner_state.route
        corridor = planner_state.corridor
        metrics = dataclasses.replace(
            metrics,
            corridor=CorridorMetrics(
                route_status=str(route.status),
                route_detail=str(route.detail),
                corridor_status=str(corridor.status),
                route_ms=float(first.route_ms),
                corridor_regions=len(corridor.regions),
                corridor_ms=float(first.corridor_ms),
                replans=int(planner_state.replans),
            ),
        )
    if navigation.agent_log is not None:
        metrics = dataclasses.replace(
            metrics, agents=_agent_metrics(navigation, context, trajectory)
        )
    return RunResult(
        metrics=metrics,
        trajectory=trajectory,
        navigation=navigation,
        context=context,
        clearance=report,
        solve_ms=np.asarray(statistics.solve_ms, dtype=float),
        meshcat=meshcat,
    )


def agent_trajectories(navigation: NavigationDiagram, context: Context, times: np.ndarray):
    """The agents' states (J, K, 6) at the robot's sample ``times`` and their accelerations
    (J, K-1, 3): exact for the zero-order hold, ``u_k = (v_k+1 - v_k) / h_k``."""
    count = len(navigation.agent_plants)
    log = navigation.agent_log.FindLog(context)
    log_times = np.asarray(log.sample_times(), dtype=float)
    stacked = np.asarray(log.data(), dtype=float).T.reshape(-1, 6 * count)
    final = np.concatenate(
        [
            p.GetMyContextFromRoot(context).get_continuous_state_vector().CopyToVector()
            for p in navigation.agent_plants
        ]
    )
    if len(log_times) == 0 or context.get_time() > log_times[-1] + 1e-9:
        log_times = np.append(log_times, context.get_time())
        stacked = np.vstack([stacked, final])
    rows = [int(np.argmin(np.abs(log_times - t))) for t in times]
    states = stacked[rows].reshape(len(times), count, 6).transpose(1, 0, 2)
    steps = np.diff(np.asarray(times, dtype=float))
    accels = (states[:, 1:, 3:] - states[:, :-1, 3:]) / steps[None, :, None]
    return states, accels


def _agent_metrics(navigation: NavigationDiagram, context: Context, trajectory) -> AgentMetrics:
    models = [agent.model for agent in navigation.resolved.agents]
    states, accels = agent_trajectories(navigation, context, trajectory.times)
    report = check_agent_clearance(
        trajectory.times,
        trajectory.positions,
        trajectory.velocities,
        trajectory.applied_inputs[: len(trajectory.times) - 1],
        navigation.resolved.body,
        [model.shape for model in models],
        states,
        accels,
    )
    violations = 0
    for model, path in zip(models, states, strict=True):
        bad = np.linalg.norm(path[:, 3:], axis=1) > model.max_speed + 1e-6
        if model.confinement is not None:
            bad |= ~np.asarray(model.confinement.contains(path[:, :3], tol=1e-6))
        violations += int(bad.sum())
    summary = report.to_dict()
    return AgentMetrics(
        agent_count=len(models),
        agent_collisions=int(summary["agent_collisions"]),
        agent_min_clearance_m=summary["agent_min_clearance_m"],
        agent_min_clearance_lower_m=summary["agent_min_clearance_lower_m"],
        agent_uncertified_gaps=int(summary["agent_uncertified_gaps"]),
        agent_guarantee=agent_guarantee(models),
        agent_bound_violations=violations,
    )


def run_open_loop(
    resolved: ResolvedScenario,
    *,
    seed: int | None = None,
    record: bool = False,
    duration_s: float | None = None,
    dense_clearances: bool = False,
) -> RunResult:
    """Simulates the ``gcs_open_loop`` baseline on a resolved scenario; writes no file.

    A GCS path through Iris regions
    (:func:`nerfreach.planning.paths.gcs_open_loop.plan_gcs_open_loop`,
    inputs within U ⊖ W and v_max) is played open loop by the plant under the scenario's
    seeded actuation error W; the run stops like :func:`run_navigation`'s. Its metrics have
    no MPC ticks; the plan's outcome is in ``guide_*`` (status, regions, path length, build
    time). ``record`` keeps the trajectory only (no Meshcat recording).
    """
    from nerfreach.diagrams.open_loop import build_open_loop_diagram, read_open_loop_trajectory
    from nerfreach.planning.paths.gcs_open_loop import plan_gcs_open_loop
    from nerfreach.systems import ControllerStatistics

    del record  # the trajectory is always returned; there is no viewer to record
    resolved = _resolve(resolved, seed)
    duration = float(resolved.duration_s if duration_s is None else duration_s)
    if not duration > 0:
        raise NerfreachError(f"duration_s: expected a positive number of seconds, got {duration}")
    if np.any(resolved.start_velocity != 0):
        raise NerfreachError("gcs_open_loop: expected a scenario that starts at rest")
    dynamics = resolved.dynamics
    plan = plan_gcs_open_loop(
        resolved.free_arena,
        resolved.cspace_obstacles(),
        resolved.start_position,
        resolved.goal.center(),
        max_acceleration=dynamics.max_acceleration - dynamics.actuation_error,
        max_speed=dynamics.max_speed,
        time_step=float(resolved.mpc.control_period_s),
    )
    navigation = build_open_loop_diagram(resolved, plan)
    simulator = Simulator(navigation.diagram)
    context = simulator.get_mutable_context()
    navigation.set_initial_state(context)
    simulator.set_monitor(GoalMonitor(navigation))
    start = wall_clock.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    sim_wall_s = wall_clock.perf_counter() - start

    trajectory = read_open_loop_trajectory(navigation, context)
    report = _clearance(resolved, trajectory, dense_clearances)
    metrics = _metrics(
        resolved, trajectory, ControllerStatistics(), report, sim_wall_s, context.get_time()
    )
    metrics = dataclasses.replace(
        metrics,
        guide=GuideMetrics(
            status=plan.status,
            regions=int(plan.regions),
            path_length_m=float(plan.path_length) if plan.success else None,
            build_s=float(plan.build_s),
        ),
    )
    return RunResult(
        metrics=metrics,
        trajectory=trajectory,
        navigation=navigation,
        context=context,
        clearance=report,
        solve_ms=np.zeros(0),
    )


def simulate(
    scenario_path: str | os.PathLike | Scenario | ResolvedScenario,
    out_dir: str | os.PathLike,
    meshcat: bool = False,
    seed: int | None = None,
    duration_s: float | None = None,
    problem_factory=MpcProblem,
    figures: bool = True,
) -> RunMetrics:
    """Simulates a scenario and writes a run folder.

    Writes into ``out_dir`` (each file atomically, see :data:`RUN_FILES`): ``recording.html``
    (Meshcat ``StaticHtml()`` of the whole run; opens offline), ``trajectory.csv``
    (:data:`~nerfreach.diagrams.navigation.TRAJECTORY_COLUMNS`), ``scene.json`` (arena,
    body, goal and obstacles as ``A``, ``b``, ``vertices``), ``metrics.json``
    (:meth:`RunMetrics.to_dict`), ``trajectory.png`` and ``timeseries.png``
    (:mod:`nerfreach.plots`), and ``diagram.dot`` (the diagram's Graphviz text).

    Args:
        scenario_path: a scenario YAML file (or a loaded / resolved scenario).
        out_dir: the run folder (created).
        meshcat: serve a live Meshcat viewer (its URL is printed) and run in real time.
        seed: override the scenario's seed (random obstacles and actuation error).
        duration_s: override the scenario's duration (seconds).
        problem_factory: builds the MPC problem (tests inject solver failures with it).
        figures: whether to draw ``trajectory.png`` and ``timeseries.png``.

    Returns:
        The :class:`RunMetrics` (also in ``metrics.json``).
    """
    resolved = _resolve(scenario_path, seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    viewer = make_meshcat(live=meshcat)
    if meshcat:
        print(f"Meshcat: {viewer.web_url()}", flush=True)
    result = run_navigation(
        resolved,
        meshcat=viewer,
        record=True,
        duration_s=duration_s,
        problem_factory=problem_factory,
        dense_clearances=figures,
        realtime=meshcat,
    )
    write_run_folder(out_dir, resolved, result, figures=figures)
    return result.metrics


def write_run_folder(
    out_dir: Path, resolved: ResolvedScenario, result: RunResult, figures: bool = True
) -> None:
    """Writes a run's files into ``out_dir`` (see :func:`simulate`)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if result.meshcat is not None:
        atomic_write_text(out_dir / "recording.html", result.meshcat.StaticHtml())
    atomic_write_text(out_dir / "trajectory.csv", result.trajectory.to_csv())
    scene = resolved.scene_dict()
    scene["goal_tolerance_m"] = float(resolved.goal_tolerance_m)
    atomic_write_json(out_dir / "scene.json", scene)
    atomic_write_text(out_dir / "diagram.dot", result.navigation.diagram.GetGraphvizString())
    if figures:
        draw_run_figures(out_dir, resolved, result)
    atomic_write_json(out_dir / "metrics.json", result.metrics.to_dict())


def draw_run_figures(out_dir: Path, resolved: ResolvedScenario, result: RunResult) -> None:
    """Draws trajectory.png (with R(T) every :data:`FIGURE_REACH_PERIOD_S`) and timeseries.png.

    ``timeseries.png`` needs the clearance check's dense samples (``dense_clearances``).
    """
    from nerfreach.plots import plot_timeseries, plot_trajectory_3d

    trajectory = result.trajectory
    estimator = result.navigation.estimator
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
    route, regions = None, ()
    planner = result.navigation.corridor_planner
    if planner is not None:
        planner_state = planner.get_planner_state(planner.GetMyContextFromRoot(result.context))
        route = planner_state.route.waypoints
        regions = planner_state.corridor.regions
    plot_trajectory_3d(
        Path(out_dir) / "trajectory.png",
        resolved.arena,
        resolved.obstacles,
        resolved.goal,
        resolved.body,
        trajectory.positions,
        reachable_sets=reachable_sets,
        route=route,
        regions=regions,
        title=f"{title}: path and R(T = {estimator.lookahead:g} s)",
    )
    plot_timeseries(
        Path(out_dir) / "timeseries.png",
        trajectory.times,
        trajectory.velocities,
        trajectory.applied_inputs[:-1],
        result.clearance.dense_clearance_m,
        clearance_times=result.clearance.dense_times,
        title=title,
        input_limit=float(resolved.dynamics.max_acceleration),
    )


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


def _clearance(
    resolved: ResolvedScenario, trajectory: Trajectory, dense_clearances: bool
) -> ClearanceReport:
    """The certified clearance check of an executed trajectory against the scene."""
    return check_clearance(
        trajectory.times,
        trajectory.positions,
        trajectory.velocities,
        trajectory.applied_inputs,
        resolved.body,
        resolved.obstacles,
        arena=resolved.arena,
        dense_clearances=dense_clearances,
    )


def _metrics(
    resolved: ResolvedScenario,
    trajectory: Trajectory,
    statistics,
    report: ClearanceReport,
    sim_wall_s: float,
    end_time: float,
) -> RunMetrics:
    reached = [resolved.goal_reached(position) for position in trajectory.positions]
    time_to_goal = float(trajectory.times[reached.index(True)]) if any(reached) else None
    min_clearance = report.min_clearance_m
    verified = [index for index, fallback in enumerate(statistics.fallbacks) if not fallback]
    guarantee_from_tick = verified[0] if verified else None
    safe_fallback_ticks = int(sum(statistics.fallbacks[guarantee_from_tick:])) if verified else 0
    return RunMetrics(
        scenario=resolved.name,
        seed=int(resolved.seed),
        goal_reached=bool(reached[-1]),
        time_to_goal_s=time_to_goal,
        min_clearance_m=float(min_clearance) if np.isfinite(min_clearance) else None,
        collisions=int(report.collisions),
        mpc_solve_ms=SolveTimes(**statistics.solve_ms_summary()),
        fallbacks=int(statistics.num_fallbacks),
        mpc_ticks=int(statistics.num_ticks),
        sim_time_s=float(end_time),
        sim_wall_s=float(sim_wall_s),
        realtime_factor=float(end_time / sim_wall_s) if sim_wall_s > 0 else None,
        final_goal_distance_m=float(resolved.goal_distance(trajectory.positions[-1])),
        final_speed_mps=float(np.linalg.norm(trajectory.velocities[-1])),
        arena_violations=int(report.arena_violations),
        max_integration_gap_m=float(report.max_integration_gap_m),
        mode=str(resolved.mpc_settings().mode),
        guarantee_from_tick=guarantee_from_tick,
        safe_fallback_ticks=safe_fallback_ticks,
        max_penetration_m=float(report.max_penetration_m),
    )
