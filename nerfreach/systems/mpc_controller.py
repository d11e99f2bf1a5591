"""``MpcController``: the reachable-set MPC of :mod:`nerfreach.planning` as a discrete system.

Every control period the controller reads the state, solves the MPC
(:meth:`nerfreach.planning.MpcProblem.solve`, which falls back to the shifted previous plan
when a solve fails) and holds the plan's first input until the next tick: the control is
discrete state behind a state output port, a zero-order hold. The plan, the controller's
statistics (solve times, fallbacks) and the progress along a global guide are abstract state
updated in the same event, so a Simulator reset or a cloned context starts from its own.

Drake updates discrete and abstract state together only in an *unrestricted* update, so the
tick is a periodic unrestricted update event (a discrete update event may write discrete
state only). The :class:`~nerfreach.planning.MpcProblem` is built once, at initialization,
from the geometry on the input ports (which are read then only: the scene is static), and
updated in place each tick. It is the solver's workspace (warm start, previous plan for the
fallback); a new initialization rebuilds it, so each simulation starts afresh.

With ``global_guide=True`` the initialization also builds a
:class:`~nerfreach.planning.paths.guide.GlobalGuide` (Iris regions and a GCS path from the state at
initialization to the goal's centre, in the C-space of the problem's obstacles) and a
:class:`~nerfreach.planning.paths.guide_tracker.GuideTracker`; each tick passes the tracker's
carrot as the MPC's ``target`` until the rest of the path is within the lookahead (then the
goal set itself).

In corridor mode (``settings.mode == "corridor"``) the ``corridor`` input carries the
:class:`~nerfreach.planning.paths.corridor.Corridor` of a
:class:`~nerfreach.systems.CorridorPlanner`; each tick hands it to the problem
(``MpcProblem.set_corridor``) when it differs from the one the problem holds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, pontryagin_difference
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.planning.paths.guide import GlobalGuide, GuideSettings
from nerfreach.planning.paths.guide_tracker import GuideTracker


@dataclass(frozen=True)
class ControllerStatistics:
    """What the controller did so far: one entry per tick."""

    times: tuple[float, ...] = ()
    """Tick times (s)."""

    solve_ms: tuple[float, ...] = ()
    """Wall time of each tick's solve (ms), fallbacks included."""

    fallbacks: tuple[bool, ...] = ()
    """Whether the tick applied the shifted previous plan."""

    controls: tuple[tuple[float, ...], ...] = ()
    """The control held from each tick to the next (the plan's first input)."""

    holds: tuple[bool, ...] = ()
    """Whether the tick's fallback was the position hold (the last verified plan had run
    out, or there was none): a subset of ``fallbacks``."""

    def __deepcopy__(self, memo) -> ControllerStatistics:
        # Immutable (tuples of numbers): Drake clones abstract state with deepcopy at every
        # update; sharing the value keeps a tick O(1) instead of O(ticks so far).
        return self

    @property
    def num_ticks(self) -> int:
        """Number of ticks."""
        return len(self.times)

    @property
    def num_fallbacks(self) -> int:
        """Number of ticks that fell back (to the shifted verified plan or the hold)."""
        return int(sum(self.fallbacks))

    @property
    def num_holds(self) -> int:
        """Number of fallback ticks that held position."""
        return int(sum(self.holds))

    def appended(
        self,
        time: float,
        solve_ms: float,
        fallback: bool,
        control: np.ndarray,
        hold: bool = False,
    ) -> ControllerStatistics:
        """Returns these statistics with one more tick."""
        return replace(
            self,
            times=(*self.times, float(time)),
            solve_ms=(*self.solve_ms, float(solve_ms)),
            fallbacks=(*self.fallbacks, bool(fallback)),
            controls=(*self.controls, tuple(float(value) for value in control)),
            holds=(*self.holds, bool(hold)),
        )

    def solve_ms_summary(self) -> dict[str, float]:
        """Returns ``{"median", "p95", "max"}`` of the solve times (ms); zeros when none."""
        if not self.solve_ms:
            return {"median": 0.0, "p95": 0.0, "max": 0.0}
        values = np.asarray(self.solve_ms, dtype=float)
        return {
            "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)),
            "max": float(np.max(values)),
        }


