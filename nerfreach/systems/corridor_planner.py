"""``CorridorPlanner``: the route and the safe corridor of DESIGN §6b as a discrete system.

At initialization the planner reads the robot's (measured) state, its body, the goal and the
obstacles, works out the free arena Ω ⊖ S and the C-space obstacles C_i = O_i ⊕ (−S) once,
and plans a route and a corridor along it
(:func:`nerfreach.planning.paths.corridor.plan_corridor`). Every ``check_period`` seconds it
records the robot's progress along the route and asks
:func:`nerfreach.planning.paths.corridor.should_replan` whether the robot has left the corridor or
stopped making progress; if so, it plans again from where the robot is. A re-plan whose
corridor is not complete (status other than ``"ok"``) keeps the previous one when that has
regions (the MPC's rows stay valid: the regions are clear of every obstacle wherever the
robot is), and a re-plan waits at least ``min_replan_interval`` seconds after the previous
one.

Everything the planner knows is abstract state (one immutable :class:`CorridorPlannerState`),
so a Simulator reset or a cloned context starts from its own; the outputs only read it (no
planning inside an output calculation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from nerfreach.geometry import Polytope, cspace_obstacle, pontryagin_difference
from nerfreach.planning.paths.corridor import (
    Corridor,
    CorridorSettings,
    plan_corridor,
    should_replan,
)
from nerfreach.planning.paths.route import RouteSettings

__all__ = ["CorridorPlanner", "CorridorPlannerState", "PlanningEvent"]


@dataclass(frozen=True)
class PlanningEvent:
    """One call of the planning core: at initialization or a re-plan."""

    time: float
    """Simulation time (s)."""
    status: str
    """The corridor's status (``"ok"`` or why not)."""
    route_ms: float
    """Wall time of the route search (ms)."""
    corridor_ms: float
    """Wall time of the corridor (Iris regions) along it (ms)."""
    regions: int
    """Number of regions."""
    kept: bool
    """Whether the planner kept this corridor (a failed re-plan keeps the previous one)."""


@dataclass(frozen=True)
class CorridorPlannerState:
    """The planner's abstract state (immutable: Drake's copies share it)."""

    corridor: Corridor | None = None
    """The corridor in use (None before initialization)."""
    free_arena: Polytope | None = None
    """Ω ⊖ S."""
    cspace_obstacles: tuple[Polytope, ...] = ()
    """C_i = O_i ⊕ (−S), uninflated."""
    goal: Polytope | None = None
    """The goal set G."""
    progress: tuple[float, ...] = ()
    """Progress along the current corridor's route at each check since it was planned (m)."""
    events: tuple[PlanningEvent, ...] = ()
    """Every call of the planning core, the first at initialization."""
    last_plan_time: float = 0.0
    """When the current corridor was planned (s)."""

    def __deepcopy__(self, memo) -> CorridorPlannerState:
        return self

    @property
    def replans(self) -> int:
        """Number of re-plans after the initial plan (kept or not)."""
        return max(0, len(self.events) - 1)

    @property
    def route(self):
        """The current corridor's route (None before initialization)."""
        return None if self.corridor is None else self.corridor.route


