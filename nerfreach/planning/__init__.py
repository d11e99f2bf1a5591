"""nerfreach.planning: the reachable-set MPC (pure: matrices in, plan out).

``settings`` holds ``MpcSettings`` (with presets) and ``Plan``; ``MpcProblem`` (``mpc``) is
the MPC's facade. Its parts: ``rollout`` (exact ZOH dynamics), ``constraints`` (arena and
obstacle rows with tubes and culling), ``separation`` (the per-tick choice of separating
facets), ``program`` (the QP as a MathematicalProgram, built once, with its backends; the
persistent workspace of ``osqp_workspace``), ``plan_check`` (the exact check of every
answer), ``fallback`` and ``hold`` (the safe fallback: the last verified plan shifted, then
the bounded position hold, ``hold_envelope``). ``guide`` is the optional global guide (Iris
regions and a GCS path whose carrot the MPC can track, ``GlobalGuide``); ``verification``
is the independent clearance check of an executed trajectory.
"""

from nerfreach.planning.guide import GlobalGuide, GuideSettings
from nerfreach.planning.hold import HoldEnvelope, hold_envelope, hold_input, hold_spectral_radius
from nerfreach.planning.mpc import MpcProblem, default_error_sets
from nerfreach.planning.osqp_workspace import QpAnswer
from nerfreach.planning.program import MpcProgram, QpMatrices
from nerfreach.planning.rollout import rollout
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
    "SeparatingFacets",
    "chord_margins",
    "default_error_sets",
    "hold_envelope",
    "hold_input",
    "hold_spectral_radius",
    "inflate_obstacles",
    "rollout",
    "select_separating_facets",
]