class MpcController(LeafSystem):
    """Receding-horizon MPC tick at the control period; the control is a zero-order hold.

    .. pydrake_system::

        name: MpcController
        input_ports:
        - state
        - body
        - goal
        - obstacles
        - error_sets
        - corridor (optional)
        - agents (optional)
        output_ports:
        - control
        - plan

    ``state`` is ``[p; v]``; ``body`` the robot body S in the robot frame; ``goal`` a
    polytope and ``obstacles`` a list of polytopes in W; ``error_sets`` the
    :class:`~nerfreach.reach.ErrorSets` from the
    :class:`~nerfreach.systems.ReachableSetEstimator` (may be left unconnected: no
    uncertainty); ``corridor`` a :class:`~nerfreach.planning.paths.corridor.Corridor` or None (read
    in corridor mode only; may be left unconnected). ``control`` is the commanded
    acceleration (3); ``plan`` the latest :class:`~nerfreach.planning.Plan` (None before the
    first tick).

    Args:
        settings: the MPC settings (its ``time_step`` is the control period).
        arena: the arena Ω (the whole body stays inside it).
        problem_factory: builds the problem from ``(settings, arena, body, goal, obstacles,
            error_sets)`` (and ``target_tracking=True`` with a global guide); default
            :class:`~nerfreach.planning.MpcProblem`. Tests pass a wrapper to inject solver
            failures.
        global_guide: build a global guide at initialization and track its carrot (mode
            "facets" only: in mode "corridor" the corridor's route guides the MPC).
        guide_settings: the guide's settings (default ``GuideSettings(max_speed=v_max)``).
        guide_lookahead: carrot distance along the path (m); default
            :meth:`~nerfreach.planning.paths.guide_tracker.GuideTracker.default_lookahead`.
        agent_rows: ``(body, goal) -> AgentRows`` (``nerfreach.agents``): the agents' rows,
            passed to the problem factory in ``extra_separations``; each tick hands them the
            ``agents`` input (an ``AgentMeasurements``: ``time``, ``states``). None: no agents.
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: Polytope,
        problem_factory=MpcProblem,
        global_guide: bool = False,
        guide_settings: GuideSettings | None = None,
        guide_lookahead: float | None = None,
        agent_rows=None,
    ) -> None:
        super().__init__()
        self._agent_rows = agent_rows
        self._agents = None  # the AgentRows of the problem built at initialization
        self._settings = settings
        self._global_guide = bool(global_guide)
        self._guide_settings = (
            GuideSettings(max_speed=settings.max_speed)
            if guide_settings is None
            else guide_settings
        )
        self._guide_lookahead = float(
            GuideTracker.default_lookahead(settings) if guide_lookahead is None else guide_lookahead
        )
        self._corridor_mode = settings.mode == "corridor"
        if self._global_guide and self._corridor_mode:
            raise NerfreachError(
                'global_guide: expected False with MpcSettings.mode "corridor" (the corridor\'s '
                'route guides it; the global guide is for mode "facets")'
            )
        self._arena = arena
        self._problem_factory = problem_factory
        # The solver's workspace, rebuilt at each initialization (see the module docstring).
        self._problem = None
        self._tracker: GuideTracker | None = None
        self._control_period = float(settings.time_step)

        self._state_port = self.DeclareVectorInputPort("state", 6)
        self._body_port = self.DeclareAbstractInputPort("body", AbstractValue.Make(None))
        self._goal_port = self.DeclareAbstractInputPort("goal", AbstractValue.Make(None))
        self._obstacles_port = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make([]))
        self._error_sets_port = self.DeclareAbstractInputPort(
            "error_sets", AbstractValue.Make(None)
        )
        self._corridor_port = self.DeclareAbstractInputPort("corridor", AbstractValue.Make(None))
        self._agents_port = self.DeclareAbstractInputPort("agents", AbstractValue.Make(None))

        self._control_index = self.DeclareDiscreteState(3)
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(None))
        self._statistics_index = self.DeclareAbstractState(
            AbstractValue.Make(ControllerStatistics())
        )
        self._guide_progress_index = self.DeclareAbstractState(AbstractValue.Make(0.0))
        self.DeclareInitializationUnrestrictedUpdateEvent(self.Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=self._control_period, offset_sec=0.0, update=self.UpdatePlan
        )
        self._control_port = self.DeclareStateOutputPort("control", self._control_index)
        self._plan_port = self.DeclareStateOutputPort("plan", self._plan_index)

    @property
    def control_period(self) -> float:
        """Seconds between ticks."""
        return self._control_period

    @property
    def settings(self) -> MpcSettings:
        """The MPC settings."""
        return self._settings

    @property
    def problem(self):
        """The MpcProblem built at initialization (None before)."""
        return self._problem

    @property
    def guide(self) -> GlobalGuide | None:
        """The global guide built at initialization (None without ``global_guide``); when its
        ``success`` is False the MPC runs unguided."""
        return None if self._tracker is None else self._tracker.guide

    @property
    def guide_lookahead(self) -> float:
        """Carrot distance along the guide's path (m)."""
        return self._guide_lookahead

    def get_state_input_port(self):
        """Returns the input port ``state``."""
        return self._state_port

    def get_body_input_port(self):
        """Returns the input port ``body``."""
        return self._body_port

    def get_goal_input_port(self):
        """Returns the input port ``goal``."""
        return self._goal_port

    def get_obstacles_input_port(self):
        """Returns the input port ``obstacles`` (a list of polytopes)."""
        return self._obstacles_port

    def get_error_sets_input_port(self):
        """Returns the input port ``error_sets``."""
        return self._error_sets_port

    def get_corridor_input_port(self):
        """Returns the optional input port ``corridor``."""
        return self._corridor_port

    def get_agents_input_port(self):
        """Returns the optional input port ``agents`` (the agents' measurements)."""
        return self._agents_port

    def get_control_output_port(self):
        """Returns the output port ``control`` (a zero-order hold of the plan's first input)."""
        return self._control_port

    def get_plan_output_port(self):
        """Returns the output port ``plan``."""
        return self._plan_port

    def get_statistics(self, context: Context) -> ControllerStatistics:
        """Returns the statistics held in this system's ``context``."""
        return context.get_abstract_state(self._statistics_index).get_value()

    def get_plan(self, context: Context):
        """Returns the latest plan held in this system's ``context`` (None before a tick)."""
        return context.get_abstract_state(self._plan_index).get_value()

    def get_guide_progress(self, context: Context) -> float:
        """Returns the arc length (m) reached along the guide's path, held in ``context``."""
        return float(context.get_abstract_state(self._guide_progress_index).get_value())

    def Initialize(self, context: Context, state: State) -> None:
        """Builds the MpcProblem (and the guide) from the inputs; clears plan and statistics."""
        self._build_problem(context)
        state.get_mutable_discrete_state(self._control_index).SetFromVector(np.zeros(3))
        state.get_mutable_abstract_state(self._plan_index).set_value(None)
        state.get_mutable_abstract_state(self._statistics_index).set_value(ControllerStatistics())
        state.get_mutable_abstract_state(self._guide_progress_index).set_value(0.0)

    def UpdatePlan(self, context: Context, state: State) -> None:
        """One MPC tick: solve (or fall back), hold the first input, store plan and stats."""
        if self._problem is None:
            self._build_problem(context)
        x = np.asarray(self._state_port.Eval(context), dtype=float)
        if self._corridor_mode:
            connected = self._corridor_port.HasValue(context)
            corridor = self._corridor_port.Eval(context) if connected else None
            if corridor is not self._problem.corridor:
                self._problem.set_corridor(corridor)
        target = None
        if self._tracker is not None:
            target, progress = self._tracker.target(x[:3], self.get_guide_progress(context))
            state.get_mutable_abstract_state(self._guide_progress_index).set_value(progress)
        rows = self._agents
        if rows is not None and self._agents_port.HasValue(context):
            measured = self._agents_port.Eval(context)
            rows.update(measured.states, measured.time)
        extra = {} if target is None else {"target": target}
        plan = self._problem.solve(x, context.get_time(), **extra)
        control = np.asarray(plan.inputs[0], dtype=float)
        state.get_mutable_discrete_state(self._control_index).SetFromVector(control)
        state.get_mutable_abstract_state(self._plan_index).set_value(plan)
        statistics = self.get_statistics(context)
        state.get_mutable_abstract_state(self._statistics_index).set_value(
            statistics.appended(
                context.get_time(),
                plan.solve_ms,
                plan.fallback,
                control,
                hold=plan.hold_point is not None,
            )
        )

    def _build_problem(self, context: Context) -> None:
        body = self._body_port.Eval(context)
        goal = self._goal_port.Eval(context)
        error_sets = (
            self._error_sets_port.Eval(context) if self._error_sets_port.HasValue(context) else None
        )
        extra: dict[str, object] = {"target_tracking": True} if self._global_guide else {}
        self._agents = None
        if self._agent_rows is not None:
            self._agents = self._agent_rows(body, goal)
            extra["extra_separations"] = [self._agents]
        self._problem = self._problem_factory(
            self._settings,
            self._arena,
            body,
            goal,
            list(self._obstacles_port.Eval(context)),
            error_sets,
            **extra,
        )
        self._tracker = None
        if self._global_guide:
            start = np.asarray(self._state_port.Eval(context), dtype=float)[:3]
            guide = GlobalGuide.build(
                pontryagin_difference(self._arena, body),
                self._problem.cspace_obstacles,
                start,
                goal.center(),
                self._guide_settings,
            )
            self._tracker = GuideTracker(guide, self._guide_lookahead)
