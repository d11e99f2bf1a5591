"""``NavigationVisualizer``: draws the navigation scene in Meshcat, live and into a recording.

Obstacles, the goal and the arena are drawn once (an initialization publish event); the robot
body, the current plan, the reachable set at the lookahead and the executed path are drawn
by a periodic publish event, and so are the route (a polyline) and the corridor's regions
(translucent) whenever a new one arrives (corridor mode, DESIGN §6b). Polytopes are drawn
as ``VPolytope(vertices).ToShapeConvex()`` (``HPolyhedron.ToShapeWithPose`` is not
implemented in Drake 1.51).

Meshcat animations can move objects and change their properties but cannot add objects, so
in recording mode every tick's plan, reachable set and path segment is its own object whose
``visible`` property the animation switches on at its tick (and, for the plan and the
reachable set, off at the next one). Reachable sets at multiples of ``trail_period`` stay
visible, faded, as in the paper's Figs. 7-8. Without recording, one object per item is
redrawn in place.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, Rgba
from pydrake.geometry.optimization import VPolytope
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from nerfreach.geometry import Polytope

OBSTACLE_COLOR = Rgba(0.85, 0.27, 0.22, 0.55)
GOAL_COLOR = Rgba(0.1, 0.75, 0.25, 0.7)
BODY_COLOR = Rgba(0.15, 0.35, 0.95, 1.0)
REACHABLE_SET_COLOR = Rgba(1.0, 0.72, 0.1, 0.45)
TRAIL_COLOR = Rgba(1.0, 0.72, 0.1, 0.18)
PLAN_COLOR = Rgba(0.95, 0.45, 0.05, 1.0)
ROUTE_COLOR = Rgba(0.55, 0.1, 0.7, 1.0)
REGION_COLOR = Rgba(0.45, 0.3, 0.9, 0.12)
PATH_COLOR = Rgba(0.1, 0.1, 0.35, 1.0)
ARENA_COLOR = Rgba(0.3, 0.3, 0.3, 1.0)
POINT_CLOUD_COLOR = Rgba(0.1, 0.1, 0.1, 1.0)

ROOT = "/nerfreach"


def polytope_shape(polytope: Polytope):
    """Returns a Drake ``Convex`` shape of a 3-D polytope (the hull of its vertices)."""
    return VPolytope(np.asarray(polytope.vertices, dtype=float).T).ToShapeConvex()


def point_cloud_of(points: np.ndarray) -> PointCloud:
    """Returns a Drake ``PointCloud`` holding the ``(N, 3)`` points."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    cloud = PointCloud(points.shape[0], Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = points.T
    return cloud


