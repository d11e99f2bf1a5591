"""nerfreach.planning: the reachable-set MPC (pure: matrices in, plan out), laid out by concern.

* ``settings``: ``MpcSettings`` (pure data, with presets).
* ``mpc``: the MPC, ``MpcProblem``, one loop over a separation strategy (``mpc.strategy``:
  ``FacetSeparation`` of mode "facets", ``CorridorSeparation`` of mode "corridor", and the
  extension point for further rows), its rows (``constraints``, ``separation``,
  ``region_rows``), the dynamics (``rollout``) and the ``Plan`` it returns.
* ``qp``: the QP and its solvers (the program and its OSQP workspace; the condensed QP and
  the ``QpBackend`` protocol over DAQP, PIQP, OSQP, Drake and CVXPY).
* ``safety``: the exact check of every answer (``plan_check``), the fallback and the bounded
  hold (``fallback``, ``hold``, ``hold_guarantee``), the certificate of corridor regions
  (``region_certificate``) and the independent clearance check of an executed trajectory
  (``verification``).
* ``paths``: the grid route (``grid``, ``route``), the corridor of Iris regions along it
  (``corridor``), the optional global guide (``guide``, ``guide_tracker``) and the GCS
  open-loop baseline (``gcs_open_loop``).
"""

from nerfreach.planning.mpc.plan import Plan
from nerfreach.planning.mpc.problem import MpcProblem, default_error_sets
from nerfreach.planning.mpc.region_rows import RegionRows
from nerfreach.planning.mpc.rollout import rollout
from nerfreach.planning.mpc.separation import (
    InflatedObstacles,
    SeparatingFacets,
    chord_margins,
    inflate_obstacles,
    select_separating_facets,
)
from nerfreach.planning.mpc.strategy import Separation, SeparationRecord
from nerfreach.planning.paths.corridor import (
    Corridor,
    CorridorSettings,
    build_corridor,
    plan_corridor,
    should_replan,
)
from nerfreach.planning.paths.guide import GlobalGuide, GuideSettings
from nerfreach.planning.paths.route import Route, RouteSettings, plan_route
from nerfreach.planning.qp.osqp_workspace import QpAnswer
from nerfreach.planning.qp.program import MpcProgram
from nerfreach.planning.qp.program_solvers import QpMatrices
from nerfreach.planning.safety.hold import (
    HoldEnvelope,
    hold_envelope,
    hold_input,
    hold_spectral_radius,
)
from nerfreach.planning.settings import MPC_MODES, MPC_PRESETS, SOLVER_BACKENDS, MpcSettings

__all__ = [
    "MPC_MODES",
    "MPC_PRESETS",
    "SOLVER_BACKENDS",
    "Corridor",
    "CorridorSettings",
    "GlobalGuide",
    "GuideSettings",
    "HoldEnvelope",
    "InflatedObstacles",
    "MpcProblem",
    "MpcProgram",
    "MpcSettings",
    "Plan",
    "QpAnswer",
    "QpMatrices",
    "RegionRows",
    "Route",
    "RouteSettings",
    "SeparatingFacets",
    "Separation",
    "SeparationRecord",
    "build_corridor",
    "chord_margins",
    "default_error_sets",
    "hold_envelope",
    "hold_input",
    "hold_spectral_radius",
    "inflate_obstacles",
    "plan_corridor",
    "plan_route",
    "rollout",
    "select_separating_facets",
    "should_replan",
]
