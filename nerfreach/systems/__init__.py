"""Drake LeafSystems of the navigation diagram: thin adapters over the pure cores.

- :func:`make_double_integrator_plant` and :class:`ActuationErrorSource`: the plant.
- :class:`NerfGeometrySource`: one object (body, obstacle, goal) as a polytope with a role.
- :class:`ReachableSetEstimator`: error sets E(t_k) and the robot's reachable set R(T).
- :class:`MpcController`: the reachable-set MPC at the control period (a zero-order hold).
- :class:`NavigationVisualizer`: Meshcat drawing, live and recorded.
"""

from nerfreach.systems.geometry_source import ROLES, NerfGeometrySource, read_point_cloud
from nerfreach.systems.mpc_controller import ControllerStatistics, MpcController
from nerfreach.systems.plant import ActuationErrorSource, make_double_integrator_plant
from nerfreach.systems.reachable_set_estimator import ReachableSetEstimator
from nerfreach.systems.visualizer import NavigationVisualizer, point_cloud_of, polytope_shape

__all__ = [
    "ROLES",
    "ActuationErrorSource",
    "ControllerStatistics",
    "MpcController",
    "NavigationVisualizer",
    "NerfGeometrySource",
    "ReachableSetEstimator",
    "make_double_integrator_plant",
    "point_cloud_of",
    "polytope_shape",
    "read_point_cloud",
]
