"""Drake LeafSystems of the navigation diagram: thin adapters over the pure cores.

- :func:`make_double_integrator_plant` and :class:`BoxNoiseSource`: the plant and the
  seeded errors inside a box (actuation error W, measurement error E0).
- :class:`AdversarialActuationError`, :class:`AdversarialEstimationError`: the worst
  corners of W and E0 against the nearest obstacle (``dynamics.errors: adversarial``).
- :class:`NerfGeometrySource`: one object (body, obstacle, goal) as a polytope with a role;
  :class:`GeometrySetSource`: many objects of one role (the obstacles) as one list.
- :class:`ReachableSetEstimator`: error sets E(t_k) and the robot's reachable set R(T).
- :class:`CorridorPlanner`: the route and the safe corridor (mode ``corridor``).
- :class:`MpcController`: the reachable-set MPC at the control period (a zero-order hold).
- :class:`NavigationVisualizer`: Meshcat drawing, live and recorded.
"""

from nerfreach.systems.adversarial_errors import (
    AdversarialActuationError,
    AdversarialEstimationError,
)
from nerfreach.systems.corridor_planner import CorridorPlanner, CorridorPlannerState, PlanningEvent
from nerfreach.systems.geometry_source import (
    ROLES,
    GeometrySetSource,
    NerfGeometrySource,
    read_point_cloud,
)
from nerfreach.systems.mpc_controller import ControllerStatistics, MpcController
from nerfreach.systems.plant import BoxNoiseSource, make_double_integrator_plant
from nerfreach.systems.reachable_set_estimator import ReachableSetEstimator
from nerfreach.systems.visualizer import NavigationVisualizer, point_cloud_of, polytope_shape

__all__ = [
    "ROLES",
    "AdversarialActuationError",
    "AdversarialEstimationError",
    "BoxNoiseSource",
    "ControllerStatistics",
    "CorridorPlanner",
    "CorridorPlannerState",
    "GeometrySetSource",
    "MpcController",
    "NavigationVisualizer",
    "NerfGeometrySource",
    "PlanningEvent",
    "ReachableSetEstimator",
    "make_double_integrator_plant",
    "point_cloud_of",
    "polytope_shape",
    "read_point_cloud",
]
