"""nerfreach.planning: the reachable-set MPC (pure: matrices in, plan out).

``settings`` holds ``MpcSettings`` (with presets) and ``Plan``; ``MpcProblem`` (``mpc``) is
the MPC's facade. Its parts: ``rollout`` (exact ZOH dynamics), ``constraints`` (arena and
obstacle rows with tubes and culling), ``separation`` (the per-tick choice of separating
facets), ``program`` (the QP as a MathematicalProgram, built once, with its backends; the
persistent workspace of ``osqp_workspace``), ``plan_check`` (the exact check of every
answer), ``fallback`` and ``hold`` (the safe fallback: the last verified plan shifted, then
the bounded position hold, ``hold_envelope``). ``guide`` is the optional global guide (Iris
regions and a GCS path whose carrot the MPC can track, ``GlobalGuide``); ``route`` (a grid
search in C-space, ``plan_route``) and ``corridor`` (Iris regions along it, ``plan_corridor``)
feed mode "corridor" of the MPC (``MpcProblem.set_corridor``; its rows: ``region_rows``).
``verification`` is the independent clearance check of an executed trajectory.
"""

from nerfreach.planning.corridor import (
    Corridor,
    CorridorSettings,
    build_corridor,
    plan_corridor,
    should_replan,
)
from nerfreach.planning.guide import GlobalGuide, GuideSettings
from nerfreach.planning.hold import HoldEnvelope, hold_envelope, hold_input, hold_spectral_radius
from nerfreach.planning.mpc import MpcProblem, default_error_sets
from nerfreach.planning.osqp_workspace import QpAnswer
from nerfreach.planning.program import MpcProgram, QpMatrices
from nerfreach.planning.region_rows import RegionRows
from nerfreach.planning.rollout import rollout
from nerfreach.planning.route import Route, RouteSettings, plan_route
from nerfreach.planning.separation import (
    InflatedObstacles,
    SeparatingFacets,
    chord_margins,
    inflate_obstacles,
    select_separating_facets,
)
from nerfreach.planning.settings import MPC_MODES, MPC_PRESETS, SOLVER_BACKENDS, MpcSettings, Plan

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