class NavigationVisualizer(LeafSystem):
    """Draws obstacles, goal, robot body, plan, reachable set at T and the executed path.

    .. pydrake_system::

        name: NavigationVisualizer
        input_ports:
        - state
        - body
        - goal
        - obstacles
        - plan
        - reachable_set
        - body_point_cloud (optional)
        - goal_point_cloud (optional)
        - route (optional)
        - corridor (optional)

    ``state`` is ``[p; v]``; ``body`` the robot body S in the robot frame R (drawn at
    ``p_WR = p``); ``goal`` a polytope and ``obstacles`` a list of polytopes in W; ``plan`` a
    :class:`~nerfreach.planning.Plan` (or None before the first tick); ``reachable_set`` the
    robot's reachable positions at the lookahead, a Polytope in W. The point-cloud ports take
    ``(N, 3)`` arrays (in R for the body, in W for the goal) and may stay unconnected.
    ``route`` takes a :class:`~nerfreach.planning.paths.route.Route` (anything with ``waypoints``,
    ``(K, 3)``) and ``corridor`` a :class:`~nerfreach.planning.paths.corridor.Corridor` (anything
    with ``regions``, polytopes in W); either may be None or unconnected.

    Args:
        meshcat: the Meshcat instance to draw into.
        arena: the arena polytope (drawn as its edges), or None.
        publish_period: seconds between drawings of the moving items.
        recording: when true, draws one object per tick and animates visibility (see the
            module docstring); use with ``meshcat.StartRecording()``.
        trail_period: seconds between reachable sets kept visible in the recording (0: none).
        point_size: the size of drawn point-cloud points (m).
    """

    def __init__(
        self,
        meshcat: Meshcat,
        arena: Polytope | None = None,
        publish_period: float = 0.1,
        recording: bool = True,
        trail_period: float = 1.0,
        point_size: float = 0.01,
    ) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._arena = arena
        self._publish_period = float(publish_period)
        self._recording = bool(recording)
        self._trail_every = (
            max(1, int(round(trail_period / self._publish_period))) if trail_period > 0 else 0
        )
        self._point_size = float(point_size)
        self._state_port = self.DeclareVectorInputPort("state", 6)
        self._body_port = self.DeclareAbstractInputPort("body", AbstractValue.Make(_empty()))
        self._goal_port = self.DeclareAbstractInputPort("goal", AbstractValue.Make(_empty()))
        self._obstacles_port = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make([]))
        self._plan_port = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self._reachable_set_port = self.DeclareAbstractInputPort(
            "reachable_set", AbstractValue.Make(_empty())
        )
        self._body_point_cloud_port = self.DeclareAbstractInputPort(
            "body_point_cloud", AbstractValue.Make(np.zeros((0, 3)))
        )
        self._goal_point_cloud_port = self.DeclareAbstractInputPort(
            "goal_point_cloud", AbstractValue.Make(np.zeros((0, 3)))
        )
        self._route_port = self.DeclareAbstractInputPort("route", AbstractValue.Make(None))
        self._corridor_port = self.DeclareAbstractInputPort("corridor", AbstractValue.Make(None))
        self.DeclareInitializationPublishEvent(self.DrawScene)
        self.DeclarePeriodicPublishEvent(self._publish_period, 0.0, self.DrawMotion)
        # What has been drawn into Meshcat (the drawing, not the system's state).
        self._previous_position: np.ndarray | None = None
        self._transient_paths: list[str] = []
        self._drawn_route = None
        self._drawn_corridor = None
        self._corridor_version = 0

    # Port accessors, in the style of Drake's systems.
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

    def get_plan_input_port(self):
        """Returns the input port ``plan``."""
        return self._plan_port

    def get_reachable_set_input_port(self):
        """Returns the input port ``reachable_set``."""
        return self._reachable_set_port

    def get_body_point_cloud_input_port(self):
        """Returns the optional input port ``body_point_cloud``."""
        return self._body_point_cloud_port

    def get_goal_point_cloud_input_port(self):
        """Returns the optional input port ``goal_point_cloud``."""
        return self._goal_point_cloud_port

    def get_route_input_port(self):
        """Returns the optional input port ``route``."""
        return self._route_port

    def get_corridor_input_port(self):
        """Returns the optional input port ``corridor``."""
        return self._corridor_port

    def DrawScene(self, context: Context) -> EventStatus:
        """Draws what does not move: arena, obstacles, goal, the body shape, point clouds."""
        meshcat = self._meshcat
        meshcat.Delete(ROOT)
        self._previous_position = None
        self._transient_paths = []
        self._drawn_route = None
        self._drawn_corridor = None
        self._corridor_version = 0
        if self._arena is not None:
            vertices = np.asarray(self._arena.vertices, dtype=float)
            edges = self._arena.edges()
            starts, ends = vertices[edges[:, 0]].T, vertices[edges[:, 1]].T
            meshcat.SetLineSegments(f"{ROOT}/arena", starts, ends, 1.0, ARENA_COLOR)
            lower = self._arena.vertices.min(axis=0)
            upper = self._arena.vertices.max(axis=0)
            center = 0.5 * (lower + upper)
            extent = float(np.max(upper - lower))
            meshcat.SetCameraPose(center + extent * np.array([-0.75, -1.05, 0.65]), center)
        for index, obstacle in enumerate(self._obstacles_port.Eval(context)):
            meshcat.SetObject(f"{ROOT}/obstacles/{index}", polytope_shape(obstacle), OBSTACLE_COLOR)
        meshcat.SetObject(
            f"{ROOT}/goal/hull", polytope_shape(self._goal_port.Eval(context)), GOAL_COLOR
        )
        meshcat.SetObject(
            f"{ROOT}/robot/body", polytope_shape(self._body_port.Eval(context)), BODY_COLOR
        )
        for port, path in (
            (self._goal_point_cloud_port, f"{ROOT}/goal/point_cloud"),
            (self._body_point_cloud_port, f"{ROOT}/robot/point_cloud"),
        ):
            if port.HasValue(context):
                points = np.asarray(port.Eval(context))
                if points.size:
                    meshcat.SetObject(
                        path, point_cloud_of(points), self._point_size, POINT_CLOUD_COLOR
                    )
        return EventStatus.Succeeded()

    def DrawMotion(self, context: Context) -> EventStatus:
        """Draws the robot at its position, the plan, the reachable set and the path so far."""
        meshcat = self._meshcat
        time = context.get_time()
        tick = int(round(time / self._publish_period))
        p_WR = np.asarray(self._state_port.Eval(context))[:3]
        meshcat.SetTransform(f"{ROOT}/robot", RigidTransform(p_WR), time)
        plan = self._plan_port.Eval(context)
        reachable_set = self._reachable_set_port.Eval(context)
        self._draw_corridor(context, time)
        if self._recording:
            self._draw_recorded(tick, time, p_WR, plan, reachable_set)
        else:
            if plan is not None:
                meshcat.SetLine(
                    f"{ROOT}/plan", np.asarray(plan.positions, float).T, 2.0, PLAN_COLOR
                )
            meshcat.SetObject(
                f"{ROOT}/reachable_set", polytope_shape(reachable_set), REACHABLE_SET_COLOR
            )
            if self._previous_position is not None:
                meshcat.SetLine(
                    f"{ROOT}/path/{tick}",
                    np.column_stack([self._previous_position, p_WR]),
                    2.0,
                    PATH_COLOR,
                )
        self._previous_position = p_WR.copy()
        return EventStatus.Succeeded()

    def _draw_corridor(self, context: Context, time: float) -> None:
        """Draws the route and the corridor's regions when either differs from the drawn one.

        Live: redrawn in place. Recording: each new version is its own set of objects, shown
        from ``time`` on, and the previous version is hidden then.
        """
        route = self._route_port.Eval(context) if self._route_port.HasValue(context) else None
        corridor = (
            self._corridor_port.Eval(context) if self._corridor_port.HasValue(context) else None
        )
        if route is self._drawn_route and corridor is self._drawn_corridor:
            return
        meshcat = self._meshcat
        if self._recording:
            if self._corridor_version > 0:
                meshcat.SetProperty(
                    f"{ROOT}/corridor/{self._corridor_version - 1}", "visible", False, time
                )
            prefix = f"{ROOT}/corridor/{self._corridor_version}"
        else:
            meshcat.Delete(f"{ROOT}/corridor")
            prefix = f"{ROOT}/corridor"
        self._corridor_version += 1
        waypoints = np.zeros((0, 3)) if route is None else np.asarray(route.waypoints, dtype=float)
        if len(waypoints) >= 2:
            meshcat.SetLine(f"{prefix}/route", waypoints.T, 3.0, ROUTE_COLOR)
        regions = () if corridor is None else tuple(corridor.regions)
        for index, region in enumerate(regions):
            meshcat.SetObject(f"{prefix}/regions/{index}", polytope_shape(region), REGION_COLOR)
        if self._recording and (len(waypoints) >= 2 or regions):
            if time > 0:
                meshcat.SetProperty(prefix, "visible", False, 0.0)
            meshcat.SetProperty(prefix, "visible", True, time)
        self._drawn_route = route
        self._drawn_corridor = corridor

    def _draw_recorded(
        self, tick: int, time: float, p_WR: np.ndarray, plan, reachable_set: Polytope
    ) -> None:
        meshcat = self._meshcat
        items = []
        if plan is not None:
            path = f"{ROOT}/plan/{tick}"
            meshcat.SetLine(path, np.asarray(plan.positions, float).T, 2.0, PLAN_COLOR)
            items.append((path, True))
        path = f"{ROOT}/reachable_set/{tick}"
        meshcat.SetObject(path, polytope_shape(reachable_set), REACHABLE_SET_COLOR)
        items.append((path, True))
        if self._trail_every and tick % self._trail_every == 0:
            trail = f"{ROOT}/reachable_set_trail/{tick}"
            meshcat.SetObject(trail, polytope_shape(reachable_set), TRAIL_COLOR)
            items.append((trail, False))
        if self._previous_position is not None:
            path = f"{ROOT}/path/{tick}"
            meshcat.SetLine(path, np.column_stack([self._previous_position, p_WR]), 2.0, PATH_COLOR)
            items.append((path, False))
        for path, _ in items:
            if time > 0:
                meshcat.SetProperty(path, "visible", False, 0.0)
            meshcat.SetProperty(path, "visible", True, time)
        for path in self._transient_paths:
            meshcat.SetProperty(path, "visible", False, time)
        self._transient_paths = [path for path, transient in items if transient]


def _empty() -> Polytope | None:
    """The model value of a polytope port before it is connected (any Python object)."""
    return None
