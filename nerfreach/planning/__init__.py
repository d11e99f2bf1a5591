"""nerfreach.planning: the reachable-set MPC (pure: matrices in, plan out).

``settings`` holds ``MpcSettings`` (with presets) and ``Plan``; ``MpcProblem`` (``mpc``)
builds its Drake MathematicalProgram once and updates it in place each tick, solved by the
persistent workspace of ``osqp_workspace`` or by Drake's OsqpSolver; ``separation`` holds the
per-tick choice of separating facets; ``hold`` bounds the position hold that follows a
verified plan once fallbacks outlast it (``hold_envelope``); ``guide`` the optional global
guide (Iris regions and a GCS path whose carrot the MPC can track, ``GlobalGuide``);
``verification`` is the independent clearance check of an executed trajectory.
"""

from nerfreach.planning.guide import GlobalGuide, GuideSettings
from nerfreach.planning.hold import HoldEnvelope, hold_envelope, hold_input, hold_spectral_radius
from nerfreach.planning.mpc import MpcProblem, rollout
from nerfreach.planning.separation import (
    InflatedObstacles,
    SeparatingFacets,
    chord_margins,
    inflate_obstacles,
    select_separating_facets,
)
from nerfreach.planning.settings import MPC_PRESETS, MpcSettings, Plan

__all__ = [
    "MPC_PRESETS",
    "GlobalGuide",
    "GuideSettings",
    "HoldEnvelope",
    "InflatedObstacles",
    "MpcProblem",
    "MpcSettings",
    "Plan",
    "SeparatingFacets",
    "chord_margins",
    "hold_envelope",
    "hold_input",
    "hold_spectral_radius",
    "inflate_obstacles",
    "rollout",
    "select_separating_facets",
]
