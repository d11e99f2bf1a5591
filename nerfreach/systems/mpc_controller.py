"""``MpcController``: the reachable-set MPC of :mod:`nerfreach.planning` as a discrete system.

Every control period the controller reads the state, solves the MPC
(:meth:`nerfreach.planning.MpcProblem.solve`, which falls back to the shifted previous plan
when a solve fails) and holds the plan's first input until the next tick: the control is
discrete state behind a state output port, a zero-order hold. The plan and the controller's
statistics (solve times, fallbacks) are abstract state updated in the same event.

Drake updates discrete and abstract state together only in an *unrestricted* update, so the
tick is a periodic unrestricted update event (a discrete update event may write discrete
state only). The :class:`~nerfreach.planning.MpcProblem` is built once, at initialization,
from the geometry on the input ports (which are read then only: the scene is static), and
updated in place each tick. It is the solver's workspace (warm start, previous plan for the
fallback); a new initialization rebuilds it, so each simulation starts afresh.

With ``global_guide=True`` the initialization also builds a
:class:`~nerfreach.planning.guide.GlobalGuide` (Iris regions and a GCS path from the state at
initialization to the goal's centre, in the C-space of the problem's obstacles), and each
tick passes the guide's carrot as the MPC's ``target`` until the rest of the path is within
the lookahead (then the goal set itself). Like the problem, the guide and the progress along
it are the controller's workspace, rebuilt at initialization.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.planning.guide import GlobalGuide, GuideSettings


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
        """Number of ticks that fell back to the previous plan."""
        return int(sum(self.fallbacks))

    def appended(
        self, time: float, solve_ms: float, fallback: bool, control: np.ndarray
    ) -> ControllerStatistics:
        """Returns these statistics with one more tick."""
        return replace(
            self,
            times=(*self.times, float(time)),
            solve_ms=(*self.solve_ms, float(solve_ms)),
            fallbacks=(*self.fallbacks, bool(fallback)),
            controls=(*self.controls, tuple(float(value) for value in control)),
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


@dataclass
class _Geometry:
    """The geometry inputs the MpcProblem was built from."""

    body: Polytope | None = None
    goal: Polytope | None = None
    obstacles: list = field(default_factory=list)
    error_sets: object = None


class MpcController(LeafSystem):
    """Receding-horizon MPC tick at the control period; the control is a zero-order hold.

    .. pydrake_system::

        name: MpcController
        input_ports:
        - state
        - body
        - goal
        - obstacle_0
        - ...
        - obstacle_{n-1}
        - error_sets
        output_ports:
        - control
        - plan

    ``state`` is ``[p; v]``; ``body`` the robot body S in the robot frame; ``goal`` and
    ``obstacle_i`` polytopes in W; ``error_sets`` the :class:`~nerfreach.reach.ErrorSets`
    from the :class:`~nerfreach.systems.ReachableSetEstimator` (may be left unconnected:
    no uncertainty). ``control`` is the commanded acceleration (3); ``plan`` the latest
    :class:`~nerfreach.planning.Plan` (None before the first tick).

    Args:
        settings: the MPC settings (its ``time_step`` is the control period).
        arena: the arena Ω (the whole body stays inside it).
        num_obstacles: number of ``obstacle_i`` input ports.
        problem_factory: builds the problem from ``(settings, arena, body, goal, obstacles,
            error_sets)`` (and ``target_tracking=True`` with a global guide); default
            :class:`~nerfreach.planning.MpcProblem`. Tests pass a wrapper to inject solver
            failures.
        global_guide: build a global guide at initialization and track its carrot.
        guide_settings: the guide's settings (default ``GuideSettings(max_speed=v_max)``).
        guide_lookahead: carrot distance along the path (m); default the farthest a plan
            can end from its start (rest to rest, per-axis bounds, along a diagonal),
            ``√3 min(v_max T, (u_max − w_max) T²/4)``, ``T = N h``, so that the carrot stays
            at the edge of the plan's reach and the robot keeps its speed.
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: Polytope,
        num_obstacles: int,
        problem_factory=MpcProblem,
        global_guide: bool = False,
        guide_settings: GuideSettings | None = None,
        guide_lookahead: float | None = None,
    ) -> None:
        super().__init__()
        self._settings = settings
        self._global_guide = bool(global_guide)
        self._guide_settings = (
            GuideSettings(max_speed=settings.max_speed)
            if guide_settings is None
            else guide_settings
        )
        if guide_lookahead is None:
            T = settings.duration
            reach = min(settings.max_speed * T, settings.nominal_acceleration * T * T / 4.0)
            guide_lookahead = float(np.sqrt(3.0)) * reach
        self._guide_lookahead = float(guide_lookahead)
        self._guide: GlobalGuide | None = None
        self._guide_progress = 0.0
        self._arena = arena
        self._problem_factory = problem_factory
        self._problem = None
        self._geometry = _Geometry()
        self._control_period = float(settings.time_step)

        self._state_port = self.DeclareVectorInputPort("state", 6)
        self._body_port = self.DeclareAbstractInputPort("body", AbstractValue.Make(None))
        self._goal_port = self.DeclareAbstractInputPort("goal", AbstractValue.Make(None))
        self._obstacle_ports = [
            self.DeclareAbstractInputPort(f"obstacle_{index}", AbstractValue.Make(None))
            for index in range(num_obstacles)
        ]
        self._error_sets_port = self.DeclareAbstractInputPort(
            "error_sets", AbstractValue.Make(None)
        )

        self._control_index = self.DeclareDiscreteState(3)
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(None))
        self._statistics_index = self.DeclareAbstractState(
            AbstractValue.Make(ControllerStatistics())
        )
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
    def problem(self):
        """The MpcProblem built at initialization (None before)."""
        return self._problem

    @property
    def guide(self) -> GlobalGuide | None:
        """The global guide built at initialization (None without ``global_guide``); when its
        ``success`` is False the MPC runs unguided."""
        return self._guide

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

    def get_obstacle_input_port(self, index: int):
        """Returns the input port ``obstacle_<index>``."""
        return self._obstacle_ports[index]

    def get_error_sets_input_port(self):
        """Returns the input port ``error_sets``."""
        return self._error_sets_port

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

    def Initialize(self, context: Context, state: State) -> None:
        """Builds the MpcProblem from the geometry inputs; clears plan and statistics."""
        self._build_problem(context)
        state.get_mutable_discrete_state(self._control_index).SetFromVector(np.zeros(3))
        state.get_mutable_abstract_state(self._plan_index).set_value(None)
        state.get_mutable_abstract_state(self._statistics_index).set_value(ControllerStatistics())

    def UpdatePlan(self, context: Context, state: State) -> None:
        """One MPC tick: solve (or fall back), hold the first input, store plan and stats."""
        if self._problem is None:
            self._build_problem(context)
        x = np.asarray(self._state_port.Eval(context), dtype=float)
        plan = self._problem.solve(x, context.get_time(), **self._target_argument(x[:3]))
        control = np.asarray(plan.inputs[0], dtype=float)
        state.get_mutable_discrete_state(self._control_index).SetFromVector(control)
        state.get_mutable_abstract_state(self._plan_index).set_value(plan)
        statistics = self.get_statistics(context)
        state.get_mutable_abstract_state(self._statistics_index).set_value(
            statistics.appended(context.get_time(), plan.solve_ms, plan.fallback, control)
        )

    def _read_geometry(self, context: Context) -> _Geometry:
        return _Geometry(
            body=self._body_port.Eval(context),
            goal=self._goal_port.Eval(context),
            obstacles=[port.Eval(context) for port in self._obstacle_ports],
            error_sets=(
                self._error_sets_port.Eval(context)
                if self._error_sets_port.HasValue(context)
                else None
            ),
        )

    def _target_argument(self, position: np.ndarray) -> dict:
        """``{"target": carrot}`` while the guide leads the MPC, else ``{}``."""
        guide = self._guide
        if guide is None or not guide.success:
            return {}
        self._guide_progress = max(self._guide_progress, guide.project(position))
        if guide.path_length - self._guide_progress <= self._guide_lookahead:
            return {}  # the rest of the path is within reach: the goal set takes over
        return {"target": guide.carrot(position, self._guide_lookahead, self._guide_progress)}

    def _build_problem(self, context: Context) -> None:
        geometry = self._read_geometry(context)
        extra = {"target_tracking": True} if self._global_guide else {}
        self._problem = self._problem_factory(
            self._settings,
            self._arena,
            geometry.body,
            geometry.goal,
            geometry.obstacles,
            geometry.error_sets,
            **extra,
        )
        self._geometry = geometry
        self._guide = None
        self._guide_progress = 0.0
        if self._global_guide:
            body = geometry.body
            arena_A = np.asarray(self._arena.A, dtype=float)
            free = Polytope.from_halfspaces(
                arena_A, np.asarray(self._arena.b) - body.support(arena_A)
            )
            start = np.asarray(self._state_port.Eval(context), dtype=float)[:3]
            self._guide = GlobalGuide.build(
                free,
                self._problem.cspace_obstacles,
                start,
                geometry.goal.center(),
                self._guide_settings,
            )
