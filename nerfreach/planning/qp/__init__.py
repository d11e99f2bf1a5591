"""The MPC's quadratic program in condensed form and the solvers that can answer it.

* ``condensed``: the states eliminated (DESIGN §6), so the inputs and the goal and terminal
  error points are the only variables; prediction matrices built once per (N, h).
* ``backends``: the ``QpBackend`` protocol, ``min 0.5 x'Hx + f'x  s.t.  lower <= A x <= upper,
  lb <= x <= ub``, answered by DAQP, PIQP, OSQP, Drake's solvers or CVXPY (``make_backend``).
* ``cvxpy_fair``: the CVXPY baseline built once with ``cp.Parameter`` (DPP), not a new
  problem per tick.
"""

from nerfreach.planning.qp.backends import (
    BACKEND_NAMES,
    QpBackend,
    QpResult,
    QpStatus,
    make_backend,
)
from nerfreach.planning.qp.condensed import (
    CondensedCost,
    CondensedMpcQp,
    CondensedQp,
    PositionRows,
    Prediction,
    prediction_matrices,
)

__all__ = [
    "BACKEND_NAMES",
    "CondensedCost",
    "CondensedMpcQp",
    "CondensedQp",
    "PositionRows",
    "Prediction",
    "QpBackend",
    "QpResult",
    "QpStatus",
    "make_backend",
    "prediction_matrices",
]