class CorridorPlanner(LeafSystem):
    """Plans the route and the corridor at initialization; re-plans when the robot strays.

    .. pydrake_system::

        name: CorridorPlanner
        input_ports:
        - state
        - body
        - goal
        - obstacles
        output_ports:
        - route
        - corridor

    ``state`` is the (measured) ``[p; v]``; ``body`` the robot body S in the robot frame;
    ``goal`` a polytope and ``obstacles`` a list of polytopes in W. ``route`` holds the
    :class:`~nerfreach.planning.paths.route.Route` and ``corridor`` the
    :class:`~nerfreach.planning.paths.corridor.Corridor` (both None before initialization).

    Args:
        arena: the arena Ω.
        route_settings: the route search's settings.
        corridor_settings: the corridor's settings.
        check_period: seconds between progress checks (usually the control period).
        min_replan_interval: seconds a re-plan waits after the previous plan.
    """

    def __init__(
        self,
        arena: Polytope,
        route_settings: RouteSettings,
        corridor_settings: CorridorSettings,
        check_period: float = 0.1,
        min_replan_interval: float = 1.0,
    ) -> None:
        super().__init__()
        self._arena = arena
        self._route_settings = route_settings
        self._corridor_settings = corridor_settings
        self._check_period = float(check_period)
        self._min_replan_interval = float(min_replan_interval)

        self._state_port = self.DeclareVectorInputPort("state", 6)
        self._body_port = self.DeclareAbstractInputPort("body", AbstractValue.Make(None))
        self._goal_port = self.DeclareAbstractInputPort("goal", AbstractValue.Make(None))
        self._obstacles_port = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make([]))

        self._planner_index = self.DeclareAbstractState(AbstractValue.Make(CorridorPlannerState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self.Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=self._check_period, offset_sec=self._check_period, update=self.CheckProgress
        )
        self._route_port = self.DeclareAbstractOutputPort(
            "route",
            alloc=lambda: AbstractValue.Make(None),
            calc=self.CalcRoute,
            prerequisites_of_calc={self.abstract_state_ticket(self._planner_index)},
        )
        self._corridor_port = self.DeclareAbstractOutputPort(
            "corridor",
            alloc=lambda: AbstractValue.Make(None),
            calc=self.CalcCorridor,
            prerequisites_of_calc={self.abstract_state_ticket(self._planner_index)},
        )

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

    def get_route_output_port(self):
        """Returns the output port ``route``."""
        return self._route_port

    def get_corridor_output_port(self):
        """Returns the output port ``corridor``."""
        return self._corridor_port

    def get_planner_state(self, context: Context) -> CorridorPlannerState:
        """Returns the planner's state held in this system's ``context``."""
        return context.get_abstract_state(self._planner_index).get_value()

    def CalcRoute(self, context: Context, output: AbstractValue) -> None:
        """Writes the current route."""
        output.set_value(self.get_planner_state(context).route)

    def CalcCorridor(self, context: Context, output: AbstractValue) -> None:
        """Writes the current corridor."""
        output.set_value(self.get_planner_state(context).corridor)

    def Initialize(self, context: Context, state: State) -> None:
        """Works out Ω ⊖ S and the C_i, and plans from the state at initialization."""
        body = self._body_port.Eval(context)
        obstacles: Sequence[Polytope] = self._obstacles_port.Eval(context)
        planner = CorridorPlannerState(
            free_arena=pontryagin_difference(self._arena, body),
            cspace_obstacles=tuple(cspace_obstacle(obstacle, body) for obstacle in obstacles),
            goal=self._goal_port.Eval(context),
        )
        planner = self._planned(planner, context, initial=True)
        state.get_mutable_abstract_state(self._planner_index).set_value(planner)

    def CheckProgress(self, context: Context, state: State) -> None:
        """Records the progress along the route; re-plans when the core says so."""
        planner = self.get_planner_state(context)
        corridor = planner.corridor
        if corridor is None:
            return
        position = np.asarray(self._state_port.Eval(context), dtype=float)[:3]
        progress = (*planner.progress, float(corridor.progress(position)))
        planner = replace(planner, progress=progress)
        waited = context.get_time() - planner.last_plan_time >= self._min_replan_interval - 1e-9
        if waited and should_replan(corridor, position, progress):
            planner = self._planned(planner, context, initial=False)
        state.get_mutable_abstract_state(self._planner_index).set_value(planner)

    def _planned(
        self, planner: CorridorPlannerState, context: Context, initial: bool
    ) -> CorridorPlannerState:
        """``planner`` after one call of the planning core from the current position."""
        position = np.asarray(self._state_port.Eval(context), dtype=float)[:3]
        corridor = plan_corridor(
            planner.free_arena,
            list(planner.cspace_obstacles),
            position,
            planner.goal,
            self._route_settings,
            self._corridor_settings,
        )
        previous = planner.corridor
        keep = initial or previous is None or not previous.regions or corridor.ok
        event = PlanningEvent(
            time=float(context.get_time()),
            status=str(corridor.status),
            route_ms=float(corridor.route.build_ms),
            corridor_ms=float(corridor.build_ms),
            regions=len(corridor.regions),
            kept=bool(keep),
        )
        if not keep:
            return replace(
                planner,
                events=(*planner.events, event),
                progress=(),
                last_plan_time=float(context.get_time()),
            )
        return replace(
            planner,
            corridor=corridor,
            events=(*planner.events, event),
            progress=(),
            last_plan_time=float(context.get_time()),
        )
