"""The rows and costs of the MPC's MathematicalProgram (``nerfreach.planning.qp.program``):
the dynamics, the initial state, input, speed and rest bounds, the arena, goal and terminal
error rows, the separation block with its fixed pattern, and the goal, target, effort,
regularization and damping costs. Built once per program; the returned bindings are what a
tick updates.

Target tracking (``target_tracking=True``): ``set_target(r)`` makes the goal terms pull toward
the point ``r`` instead, ``goal_weight ||p_N − r||² + running_goal_weight Σ_k ||p_k − r||²``
(y and e then only keep to their sets). The program holds both sets of cost terms; a switch
sets their coefficients (``UpdateCoefficients``; for the workspace P's values at a mode
switch, q each tracking tick).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram

from nerfreach.planning.qp.osqp_workspace import SEPARATION_BLOCK, RowBlock
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "ProgramBindings",
    "ProgramInputs",
    "add_rows_and_costs",
    "set_target_terms",
    "terminal_terms",
    "workspace_objective",
    "write_program_tick",
]


@dataclass(frozen=True)
class ProgramInputs:
    """The data a program is built from (see ``MpcProgram``'s arguments)."""

    settings: MpcSettings
    variables: tuple[Any, Any, Any, Any, Any]
    """The decision variables (p, v, u, y, e)."""
    arena_normals: np.ndarray
    arena_limits: np.ndarray
    goal_normals: np.ndarray
    goal_b: np.ndarray
    goal_center: np.ndarray
    error_directions: np.ndarray
    error_support: np.ndarray
    num_separation: int
    pattern: tuple[np.ndarray, np.ndarray]
    target_tracking: bool
    arena_in_qp: bool


@dataclass
class ProgramBindings:
    """The bindings (and fixed data) that ticks update."""

    blocks: tuple[RowBlock, ...] = ()
    initial_binding: Any = None
    arena_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    arena_binding: Any = None
    goal_binding: Any = None
    separation_binding: Any = None
    separation_perm: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    separation_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    separation_indptr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    terminal_binding: Any = None
    goal_costs: list[tuple[Any, np.ndarray]] = field(default_factory=list)
    target_binding: Any = None
    target_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    regularization_binding: Any = None
    goal_center: np.ndarray = field(default_factory=lambda: np.zeros(3))


def add_rows_and_costs(prog: MathematicalProgram, inputs: ProgramInputs) -> ProgramBindings:
    """Adds the QP's rows and costs (DESIGN §6; ``nerfreach.planning.qp.program``) to ``prog``,
    whose variables are ``inputs.variables``; returns the bindings that ticks update."""
    s = inputs.settings
    N, h, R = s.horizon, s.time_step, inputs.num_separation
    tight = s.constraint_tightening
    p, v, u, y, e = inputs.variables
    num_p = 3 * (N + 1)
    out = ProgramBindings(goal_center=np.asarray(inputs.goal_center, dtype=float))
    # Dynamics (exact ZOH), one sparse equality over [p, v, u].
    rows, cols, vals = [], [], []
    r = 0
    for k in range(N):
        for d in range(3):
            pk, pk1 = 3 * k + d, 3 * (k + 1) + d
            vk, vk1 = num_p + 3 * k + d, num_p + 3 * (k + 1) + d
            uk = 2 * num_p + 3 * k + d
            rows += [r] * 4
            cols += [pk1, pk, vk, uk]
            vals += [1.0, -1.0, -h, -0.5 * h * h]
            r += 1
            rows += [r] * 3
            cols += [vk1, vk, uk]
            vals += [1.0, -1.0, -h]
            r += 1
    dynamics = sp.csc_matrix((vals, (rows, cols)), shape=(6 * N, 2 * num_p + 3 * N))
    dyn_vars = np.concatenate([p.ravel(), v.ravel(), u.ravel()])
    blocks = [
        RowBlock(
            "dynamics",
            prog.AddLinearEqualityConstraint(dynamics, np.zeros(6 * N), dyn_vars),
            ((N, 6), 0),
        )
    ]

    # Initial state: bounds updated every tick.
    out.initial_binding = prog.AddBoundingBoxConstraint(
        np.zeros(6), np.zeros(6), np.concatenate([p[0], v[0]])
    )
    blocks.append(RowBlock("initial", out.initial_binding))
    u_nom = max(s.nominal_acceleration - tight, 0.5 * s.nominal_acceleration)
    blocks.append(
        RowBlock("inputs", prog.AddBoundingBoxConstraint(-u_nom, u_nom, u.ravel()), ((N, 3), 0))
    )
    if N >= 2:
        # Twice the tightening: the exact rollout of the inputs accumulates the solver's
        # dynamics residuals along the horizon, so answers at full speed otherwise miss
        # the check's speed bound by a few mm/s and need the refinement.
        v_lim = max(s.max_speed - 2.0 * tight, 0.0)
        binding = prog.AddBoundingBoxConstraint(-v_lim, v_lim, v[1:N].ravel())
        blocks.append(RowBlock("speeds", binding, ((N - 1, 3), 0)))
    blocks.append(RowBlock("rest", prog.AddBoundingBoxConstraint(0.0, 0.0, v[N])))

    # Arena rows on every p_k (mode "corridor": implied by the region rows, see
    # ``arena_in_qp``).
    upper = (inputs.arena_limits - tight).ravel()
    out.arena_upper = upper
    out.arena_binding = None
    if inputs.arena_in_qp:
        arena_rows = sp.kron(sp.identity(N + 1), sp.csr_matrix(inputs.arena_normals)).tocsc()
        out.arena_binding = prog.AddLinearConstraint(
            arena_rows, np.full(upper.shape, -np.inf), upper, p.ravel()
        )
        layout = ((N + 1, len(inputs.arena_normals)), 0)
        blocks.append(RowBlock("arena", out.arena_binding, layout))

    # Goal point and terminal error point.
    out.goal_binding = prog.AddLinearConstraint(
        inputs.goal_normals, np.full(len(inputs.goal_b), -np.inf), inputs.goal_b, y
    )
    blocks.append(RowBlock("goal", out.goal_binding))
    binding = prog.AddLinearConstraint(
        inputs.error_directions,
        np.full(len(inputs.error_support), -np.inf),
        inputs.error_support,
        e,
    )
    blocks.append(RowBlock("terminal_error", binding))

    # Separation rows: coefficients and lower bounds set each tick.
    out.separation_binding = None
    if R:
        pattern_rows, pattern_cols = inputs.pattern
        marker = sp.coo_matrix(
            (np.arange(1, len(pattern_rows) + 1, dtype=float), (pattern_rows, pattern_cols)),
            shape=(2 * N * R, num_p),
        ).tocsc()
        out.separation_perm = marker.data.astype(int) - 1
        out.separation_indices = marker.indices.copy()
        out.separation_indptr = marker.indptr.copy()
        A0 = sp.csc_matrix(
            (np.zeros(len(pattern_rows)), out.separation_indices, out.separation_indptr),
            shape=(2 * N * R, num_p),
        )
        out.separation_binding = prog.AddLinearConstraint(
            A0, np.full(2 * N * R, -np.inf), np.full(2 * N * R, np.inf), p.ravel()
        )
        blocks.append(RowBlock(SEPARATION_BLOCK, out.separation_binding, ((R, N, 2), 1)))

    # Costs.
    eye = np.eye(3)
    goal_costs = []  # (binding, Q): the goal terms, zeroed while a target is tracked
    out.terminal_binding = None
    if s.goal_weight > 0:
        # ||p_N − c_G||² over p_N (``MpcSettings.goal_weight``); its linear term follows
        # the tick's centring (``_terminal_linear``).
        Q = 2 * s.goal_weight * eye
        constant = s.goal_weight * float(inputs.goal_center @ inputs.goal_center)
        binding = prog.AddQuadraticCost(Q, -Q @ inputs.goal_center, constant, p[N], True)
        out.terminal_binding = binding
        goal_costs.append((binding, Q))
    if s.running_goal_weight > 0:
        Rm = np.hstack([eye, -eye])
        Q = 2 * s.running_goal_weight * Rm.T @ Rm
        for k in range(1, N + 1):
            binding = prog.AddQuadraticCost(Q, np.zeros(6), np.concatenate([p[k], y]), True)
            goal_costs.append((binding, Q))
    out.goal_costs = goal_costs
    out.target_binding = None
    if inputs.target_tracking:
        # Σ_k w_k ||p_k − r||² over p_1..p_N (w_k: running weight, plus the terminal one at
        # N), zero until a target is given. Its Hessian lies on diagonal entries that the
        # goal terms already fill, so the workspace's P keeps its pattern.
        weights = np.full(N, s.running_goal_weight)
        weights[-1] += s.goal_weight
        out.target_weights = weights
        out.target_binding = prog.AddQuadraticCost(
            np.zeros((3 * N, 3 * N)), np.zeros(3 * N), p[1:].ravel(), True
        )
    if s.input_weight > 0:
        prog.AddQuadraticCost(2 * s.input_weight * np.eye(3 * N), np.zeros(3 * N), u.ravel(), True)
    out.regularization_binding = None
    if s.regularization_weight > 0:
        weight = 2 * s.regularization_weight
        prog.AddQuadraticCost(weight * eye, np.zeros(3), e, True)
        out.regularization_binding = prog.AddQuadraticCost(
            weight * eye, -weight * inputs.goal_center, y, True
        )
    if s.velocity_weight > 0:
        prog.AddQuadraticCost(
            2 * s.velocity_weight * np.eye(3 * N), np.zeros(3 * N), v[1:].ravel(), True
        )
    out.blocks = tuple(blocks)
    return out


def terminal_terms(
    goal_weight: float, goal_center: np.ndarray, center: np.ndarray
) -> tuple[np.ndarray, float]:
    """The linear coefficients and the constant of ``goal_weight ||p̃_N − (c_G − c)||²`` at the
    program's centre c."""
    offset = goal_center - center
    return -2 * goal_weight * offset, goal_weight * float(offset @ offset)


def set_target_terms(
    parts: ProgramBindings,
    horizon: int,
    terminal: tuple[np.ndarray, float],
    target: np.ndarray | None,
) -> None:
    """Sets the goal and target terms' coefficients in the program (``target=None``: the
    goal terms as built, with the terminal term's ``terminal`` linear part and constant at
    the centre; the target terms zero)."""
    scale = 1.0 if target is None else 0.0
    for binding, Q in parts.goal_costs:
        is_terminal = binding is parts.terminal_binding
        linear, constant = terminal if is_terminal else (np.zeros(len(Q)), 0.0)
        binding.evaluator().UpdateCoefficients(scale * Q, scale * linear, scale * constant, True)
    if parts.target_binding is not None:
        N = horizon
        if target is None:
            Q, b, c = np.zeros((3 * N, 3 * N)), np.zeros(3 * N), 0.0
        else:
            weights = parts.target_weights
            Q = np.diag(np.repeat(2.0 * weights, 3))
            b = (-2.0 * weights[:, None] * target[None, :]).ravel()
            c = float(weights.sum() * (target @ target))
        parts.target_binding.evaluator().UpdateCoefficients(Q, b, c, True)


def write_program_tick(
    parts: ProgramBindings,
    settings: MpcSettings,
    goal_rows: tuple[np.ndarray, np.ndarray],
    separation: tuple[np.ndarray, np.ndarray] | None,
    bounds: tuple[np.ndarray, np.ndarray],
    center: np.ndarray,
) -> None:
    """Writes a tick's separation rows (``(coefficients, lower)`` in the pattern's order,
    lower bounds centred; None: no block), the initial state and centred arena bounds
    (``bounds``), the centred goal bounds and the regularization's linear term into the
    program."""
    N = settings.horizon
    if separation is not None:
        coefficients, lower = separation
        assert parts.separation_binding is not None
        A = sp.csc_matrix(
            (
                coefficients[parts.separation_perm],
                parts.separation_indices,
                parts.separation_indptr,
            ),
            shape=(len(lower), 3 * (N + 1)),
        )
        parts.separation_binding.evaluator().UpdateCoefficients(
            A, lower, np.full(len(lower), np.inf)
        )
    initial, arena_upper = bounds
    parts.initial_binding.evaluator().set_bounds(initial, initial)
    if parts.arena_binding is not None:
        parts.arena_binding.evaluator().UpdateUpperBound(arena_upper)
    goal_A, goal_b = goal_rows
    parts.goal_binding.evaluator().UpdateUpperBound(goal_b - goal_A @ center)
    if parts.regularization_binding is not None:
        weight = 2 * settings.regularization_weight
        parts.regularization_binding.evaluator().UpdateCoefficients(
            weight * np.eye(3), -weight * (parts.goal_center - center), 0.0, True
        )


def workspace_objective(
    objective: tuple[Any, np.ndarray, float],
    settings: MpcSettings,
    slices: dict[str, np.ndarray],
    goal_center: np.ndarray,
    center: np.ndarray,
    target: np.ndarray | None,
    target_weights: np.ndarray,
) -> tuple[Any, np.ndarray, float]:
    """``(P, q, constant)`` of the tick for the persistent workspace: the goal or the target
    ``objective`` (read from the program at c = 0) with the linear terms of the centre c
    (regularization, the terminal term) and of the target ``r − c``."""
    P, q, constant = objective
    q = q.copy()
    if settings.regularization_weight > 0:
        q[slices["y"]] += 2 * settings.regularization_weight * center
    if target is None:  # the terminal term's linear part and constant at c (built at c = 0)
        weight = settings.goal_weight
        q[slices["p"][3 * settings.horizon :]] += 2 * weight * center
        offset = goal_center - center
        constant += weight * float(offset @ offset - goal_center @ goal_center)
    else:
        relative = target - center
        q[slices["p"][3:]] += (-2.0 * target_weights[:, None] * relative[None, :]).ravel()
        constant = constant + float(target_weights.sum() * (relative @ relative))
    return P, q, constant
