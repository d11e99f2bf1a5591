"""Reachable-set model predictive control for a translating robot among polytopes (DESIGN §6).

The problem is pure (matrices in, plan out) and is built once as a Drake
``MathematicalProgram`` solved by OSQP; every tick only updates coefficients and bounds in
place, warm-started from the shifted previous plan.

Solver backends (``MpcSettings.solver_backend``): the program is the single definition of
the QP. The default ``"osqp"`` backend reads P, q, A, l, u once from the program's bindings
into one persistent ``osqp.OSQP`` workspace (set up at the first tick); each tick writes the
obstacle rows' coefficients into the preallocated CSC data array (one indexed assignment;
``update(Ax=..., Ax_idx=...)`` only when a facet changed), the initial-state and obstacle
bounds (``update(l=..., u=...)``), and warm-starts from the shifted previous primal (the
shifted plan) and dual solution (duals of step-indexed rows moved along the horizon;
obstacle rows keep theirs only where the same facet is imposed again). The program itself is
brought up to date lazily (``MpcProblem.program``). ``"drake"`` calls Drake's
``OsqpSolver`` on the program, which in Drake 1.51 sets OSQP up anew on every solve and
ignores the initial guess. Both use the same OSQP options (``_OSQP_BASE_OPTIONS``, then the
settings' tolerances and ``solver_options``), and every answer of either goes through the same
exact check below.

Per tick, with ``x_0 = [p_0; v_0]`` the current state::

    minimize    goal_weight ||p_N + e − y||²  + running_goal_weight Σ_{k=1..N} ||p_k − y||²
              + input_weight Σ_k ||u_k||²     + velocity_weight Σ_k ||v_k||²
    subject to  p_{k+1} = p_k + h v_k + h²/2 u_k,  v_{k+1} = v_k + h u_k   (exact ZOH)
                |u_k,i| <= u_max − w_max            (u ∈ U ⊖ W, room for actuation error)
                |v_k,i| <= v_max,  v_N = 0         (terminal rest)
                y ∈ G,  e ∈ Π E(t_N)               (paper's min d(G, R(t_N)))
                a^T p_k <= b_Ω(a) − h_S(a) − ρ_tube(a) − ε(a)  for each arena facet a
                a_j^T p_k >= b_jk + ε_j,  a_j^T p_{k+1} >= b_jk + ε_j
                    for each non-culled obstacle i and segment k, with facet j of
                    C_i = O_i ⊕ (−S) picked by ``separation.select_separating_facets``.

Soundness (continuous time, true trajectory with errors in E): ``b_jk = b_j + ρ_tube_k(−a_j)``
where ``tube_k ⊇ ∪_{t∈[t_k,t_{k+1}]} Π E(t)``; both endpoints of a segment in the half-space
``a_j^T p >= b_jk + ε_j`` imply the chord is; the nominal path deviates from the chord by at
most ``|u_i| h²/8 <= (u_max − w_max) h²/8`` per axis, hence by at most ``ε_j`` in ``a_j^T p``;
the true position is the nominal one plus ``e ∈ tube_k``, which lowers ``a_j^T p`` by at most
``ρ_tube_k(−a_j)``. So ``a_j^T p(t) >= b_j``: the body ``p(t) + S`` does not overlap ``O_i`` on
the whole segment. The arena rows use the same argument with both adjacent tubes. An
obstacle is culled (its rows get ``−inf`` lower bounds) when one of its facets separates the
whole box ``p_0 ± v_max N h`` that the nominal path can reach, with ``cull_margin`` to spare.

Every returned input is verified: the inputs are clipped to ``U ⊖ W``, rolled out exactly
from ``x_0`` and the rollout is checked against every constraint (the QP is solved with its
inequality constraints tightened by ``constraint_tightening``, so the check needs no
tolerance apart from ``rest_tolerance`` on ``v_N``). OSQP's stopping rule scales with the
size of the rows (absolute positions, several metres), so at the default tolerance a
"solved" answer, and more so an iteration-limit one, can still violate a row by more than
the tightening; such an answer is refined once (warm-started from it, at
``refinement_tolerance`` with polishing) and checked again; only a refined answer that
still fails is refused.

A failed or unverified solve returns a fallback (``fallback=True``): while the last
verified plan lasts, that plan shifted to the current time (it ends at rest and was verified
when it was made; its inputs are applied open-loop, its error tube covers the deviation);
after it has run out, a position hold at its rest point ``p_hold``,
``u = clip(−k_p (p − p_hold) − k_d v, ±(u_max − w_max))`` from the measured state
(``hold_stiffness``, ``hold_damping``; a hold at the current position when no plan was ever
verified). ``MpcProblem.hold_envelope`` bounds ``|p − p_hold|`` per axis for all later time,
starting from ``(p_hold, v_N) + E(t_N)`` (where the plan's tube leaves the robot) with
``|w| <= w_max`` and the settings' estimation error at every tick; the last segment of every
plan is inflated by that box as well as by the tube (``hold_terminal_margin``), so a robot
whose solves keep failing stays collision-free indefinitely, not just for one horizon.

Caveat: re-planning from a measured state is sound per segment only if the new state
satisfies the segment-0 constraints (otherwise the QP is infeasible and the fallback, still
sound, takes over). The hold's bound assumes the clip never acts
(``hold_envelope.saturation_free``, true for the default settings) and that the controller
ticks every period.

Example::

    import numpy as np
    from nerfreach.geometry import Polytope
    from nerfreach.planning import MpcProblem, MpcSettings, rollout

    settings = MpcSettings(horizon=20, time_step=0.1, max_acceleration=2.0, max_speed=2.0)
    problem = MpcProblem(
        settings,
        arena=Polytope.box([0, 0, 0], [8, 8, 8]),
        body=Polytope.box([-0.3] * 3, [0.3] * 3),
        goal=Polytope.box([7, 7, 7], [7.8, 7.8, 7.8]),
        obstacles=[Polytope.box([3, 3, 3], [5, 5, 5])],
        error_sets=None,  # None: computed from the settings' error boxes by nerfreach.reach
    )
    state = np.array([0.5, 0.5, 0.5, 0, 0, 0])
    for tick in range(100):
        plan = problem.solve(state, time=tick * settings.time_step)
        u = plan.inputs[0]  # apply for one period (plus actuation error inside W)
        state = rollout(state, u[None], settings.time_step)[-1]
"""

from __future__ import annotations

import functools
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import (
    BoundingBoxConstraint,
    LinearConstraint,
    MathematicalProgram,
    OsqpSolver,
    SolutionResult,
    SolverOptions,
)

from nerfreach.errors import NerfreachError
from nerfreach.planning.separation import (
    InflatedObstacles,
    inflate_obstacles,
    select_separating_facets,
)

__all__ = [
    "MPC_PRESETS",
    "HoldEnvelope",
    "MpcProblem",
    "MpcSettings",
    "Plan",
    "hold_envelope",
    "hold_input",
    "hold_spectral_radius",
    "rollout",
]


OSQP_OPTION_NAMES = frozenset(
    {
        "verbose",
        "warm_starting",
        "scaling",
        "polishing",
        "rho",
        "sigma",
        "alpha",
        "adaptive_rho",
        "adaptive_rho_interval",
        "adaptive_rho_fraction",
        "adaptive_rho_tolerance",
        "max_iter",
        "eps_abs",
        "eps_rel",
        "eps_prim_inf",
        "eps_dual_inf",
        "scaled_termination",
        "check_termination",
        "time_limit",
        "delta",
        "polish_refine_iter",
    }
)
"""The OSQP 1.x option names accepted in ``MpcSettings.solver_options`` (Drake 1.51 uses the
same names; the pre-1.0 names "polish" and "warm_start" are refused)."""


def _axis_directions() -> np.ndarray:
    """The 26 unit directions of faces, edges and corners of a cube."""
    grid = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"))
    directions = grid.reshape(3, -1).T.astype(float)
    directions = directions[np.any(directions != 0, axis=1)]
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)


def _hold_closed_loop(stiffness: float, damping: float, time_step: float) -> np.ndarray:
    """The sampled per-axis closed loop ``[e_p; e_v] -> A_cl [e_p; e_v]`` of the hold."""
    h = time_step
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([0.5 * h * h, h])
    return A - np.outer(B, [stiffness, damping])


def hold_spectral_radius(stiffness: float, damping: float, time_step: float) -> float:
    """Spectral radius of the sampled hold's closed loop (< 1: stable)."""
    return float(
        np.max(np.abs(np.linalg.eigvals(_hold_closed_loop(stiffness, damping, time_step))))
    )


@dataclass(frozen=True)
class MpcSettings:
    """Settings of the reachable-set MPC. Lengths in m, times in s. Immutable; validated.

    Use ``MpcSettings.preset(name)`` for the named presets in ``MPC_PRESETS`` and
    ``dataclasses.replace`` to change single fields.
    """

    horizon: int = 20
    """Number of control steps N in a plan (plan length N·time_step)."""
    time_step: float = 0.1
    """Control period h: the input is held constant over each step (zero-order hold)."""
    max_acceleration: float = 2.0
    """u_max: the input box U is |u_i| <= u_max per axis (m/s²)."""
    max_speed: float = 2.0
    """v_max: |v_i| <= v_max per axis at every step (hence between steps too)."""
    actuation_error: float = 0.05
    """w_max: half width of the actuation error box W; nominal inputs keep to U ⊖ W."""
    estimation_error_position: float = 0.01
    """Half width of the position part of the estimation error box E0 (used when the
    problem computes its own error sets)."""
    estimation_error_velocity: float = 0.01
    """Half width of the velocity part of E0 (m/s)."""
    goal_weight: float = 1.0
    """Weight of ||p_N + e − y||²: distance between the terminal reachable set and G."""
    running_goal_weight: float = 0.05
    """Weight of Σ_k ||p_k − y||² (k = 1..N): draws the whole plan toward the goal, so the
    robot does not dawdle while the terminal term is already small."""
    input_weight: float = 0.1
    """Weight of Σ_k ||u_k||² (effort; also keeps the QP strictly convex in u)."""
    velocity_weight: float = 0.0
    """Weight of Σ_k ||v_k||² (optional damping)."""
    goal_margin: float = 0.1
    """The goal point y is kept this far inside G (each facet moved in; capped at half the
    depth of G's vertex centroid), so the robot settles inside G rather than on its edge,
    where actuation error would push it in and out."""
    regularization_weight: float = 0.0
    """Weight of ||e||² + ||y − center(G)||². The goal term only sees p_N + e − y, so
    without it (e, y) are not unique; the small pull makes the QP strictly convex in them
    (OSQP converges much faster) and prefers the goal's center among equally good plans."""
    separation_margin: float | None = None
    """Per-axis chord-deviation bound used in ε = ||a||_1 · margin. None: the exact bound
    (u_max − w_max) h²/8. A larger value adds clearance; a smaller one is rejected."""
    constraint_tightening: float = 1e-2
    """Amount by which the QP's inequality rows (m, and m/s for speeds) are tightened, so
    that the exact check of the solver's answer passes despite solver tolerance."""
    rest_tolerance: float = 1e-3
    """Largest |v_N,i| accepted by the check of the terminal rest constraint (m/s)."""
    cull_margin: float = 0.5
    """Extra distance beyond the horizon's reach before an obstacle's rows are disabled."""
    initial_guess: str = "rest"
    """Reference path at the first tick: "rest" (stay at the start: always feasible when the
    start is) or "straight" (straight line toward the goal's center)."""
    solver_tolerance: float = 1e-3
    """OSQP eps_abs and eps_rel."""
    max_iterations: int = 400
    """OSQP max_iter."""
    accept_iteration_limit: bool = True
    """Accept an answer that stopped at ``max_iterations`` when its exact rollout passes every
    constraint check (the check, not the solver status, is what makes a plan safe)."""
    refinement_iterations: int = 2000
    """When an answer fails the exact check (or the solver stopped without an acceptable
    answer), solve once more, warm-started from that answer, with ``refinement_tolerance``
    and OSQP's polishing, for up to this many iterations; the refined answer goes through the
    same check. 0: no refinement. OSQP stops when the primal residual is below
    ``eps_abs + eps_rel · max(||Ax||∞, ||z||∞)``; the rows hold absolute positions and
    ``a^T p`` (several metres), so at ``solver_tolerance = 1e-3`` a converged answer may
    violate a row by about 1e-2, the size of ``constraint_tightening``: such answers fail the
    check although the QP is feasible. The refinement removes those failures without
    loosening any check, and costs nothing on the ticks whose first answer passes."""
    refinement_tolerance: float = 1e-4
    """OSQP eps_abs and eps_rel of the refinement solve (at most a tenth of
    ``solver_tolerance``: the smaller is used)."""
    solver_options: tuple[tuple[str, float], ...] = ()
    """Extra OSQP options as (name, value) pairs, applied last (OSQP 1.x names, which are
    also Drake 1.51's, e.g. ("adaptive_rho_interval", 25)); integers are passed as int
    options. They apply to both backends."""
    hold_stiffness: float = 6.0
    """k_p (1/s²) of the position hold used by the fallback once the last verified plan has
    run out: u = clip(−k_p (p − p_hold) − k_d v, ±(u_max − w_max)), p_hold the plan's rest
    point. See ``MpcProblem.hold_envelope`` for what it guarantees."""
    hold_damping: float | None = None
    """k_d (1/s) of the position hold; None: critically damped, 2 √k_p."""
    hold_terminal_margin: bool = True
    """Inflate the last segment of every plan by the hold's position envelope too (the
    larger of the error tube and the envelope, facet by facet), so that the rest point of the
    last verified plan stays clear under the hold for as long as it lasts. With the default
    settings the envelope exceeds the tube at the horizon end by a few millimetres (the error
    at that time may point outward at full speed)."""
    solver_backend: str = "osqp"
    """"osqp": the ``osqp`` package with one persistent workspace, set up once from the
    MathematicalProgram's matrices and updated in place each tick (bounds and the obstacle
    rows' coefficients), warm-started from the shifted previous primal and dual solution.
    "drake": Drake's ``OsqpSolver`` on the MathematicalProgram (Drake 1.51 sets OSQP up anew
    on every solve and ignores the initial guess). Both solve the same QP."""
    warm_start: bool = True
    """Warm-start the "osqp" backend from the shifted previous solution (False: each tick
    starts from zero; for comparison). Drake's OsqpSolver ignores initial guesses."""

    def __post_init__(self) -> None:
        def check(condition: bool, name: str, expected: str) -> None:
            if not condition:
                value = getattr(self, name)
                raise NerfreachError(f"MpcSettings.{name}: expected {expected}, got {value!r}")

        def finite(value: Any) -> bool:
            return (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
            )

        check(
            isinstance(self.horizon, int) and not isinstance(self.horizon, bool),
            "horizon",
            "an integer",
        )
        check(self.horizon >= 1, "horizon", "an integer >= 1")
        check(finite(self.time_step) and self.time_step > 0, "time_step", "a number > 0")
        check(
            finite(self.max_acceleration) and self.max_acceleration > 0,
            "max_acceleration",
            "a number > 0",
        )
        check(finite(self.max_speed) and self.max_speed > 0, "max_speed", "a number > 0")
        check(
            finite(self.actuation_error) and self.actuation_error >= 0,
            "actuation_error",
            "a number >= 0",
        )
        check(
            self.actuation_error < self.max_acceleration,
            "actuation_error",
            f"less than max_acceleration = {self.max_acceleration} (U ⊖ W must be nonempty)",
        )
        for name in (
            "estimation_error_position",
            "estimation_error_velocity",
            "goal_weight",
            "running_goal_weight",
            "input_weight",
            "velocity_weight",
            "regularization_weight",
            "goal_margin",
            "constraint_tightening",
            "cull_margin",
        ):
            value = getattr(self, name)
            check(finite(value) and value >= 0, name, "a number >= 0")
        check(
            self.goal_weight > 0 or self.running_goal_weight > 0,
            "goal_weight",
            "goal_weight or running_goal_weight to be > 0",
        )
        check(
            finite(self.rest_tolerance) and self.rest_tolerance > 0,
            "rest_tolerance",
            "a number > 0",
        )
        if self.separation_margin is not None:
            check(
                finite(self.separation_margin)
                and self.separation_margin >= self.exact_chord_deviation - 1e-15,
                "separation_margin",
                f"None or a number >= (u_max − w_max) h²/8 = {self.exact_chord_deviation:.6g}",
            )
        check(
            self.initial_guess in ("rest", "straight"),
            "initial_guess",
            '"rest" or "straight"',
        )
        check(
            finite(self.solver_tolerance) and self.solver_tolerance > 0,
            "solver_tolerance",
            "a number > 0",
        )
        check(
            isinstance(self.max_iterations, int) and self.max_iterations >= 1,
            "max_iterations",
            "an integer >= 1",
        )
        check(
            finite(self.hold_stiffness) and self.hold_stiffness > 0,
            "hold_stiffness",
            "a number > 0",
        )
        if self.hold_damping is not None:
            check(
                finite(self.hold_damping) and self.hold_damping > 0,
                "hold_damping",
                "None or a number > 0",
            )
        check(
            hold_spectral_radius(self.hold_stiffness, self.hold_gains[1], self.time_step) < 1.0,
            "hold_stiffness",
            f"gains (with hold_damping) for which the hold sampled every {self.time_step} s "
            "is stable (try a smaller hold_stiffness)",
        )
        check(isinstance(self.hold_terminal_margin, bool), "hold_terminal_margin", "True or False")
        check(
            isinstance(self.refinement_iterations, int)
            and not isinstance(self.refinement_iterations, bool)
            and self.refinement_iterations >= 0,
            "refinement_iterations",
            "an integer >= 0",
        )
        check(
            finite(self.refinement_tolerance) and self.refinement_tolerance > 0,
            "refinement_tolerance",
            "a number > 0",
        )
        check(
            self.solver_backend in ("osqp", "drake"),
            "solver_backend",
            '"osqp" or "drake"',
        )
        check(isinstance(self.warm_start, bool), "warm_start", "True or False")
        check(
            isinstance(self.solver_options, tuple)
            and all(
                isinstance(pair, tuple)
                and len(pair) == 2
                and pair[0] in OSQP_OPTION_NAMES
                and finite(pair[1])
                for pair in self.solver_options
            ),
            "solver_options",
            "a tuple of (name, number) pairs with OSQP 1.x option names "
            '(e.g. "polishing", "warm_starting", "rho", "adaptive_rho_interval")',
        )

    @property
    def nominal_acceleration(self) -> float:
        """u_max − w_max: the per-axis bound on planned inputs (U ⊖ W)."""
        return self.max_acceleration - self.actuation_error

    @property
    def hold_gains(self) -> tuple[float, float]:
        """(k_p, k_d) of the position hold (k_d = 2 √k_p unless ``hold_damping`` is set)."""
        damping = self.hold_damping
        if damping is None:
            damping = 2.0 * math.sqrt(self.hold_stiffness)
        return float(self.hold_stiffness), float(damping)

    @property
    def exact_chord_deviation(self) -> float:
        """(u_max − w_max) h²/8: per-axis deviation of a segment from its chord."""
        return (self.max_acceleration - self.actuation_error) * self.time_step**2 / 8.0

    @property
    def chord_deviation(self) -> float:
        """The per-axis chord margin in use (``separation_margin`` or the exact bound)."""
        if self.separation_margin is None:
            return self.exact_chord_deviation
        return float(self.separation_margin)

    @property
    def duration(self) -> float:
        """Plan length N h in seconds."""
        return self.horizon * self.time_step

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> MpcSettings:
        """One of ``MPC_PRESETS`` (``"default"``, ``"short_horizon"``, ``"precise"``,
        ``"no_error"``), optionally with fields overridden."""
        if name not in MPC_PRESETS:
            known = ", ".join(sorted(MPC_PRESETS))
            raise NerfreachError(f"MpcSettings preset: unknown name {name!r} (known: {known})")
        return replace(MPC_PRESETS[name], **overrides)


MPC_PRESETS: dict[str, MpcSettings] = {
    "default": MpcSettings(),
    "short_horizon": MpcSettings(horizon=10),
    "precise": MpcSettings(solver_tolerance=1e-7, constraint_tightening=1e-5),
    "no_error": MpcSettings(
        actuation_error=0.0, estimation_error_position=0.0, estimation_error_velocity=0.0
    ),
}


@dataclass(frozen=True)
class Plan:
    """One MPC plan (arrays are read-only).

    Attributes:
        success: the solve succeeded and its rollout passed every constraint check.
        positions: ``(N+1, 3)`` nominal positions p_0..p_N (exact rollout of ``inputs``).
        velocities: ``(N+1, 3)``.
        inputs: ``(N, 3)`` nominal accelerations; apply ``inputs[0]`` for one period.
        times: ``(N+1,)`` absolute times of the samples.
        solve_ms: wall time of the whole tick (selection, update, solve, check), in ms.
        fallback: the solve failed or its answer did not pass the check, so this is the
            last verified plan shifted to now, or, once that has run out (or when there was
            none), a position hold (``hold_point``; inputs: the hold law in closed loop).
        cost: the QP's optimal cost (NaN for a fallback).
        separating_facets: ``(N, M)`` int, the facet of each C-space obstacle imposed for
            each segment; −1 where the obstacle was culled.
        separating_normals: ``(N, M, 3)`` unit normals a of those facets.
        separating_offsets: ``(N, M)`` offsets: the plan satisfies
            ``a^T p_k >= offset`` and ``a^T p_{k+1} >= offset`` (inflated, untightened).
        active_obstacles: ``(M,)`` bool, False where culled.
        status: a short human-readable outcome.
        solver_ms: time in the QP solver (ms): ``OsqpSolver.Solve`` for the "drake"
            backend; the workspace update, warm start and solve for "osqp".
        iterations: OSQP iterations (−1 when not solved; first solve plus refinement).
        hold_point: for a fallback that holds position (the last verified plan has run
            out, or there was none), the point held; None otherwise.
    """

    success: bool
    positions: np.ndarray
    velocities: np.ndarray
    inputs: np.ndarray
    times: np.ndarray
    solve_ms: float
    fallback: bool
    cost: float
    separating_facets: np.ndarray
    separating_normals: np.ndarray
    separating_offsets: np.ndarray
    active_obstacles: np.ndarray
    status: str = ""
    solver_ms: float = 0.0
    iterations: int = -1
    hold_point: np.ndarray | None = None
    _field_names: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        names = Plan._field_names
        if not names:
            names = Plan._field_names = tuple(field.name for field in fields(self))
        for name in names:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @property
    def state(self) -> np.ndarray:
        """The plan's initial state [p_0; v_0]."""
        return np.concatenate([self.positions[0], self.velocities[0]])


def hold_input(
    state: np.ndarray, hold_point: np.ndarray, stiffness: float, damping: float, limit: float
) -> np.ndarray:
    """The position hold law ``clip(−k_p (p − p_hold) − k_d v, ±limit)`` (per axis)."""
    state = np.asarray(state, dtype=float)
    command = -stiffness * (state[:3] - np.asarray(hold_point, dtype=float)) - damping * state[3:]
    return np.clip(command, -limit, limit)


@dataclass(frozen=True)
class HoldEnvelope:
    """What the sampled position hold guarantees, per axis (see :func:`hold_envelope`).

    Attributes:
        stiffness: k_p (1/s²).
        damping: k_d (1/s).
        position_bound: ``(3,)`` bound on ``|p_i(t) − p_hold,i|`` for all t after the hold
            starts (between samples too).
        steady_state_position_bound: ``(3,)`` the same once the start's transient has died
            out (``limsup`` as t → ∞): the disturbances alone.
        speed_bound: ``(3,)`` bound on ``|v_i(t)|``.
        input_bound: ``(3,)`` bound on the unclipped command ``|k_p e_p + k_d ê_v|``.
        spectral_radius: of the sampled closed loop (< 1).
        saturation_free: ``input_bound <= max_input``: the clip never acts, so the bounds
            follow from the linear closed loop (when False they are not guaranteed).
    """

    stiffness: float
    damping: float
    position_bound: np.ndarray
    steady_state_position_bound: np.ndarray
    speed_bound: np.ndarray
    input_bound: np.ndarray
    spectral_radius: float
    saturation_free: bool


def _abs_linear_integral(slope: np.ndarray, intercept: np.ndarray, length: float) -> np.ndarray:
    """``∫_0^length |slope·s + intercept| ds``, elementwise (exact)."""

    def primitive(s: np.ndarray | float) -> np.ndarray:
        return 0.5 * slope * s * s + intercept * s

    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(slope != 0, -intercept / np.where(slope != 0, slope, 1.0), -1.0)
    inside = (root > 0) & (root < length)
    root = np.where(inside, root, 0.0)
    whole = np.abs(primitive(length))
    split = np.abs(primitive(root)) + np.abs(primitive(length) - primitive(root))
    return np.where(inside, split, whole)


def hold_envelope(
    stiffness: float,
    damping: float,
    time_step: float,
    initial_position_error: np.ndarray,
    initial_velocity_error: np.ndarray,
    actuation_error: float,
    measurement_position_error: float = 0.0,
    measurement_velocity_error: float = 0.0,
    max_input: float = math.inf,
    grid: int = 21,
) -> HoldEnvelope:
    """Worst-case envelope of the sampled position hold, per axis.

    Model (each axis alone; the double integrator and the law decouple): the hold starts at
    t = 0 from a deviation ``(e_p, e_v)`` from ``(p_hold, 0)`` with ``|e_p| <= r_p``,
    ``|e_v| <= r_v``; every period h it measures the state with an error ``|δ_p| <= d_p``,
    ``|δ_v| <= d_v`` and holds ``u_k = −k_p (e_p + δ_p) − k_d (e_v + δ_v)`` (ZOH); the plant
    gets ``u_k + w(t)`` with any measurable ``|w(t)| <= w_max``. The deviation is linear in
    the initial state, the input noise ``ν_k = −k_p δ_p − k_d δ_v`` (``|ν_k| <= ν_max``) and
    ``w``, so its worst case is the sum of the absolute impulse responses: at
    ``t = t_k + τ``, with ``A_cl = A − B K`` and ``c(τ) = [1, τ] − (τ²/2) K``::

        |e_p(t)| <= |c(τ) A_cl^k|·[r_p, r_v]
                    + Σ_{m<k} (|c(τ) A_cl^m B| ν_max + w_max ∫_0^h |c(τ) A_cl^m [s; 1]| ds)
                    + (τ²/2) (ν_max + w_max)

    (the integrals are exact). The supremum over k (summed until ``A_cl^k`` is negligible)
    and over a grid of ``grid`` values of τ, plus the speed bound times half the grid step
    (so the bound holds between grid points), is ``position_bound``. Without the first term
    and as k → ∞ it is ``steady_state_position_bound`` (for a critically damped law and no
    measurement error about ``w_max / k_p``). The same sums with ``K`` (at τ = 0) bound the
    unclipped command; when that bound is at most ``max_input`` the clip never acts and the
    linear analysis is exact.

    Args:
        stiffness: k_p. damping: k_d. time_step: h.
        initial_position_error: ``(3,)`` r_p per axis. initial_velocity_error: ``(3,)`` r_v.
        actuation_error: w_max. measurement_position_error: d_p.
        measurement_velocity_error: d_v. max_input: the clip level (u_max − w_max).
        grid: number of τ samples in a period (>= 2).

    Returns:
        The :class:`HoldEnvelope`.
    """
    kp, kd, h = float(stiffness), float(damping), float(time_step)
    A_cl = _hold_closed_loop(kp, kd, h)
    radius = hold_spectral_radius(kp, kd, h)
    if not radius < 1.0:
        raise NerfreachError(
            f"hold gains: expected a stable sampled hold, got spectral radius {radius:.4g}"
        )
    K = np.array([kp, kd])
    B = np.array([0.5 * h * h, h])
    w = float(actuation_error)
    nu = kp * float(measurement_position_error) + kd * float(measurement_velocity_error)
    # Powers A_cl^m until they are negligible (the tails then add nothing visible).
    steps = int(min(100000, max(50, math.ceil(math.log(1e-14) / math.log(max(radius, 1e-3))))))
    powers = np.empty((steps + 1, 2, 2))
    powers[0] = np.eye(2)
    for m in range(steps):
        powers[m + 1] = A_cl @ powers[m]
    r_p = np.asarray(initial_position_error, dtype=float).reshape(3)
    r_v = np.asarray(initial_velocity_error, dtype=float).reshape(3)
    initial = np.stack([r_p, r_v], axis=1)  # (3, 2)

    def worst(row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(3,) sup over k of the bound for output ``row x_k``, and the steady-state part."""
        rows = np.einsum("j,mjk->mk", row, powers)  # row A_cl^m, (steps+1, 2)
        transient = np.abs(rows) @ initial.T  # (steps+1, 3)
        noise = np.abs(rows @ B) * nu + w * _abs_linear_integral(rows[:, 0], rows[:, 1], h)
        accumulated = np.concatenate([[0.0], np.cumsum(noise)[:-1]])
        return (transient + accumulated[:, None]).max(axis=0), np.full(3, accumulated[-1])

    taus = np.linspace(0.0, h, max(int(grid), 2))
    half_gap = 0.5 * (taus[1] - taus[0])
    input_bound, _ = worst(K)
    input_bound = input_bound + nu
    speed = np.zeros(3)
    position = np.zeros(3)
    steady = np.zeros(3)
    for tau in taus:
        bound, _ = worst(np.array([0.0, 1.0]) - tau * K)
        speed = np.maximum(speed, bound + tau * (nu + w))
        bound, tail = worst(np.array([1.0, tau]) - 0.5 * tau * tau * K)
        extra = 0.5 * tau * tau * (nu + w)
        position = np.maximum(position, bound + extra)
        steady = np.maximum(steady, tail + extra)
    # Between grid points: |dv/dt| <= |u| + w_max and |dp/dt| <= speed bound.
    speed = speed + half_gap * (np.minimum(input_bound, max_input) + w)
    position = position + half_gap * speed
    steady = steady + half_gap * speed
    return HoldEnvelope(
        stiffness=kp,
        damping=kd,
        position_bound=position,
        steady_state_position_bound=steady,
        speed_bound=speed,
        input_bound=input_bound,
        spectral_radius=radius,
        saturation_free=bool(np.all(input_bound <= max_input)),
    )


def rollout(state: np.ndarray, inputs: np.ndarray, time_step: float) -> np.ndarray:
    """Exact zero-order-hold rollout of the 3-D double integrator.

    Args:
        state: ``(6,)`` initial [p; v].
        inputs: ``(K, 3)`` accelerations, each held for ``time_step``.
        time_step: h.

    Returns:
        ``(K+1, 6)`` states at the sample times.
    """
    state = np.asarray(state, dtype=float).reshape(6)
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 3)
    transfer = _rollout_matrix(len(inputs), float(time_step))
    return (transfer @ np.concatenate([state, inputs.ravel()])).reshape(-1, 6)


@functools.lru_cache(maxsize=64)
def _rollout_matrix(num_steps: int, h: float) -> np.ndarray:
    """``T`` with ``rollout(x0, u, h).ravel() == T @ [x0; u.ravel()]``: the closed form
    ``v_k = v_0 + h Σ_{m<k} u_m``, ``p_k = p_0 + k h v_0 + h² Σ_{m<k} (k − m − ½) u_m``."""
    eye = np.eye(3)
    transfer = np.zeros((num_steps + 1, 6, 6 + 3 * num_steps))
    for k in range(num_steps + 1):
        transfer[k, :3, :3] = eye
        transfer[k, :3, 3:6] = k * h * eye
        transfer[k, 3:, 3:6] = eye
        for m in range(k):
            transfer[k, :3, 6 + 3 * m : 9 + 3 * m] = (k - m - 0.5) * h * h * eye
            transfer[k, 3:, 6 + 3 * m : 9 + 3 * m] = h * eye
    transfer = transfer.reshape(6 * (num_steps + 1), 6 + 3 * num_steps)
    transfer.flags.writeable = False
    return transfer


def _as_polytope_arrays(value: Any, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A = getattr(value, "A", None)
    b = getattr(value, "b", None)
    vertices = getattr(value, "vertices", None)
    if A is None or b is None or vertices is None:
        raise NerfreachError(f"{name}: expected a nerfreach.geometry.Polytope")
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    vertices = np.asarray(vertices, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3 or vertices.ndim != 2 or vertices.shape[1] != 3:
        raise NerfreachError(f"{name}: expected a 3-D polytope, got dimension {A.shape[-1]}")
    norms = np.linalg.norm(A, axis=1)
    return A / norms[:, None], b / norms, vertices


# OSQP settings used by both backends unless MpcSettings overrides them (tolerances,
# max_iter, solver_options); tuned on benchmarks/bench_mpc.py. A fixed adaptive-rho interval
# keeps the iteration counts deterministic (OSQP's default ties it to the measured setup
# time); checking termination every 5 iterations instead of 25 stops warm-started solves
# early; polishing is off because every answer is checked exactly anyway (and the QP's
# rows are tightened by ``constraint_tightening`` for that check).
_OSQP_BASE_OPTIONS: dict[str, float | int] = {
    "verbose": 0,
    "polishing": 0,
    "warm_starting": 1,
    "check_termination": 5,
    "adaptive_rho": 1,
    "adaptive_rho_interval": 50,
    "adaptive_rho_tolerance": 2.0,
}


def _osqp_options(settings: MpcSettings) -> dict[str, float | int]:
    """The OSQP options of ``settings`` (base options, tolerances, then ``solver_options``)."""
    options: dict[str, float | int] = dict(_OSQP_BASE_OPTIONS)
    options["eps_abs"] = float(settings.solver_tolerance)
    options["eps_rel"] = float(settings.solver_tolerance)
    options["max_iter"] = int(settings.max_iterations)
    for name, value in settings.solver_options:
        options[name] = (
            int(value) if float(value).is_integer() and not isinstance(value, float) else value
        )
    return options


def _refinement_overrides(settings: MpcSettings) -> dict[str, float | int]:
    """The OSQP options that the refinement solve changes (tolerances, iterations, polishing)."""
    tolerance = min(float(settings.refinement_tolerance), 0.1 * float(settings.solver_tolerance))
    return {
        "eps_abs": tolerance,
        "eps_rel": tolerance,
        "max_iter": int(settings.refinement_iterations),
        "polishing": 1,
    }


@dataclass
class _QpAnswer:
    """What a backend returns for one QP solve."""

    solution: np.ndarray | None
    """The primal solution (None when the solver returned none)."""
    duals: np.ndarray | None
    """The dual solution, one per row of the stacked constraints (None for Drake)."""
    cost: float
    iterations: int
    solved: bool
    """The solver reports convergence."""
    iteration_limit: bool
    """The solver stopped at max_iter."""
    status: str


@dataclass(frozen=True)
class _RowBlock:
    """One constraint binding of the program, as rows of the stacked QP constraints.

    ``layout`` is ``(shape, time_axis)`` when the block's rows (raveled C-order from
    ``shape``) are indexed by horizon step along ``time_axis``; the dual warm start shifts
    those rows by the plan's shift. None: the rows are not step-indexed (kept as they are).
    """

    name: str
    binding: Any
    layout: tuple[tuple[int, ...], int] | None = None


class _OsqpWorkspace:
    """A persistent ``osqp.OSQP`` workspace for the program's QP.

    P, q, A, l, u are read once from the MathematicalProgram's bindings (every cost and
    constraint of the program; anything that is not a linear constraint or a quadratic or
    linear cost is refused), rows stacked in the order of ``blocks``. Per tick only the
    obstacle block's coefficients (``set_obstacle_coefficients``) and the bounds of the
    initial-state and obstacle rows change; the workspace is set up at the first solve (so
    OSQP's scaling sees real obstacle normals) and updated in place afterwards.
    """

    def __init__(
        self,
        prog: MathematicalProgram,
        blocks: list[_RowBlock],
        obstacle_pattern: tuple[np.ndarray, np.ndarray] | None,
        options: dict[str, float | int],
    ) -> None:
        try:
            import osqp
        except ImportError as error:  # pragma: no cover - osqp is a dependency
            raise NerfreachError(
                'MpcSettings.solver_backend: "osqp" needs the osqp package '
                '(pip install osqp), or use "drake"'
            ) from error
        self._osqp = osqp
        self._options = dict(options)
        n = prog.num_vars()
        self.num_vars = n

        # Costs: 0.5 x'Px + q'x + constant.
        known_costs = len(prog.quadratic_costs()) + len(prog.linear_costs())
        if known_costs != len(prog.GetAllCosts()):
            raise NerfreachError("program: the osqp backend takes quadratic and linear costs only")
        hessian = np.zeros((n, n))
        linear = np.zeros(n)
        constant = 0.0
        for binding in prog.quadratic_costs():
            cost = binding.evaluator()
            index = np.asarray(prog.FindDecisionVariableIndices(binding.variables()), dtype=int)
            hessian[np.ix_(index, index)] += cost.Q()
            linear[index] += cost.b()
            constant += float(cost.c())
        for binding in prog.linear_costs():
            cost = binding.evaluator()
            index = np.asarray(prog.FindDecisionVariableIndices(binding.variables()), dtype=int)
            linear[index] += cost.a()
            constant += float(cost.b())
        hessian = 0.5 * (hessian + hessian.T)
        self._P = sp.triu(sp.csc_matrix(hessian), format="csc")
        self._q = linear
        self.cost_constant = constant

        # Constraints: every binding of the program must be one of the blocks.
        if len(blocks) != len(prog.GetAllConstraints()):
            raise NerfreachError("program: every constraint must be listed for the osqp backend")
        rows, cols, data, source = [], [], [], []
        lower, upper = [], []
        self.block_rows: dict[str, np.ndarray] = {}
        shift_blocks: list[tuple[int, tuple[int, ...], int]] = []
        offset = 0
        for block in blocks:
            evaluator = block.binding.evaluator()
            index = np.asarray(
                prog.FindDecisionVariableIndices(block.binding.variables()), dtype=int
            )
            count = evaluator.num_constraints()
            if block.name == "obstacles":
                assert obstacle_pattern is not None
                block_rows, block_cols = obstacle_pattern
                block_data = np.zeros(len(block_rows))
                block_source = np.arange(len(block_rows))
            elif isinstance(evaluator, BoundingBoxConstraint):
                block_rows = block_cols = np.arange(count)
                block_data = np.ones(count)
                block_source = np.full(count, -1)
            elif isinstance(evaluator, LinearConstraint):
                matrix = sp.coo_matrix(evaluator.get_sparse_A())
                block_rows, block_cols, block_data = matrix.row, matrix.col, matrix.data
                block_source = np.full(len(block_rows), -1)
            else:
                raise NerfreachError(
                    f"program: the osqp backend takes linear constraints only, got {block.name}"
                )
            rows.append(offset + np.asarray(block_rows))
            cols.append(index[np.asarray(block_cols)])
            data.append(np.asarray(block_data, dtype=float))
            source.append(block_source)
            lower.append(np.asarray(evaluator.lower_bound(), dtype=float))
            upper.append(np.asarray(evaluator.upper_bound(), dtype=float))
            self.block_rows[block.name] = np.arange(offset, offset + count)
            if block.layout is not None:
                shape, axis = block.layout
                assert int(np.prod(shape)) == count
                shift_blocks.append((offset, shape, axis))
            offset += count
        self.num_rows = offset
        rows_all = np.concatenate(rows)
        cols_all = np.concatenate(cols)
        order = np.lexsort((rows_all, cols_all))  # CSC order: by column, then row
        rows_sorted, cols_sorted = rows_all[order], cols_all[order]
        duplicate = (np.diff(rows_sorted) == 0) & (np.diff(cols_sorted) == 0)
        if np.any(duplicate):  # pragma: no cover - bindings never repeat a variable
            raise NerfreachError("program: a constraint row uses a variable twice")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols_all, minlength=n))])
        self._A_data = np.concatenate(data)[order]
        self._A_indices = rows_sorted
        self._A_indptr = indptr
        source_sorted = np.concatenate(source)[order]
        mask = source_sorted >= 0
        self._obstacle_positions = np.empty(int(mask.sum()), dtype=np.int64)
        self._obstacle_positions[source_sorted[mask]] = np.flatnonzero(mask)
        self.lower = np.concatenate(lower)
        self.upper = np.concatenate(upper)
        self._shift_blocks = shift_blocks
        self._shift_sources: dict[int, np.ndarray] = {}
        self._solver: Any = None
        self._matrix_changed = False

    def A(self) -> sp.csc_matrix:  # noqa: N802 - the matrix's name
        """The stacked constraint matrix as it stands (a copy)."""
        return sp.csc_matrix(
            (self._A_data.copy(), self._A_indices, self._A_indptr),
            shape=(self.num_rows, self.num_vars),
        )

    def P(self) -> sp.csc_matrix:  # noqa: N802 - the matrix's name
        """The cost Hessian's upper triangle."""
        return self._P.copy()

    def q(self) -> np.ndarray:
        """The cost's linear term."""
        return self._q.copy()

    def set_obstacle_coefficients(self, values: np.ndarray) -> None:
        """Writes the obstacle block's coefficients (in ``obstacle_pattern`` order)."""
        if len(self._obstacle_positions) == 0:
            return
        current = self._A_data[self._obstacle_positions]
        if not np.array_equal(current, values):
            self._A_data[self._obstacle_positions] = values
            self._matrix_changed = True

    def shift_duals(self, duals: np.ndarray, shift: int) -> np.ndarray:
        """``duals`` of a solve ``shift`` steps ago, moved along the horizon (vacated steps
        get zero); rows that are not step-indexed keep their values."""
        if shift <= 0:
            return duals.copy()
        if shift not in self._shift_sources:
            source = np.arange(self.num_rows)
            for offset, shape, axis in self._shift_blocks:
                size = int(np.prod(shape))
                grid = np.arange(offset, offset + size).reshape(shape)
                moved = np.full(shape, -1)
                steps = shape[axis]
                if shift < steps:
                    target = [slice(None)] * len(shape)
                    origin = [slice(None)] * len(shape)
                    target[axis] = slice(0, steps - shift)
                    origin[axis] = slice(shift, steps)
                    moved[tuple(target)] = grid[tuple(origin)]
                source[offset : offset + size] = moved.ravel()
            self._shift_sources[shift] = source
        source = self._shift_sources[shift]
        return np.where(source >= 0, duals[np.maximum(source, 0)], 0.0)

    def solve(
        self,
        primal: np.ndarray | None,
        duals: np.ndarray | None,
        overrides: dict[str, float | int] | None = None,
    ) -> _QpAnswer:
        """Solves with the current data, warm-started from ``primal``/``duals`` (None: the
        cold start, zero). ``overrides``: OSQP settings (updatable ones: tolerances,
        ``max_iter``, ``polishing``) used for this solve only."""
        osqp = self._osqp
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(self._P, self._q, self.A(), self.lower, self.upper, **self._options)
            self._matrix_changed = False
        else:
            if self._matrix_changed:
                self._solver.update(
                    Ax=self._A_data[self._obstacle_positions], Ax_idx=self._obstacle_positions
                )
                self._matrix_changed = False
            self._solver.update(l=self.lower, u=self.upper)
        if primal is None:
            primal = np.zeros(self.num_vars)
        if duals is None:
            duals = np.zeros(self.num_rows)
        self._solver.warm_start(x=primal, y=duals)
        if overrides:
            self._solver.update_settings(**overrides)
        try:
            result = self._solver.solve(raise_error=False)
        finally:
            if overrides:
                self._solver.update_settings(**{name: self._options[name] for name in overrides})
        status = osqp.SolverStatus(result.info.status_val)
        solved = status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        limit = status == osqp.SolverStatus.OSQP_MAX_ITER_REACHED
        has_solution = solved or limit
        return _QpAnswer(
            solution=np.array(result.x, dtype=float) if has_solution else None,
            duals=np.array(result.y, dtype=float) if has_solution else None,
            cost=float(result.info.obj_val) + self.cost_constant,
            iterations=int(result.info.iter),
            solved=solved,
            iteration_limit=limit,
            status=status.name,
        )


class MpcProblem:
    """The reachable-set MPC, built once and updated in place each tick.

    Args:
        settings: the MPC settings.
        arena: Ω, a 3-D polytope (usually a box) that must contain the body at all times.
        body: S, the robot body in its own frame (origin at the state's position).
        goal: G, the goal polytope.
        obstacles: O_i, world-frame polytopes; C_i = O_i ⊕ (−S) are computed once here.
        error_sets: the error sets E(t_k), ``times == k·h`` for k = 0..N (an
            ``nerfreach.reach.ErrorSets``, or anything with ``times``,
            ``position_support(D) -> (N+1, k)`` and ``position_tube_support(D) -> (N, k)``).
            None: computed from the settings' error boxes by ``nerfreach.reach.error_sets``.
        rebuild_each_tick: build a fresh MathematicalProgram every tick (for comparison). With
            the "drake" backend the plan is the same; with "osqp" this also sets up a fresh
            workspace each tick (new scaling and rho), so plans agree within the solver
            tolerance.
        failure_injector: test hook ``tick_index -> bool``; True makes that tick's solve
            count as failed (the solver is not called).
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: Any,
        body: Any,
        goal: Any,
        obstacles: list[Any],
        error_sets: Any | None = None,
        *,
        rebuild_each_tick: bool = False,
        failure_injector: Callable[[int], bool] | None = None,
    ) -> None:
        if not isinstance(settings, MpcSettings):
            raise NerfreachError("settings: expected an MpcSettings")
        self._settings = settings
        self._rebuild_each_tick = bool(rebuild_each_tick)
        self._failure_injector = failure_injector
        N, h = settings.horizon, settings.time_step
        self._time_step = h
        self._horizon = N

        arena_A, arena_b, _ = _as_polytope_arrays(arena, "arena")
        _, _, body_vertices = _as_polytope_arrays(body, "body")
        goal_A, goal_b, goal_vertices = _as_polytope_arrays(goal, "goal")
        obstacles = list(obstacles)
        for i, obstacle in enumerate(obstacles):
            _as_polytope_arrays(obstacle, f"obstacles[{i}]")
        self._arena, self._body, self._goal = arena, body, goal
        self._obstacles = obstacles
        self._goal_center = goal_vertices.mean(axis=0)
        depth = float(np.min(goal_b - goal_A @ self._goal_center))
        self._goal_A = goal_A
        self._goal_b = goal_b - min(settings.goal_margin, 0.5 * max(depth, 0.0))

        if error_sets is None:
            error_sets = self._default_error_sets()
        times = np.asarray(getattr(error_sets, "times", None), dtype=float)
        if times.shape != (N + 1,) or not np.allclose(times, h * np.arange(N + 1), atol=1e-9):
            raise NerfreachError(
                f"error_sets: expected times k*{h} for k = 0..{N}, got {times.shape} samples"
            )
        self._error_sets = error_sets

        self._hold_envelope = self._make_hold_envelope(error_sets)
        hold_box = self._hold_envelope.position_bound if settings.hold_terminal_margin else None

        def tube_support(directions: np.ndarray) -> np.ndarray:
            values = np.asarray(error_sets.position_tube_support(directions), dtype=float)
            values = values.reshape(N, len(directions)).copy()
            if hold_box is not None:
                # Last segment: also the hold's envelope around the rest point (a box).
                values[-1] = np.maximum(values[-1], np.abs(directions) @ hold_box)
            return values

        def margins(normals: np.ndarray) -> np.ndarray:
            return np.abs(normals).sum(axis=-1) * settings.chord_deviation

        self._margins = margins

        # C-space obstacles, once.
        from nerfreach.geometry import cspace_obstacle

        self._cspace = [cspace_obstacle(obstacle, body) for obstacle in obstacles]
        halfspaces = [(np.asarray(c.A), np.asarray(c.b)) for c in self._cspace]
        self._inflated: InflatedObstacles = inflate_obstacles(halfspaces, N, tube_support, margins)
        M = len(obstacles)
        self._num_obstacles = M
        # Culling threshold per facet: a^T p_0 > max_k offset + ||a||_1 v_max N h + margin.
        l1 = np.abs(self._inflated.normals).sum(axis=2)
        if M:
            self._cull_threshold = (
                self._inflated.offsets.max(axis=0)
                + l1 * settings.max_speed * settings.duration
                + settings.cull_margin
            )
        else:
            self._cull_threshold = np.zeros((0, 1))

        # Arena rows: a^T p_k <= b − h_S(a) − max(adjacent tube supports)(a) − ε(a).
        body_support = (arena_A @ body_vertices.T).max(axis=1)
        arena_tube = tube_support(arena_A)  # (N, F_arena)
        adjacent = np.vstack([arena_tube[:1], np.maximum(arena_tube[:-1], arena_tube[1:])])
        adjacent = np.vstack([adjacent, arena_tube[-1:]])
        self._arena_A = arena_A
        self._arena_limits = (arena_b - body_support - margins(arena_A))[None, :] - adjacent
        # Terminal error set template: d^T e <= ρ_{Π E(t_N)}(d).
        self._error_directions = _axis_directions()
        self._error_support = np.asarray(
            error_sets.position_support(self._error_directions), dtype=float
        ).reshape(N + 1, -1)[N]

        # Obstacle rows' fixed sparsity pattern: row 2(iN + k) + s, columns of p_{k+s}.
        rows, cols = [], []
        for i in range(M):
            for k in range(N):
                for s in range(2):
                    for d in range(3):
                        rows.append(2 * (i * N + k) + s)
                        cols.append(3 * (k + s) + d)
        self._num_obstacle_rows = 2 * N * M
        self._obstacle_rows = np.asarray(rows, dtype=int)
        self._obstacle_cols = np.asarray(cols, dtype=int)
        if M:
            marker = sp.coo_matrix(
                (np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                shape=(2 * N * M, 3 * (N + 1)),
            ).tocsc()
            self._obstacle_perm = marker.data.astype(int) - 1
            self._obstacle_indices = marker.indices.copy()
            self._obstacle_indptr = marker.indptr.copy()

        self._osqp_options = _osqp_options(settings)
        self._refinement_overrides = _refinement_overrides(settings)
        self._solver = OsqpSolver()
        self._options = SolverOptions()
        self._refinement_options = SolverOptions()
        solver_id = self._solver.id()
        for name, value in self._osqp_options.items():
            self._options.SetOption(solver_id, name, value)
        for name, value in {**self._osqp_options, **self._refinement_overrides}.items():
            self._refinement_options.SetOption(solver_id, name, value)
        self._workspace: _OsqpWorkspace | None = None
        self._program_update: tuple[Any, Any, np.ndarray] | None = None
        self._previous_duals: tuple[float, np.ndarray, np.ndarray] | None = None

        self._previous: Plan | None = None
        self._last_verified: Plan | None = None
        self._hold_point: np.ndarray | None = None
        self._previous_solution: np.ndarray | None = None
        self._tick = 0
        self._fallback_count = 0
        self._build_program()

    # ----------------------------------------------------------------- construction

    def _default_error_sets(self) -> Any:
        from nerfreach.reach import Box, LinearSystem, error_sets

        s = self._settings
        estimation = Box.symmetric(
            np.array([s.estimation_error_position] * 3 + [s.estimation_error_velocity] * 3)
        )
        actuation = Box.symmetric(np.full(3, s.actuation_error))
        return error_sets(
            LinearSystem.double_integrator(3), estimation, actuation, s.time_step, s.horizon
        )

    def _make_hold_envelope(self, error_sets: Any) -> HoldEnvelope:
        """The hold's envelope, started from E(t_N) of the error sets (plus the rest
        tolerance on v_N), with the settings' estimation error at every tick."""
        s = self._settings
        N = self._horizon
        axes = np.vstack([np.eye(3), -np.eye(3)])
        position = np.asarray(error_sets.position_support(axes), dtype=float).reshape(N + 1, 6)
        r_p = np.maximum(position[N, :3], position[N, 3:])
        full_support = getattr(error_sets, "support", None)
        if callable(full_support):
            lifted = np.hstack([np.zeros((6, 3)), axes])  # velocity directions in [p; v]
            velocity = np.asarray(full_support(lifted), dtype=float).reshape(N + 1, 6)
            r_v = np.maximum(velocity[N, :3], velocity[N, 3:])
        else:  # double integrator with the settings' error boxes
            r_v = np.full(3, s.estimation_error_velocity + s.actuation_error * s.duration)
        stiffness, damping = s.hold_gains
        return hold_envelope(
            stiffness,
            damping,
            s.time_step,
            r_p,
            r_v + s.rest_tolerance,
            s.actuation_error,
            s.estimation_error_position,
            s.estimation_error_velocity,
            max_input=s.nominal_acceleration,
        )

    def _build_program(self) -> None:
        s = self._settings
        N, h, M = self._horizon, self._time_step, self._num_obstacles
        tight = s.constraint_tightening
        prog = MathematicalProgram()
        p = prog.NewContinuousVariables(N + 1, 3, "p")
        v = prog.NewContinuousVariables(N + 1, 3, "v")
        u = prog.NewContinuousVariables(N, 3, "u")
        y = prog.NewContinuousVariables(3, "y")
        e = prog.NewContinuousVariables(3, "e")
        self._num_vars = prog.num_vars()
        num_p = 3 * (N + 1)
        # Index arrays of each (row-major raveled) variable block in the decision vector.
        self._slices = {
            name: np.asarray(prog.FindDecisionVariableIndices(block.ravel()), dtype=int)
            for name, block in (("p", p), ("v", v), ("u", u), ("y", y), ("e", e))
        }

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
            _RowBlock(
                "dynamics",
                prog.AddLinearEqualityConstraint(dynamics, np.zeros(6 * N), dyn_vars),
                ((N, 6), 0),
            )
        ]

        # Initial state: bounds updated every tick.
        self._initial_binding = prog.AddBoundingBoxConstraint(
            np.zeros(6), np.zeros(6), np.concatenate([p[0], v[0]])
        )
        blocks.append(_RowBlock("initial", self._initial_binding))
        u_nom = max(s.nominal_acceleration - tight, 0.5 * s.nominal_acceleration)
        blocks.append(
            _RowBlock(
                "inputs", prog.AddBoundingBoxConstraint(-u_nom, u_nom, u.ravel()), ((N, 3), 0)
            )
        )
        if N >= 2:
            v_lim = max(s.max_speed - tight, 0.0)
            binding = prog.AddBoundingBoxConstraint(-v_lim, v_lim, v[1:N].ravel())
            blocks.append(_RowBlock("speeds", binding, ((N - 1, 3), 0)))
        blocks.append(_RowBlock("rest", prog.AddBoundingBoxConstraint(0.0, 0.0, v[N])))

        # Arena rows on every p_k.
        arena_rows = sp.kron(sp.identity(N + 1), sp.csr_matrix(self._arena_A)).tocsc()
        upper = (self._arena_limits - tight).ravel()
        binding = prog.AddLinearConstraint(
            arena_rows, np.full(upper.shape, -np.inf), upper, p.ravel()
        )
        blocks.append(_RowBlock("arena", binding, ((N + 1, len(self._arena_A)), 0)))

        # Goal point and terminal error point.
        binding = prog.AddLinearConstraint(
            self._goal_A, np.full(len(self._goal_b), -np.inf), self._goal_b, y
        )
        blocks.append(_RowBlock("goal", binding))
        binding = prog.AddLinearConstraint(
            self._error_directions,
            np.full(len(self._error_support), -np.inf),
            self._error_support,
            e,
        )
        blocks.append(_RowBlock("terminal_error", binding))

        # Obstacle rows: coefficients and bounds set each tick.
        if M:
            data = np.zeros(len(self._obstacle_perm))
            A0 = sp.csc_matrix(
                (data, self._obstacle_indices, self._obstacle_indptr),
                shape=(2 * N * M, 3 * (N + 1)),
            )
            self._obstacle_binding = prog.AddLinearConstraint(
                A0,
                np.full(2 * N * M, -np.inf),
                np.full(2 * N * M, np.inf),
                p.ravel(),
            )
            blocks.append(_RowBlock("obstacles", self._obstacle_binding, ((M, N, 2), 1)))
        else:
            self._obstacle_binding = None

        # Costs.
        eye = np.eye(3)
        if s.goal_weight > 0:
            # ||p_N + e − y||² over [p_N, e, y]
            G = np.hstack([eye, eye, -eye])
            prog.AddQuadraticCost(
                2 * s.goal_weight * G.T @ G, np.zeros(9), np.concatenate([p[N], e, y]), True
            )
        if s.running_goal_weight > 0:
            R = np.hstack([eye, -eye])
            Q = 2 * s.running_goal_weight * R.T @ R
            for k in range(1, N + 1):
                prog.AddQuadraticCost(Q, np.zeros(6), np.concatenate([p[k], y]), True)
        if s.input_weight > 0:
            prog.AddQuadraticCost(
                2 * s.input_weight * np.eye(3 * N), np.zeros(3 * N), u.ravel(), True
            )
        if s.regularization_weight > 0:
            weight = 2 * s.regularization_weight
            prog.AddQuadraticCost(weight * eye, np.zeros(3), e, True)
            prog.AddQuadraticCost(weight * eye, -weight * self._goal_center, y, True)
        if s.velocity_weight > 0:
            prog.AddQuadraticCost(
                2 * s.velocity_weight * np.eye(3 * N), np.zeros(3 * N), v[1:].ravel(), True
            )
        self._prog = prog
        self._row_blocks = blocks
        if s.solver_backend == "osqp":
            self._workspace = _OsqpWorkspace(
                prog,
                blocks,
                (self._obstacle_rows, self._obstacle_cols) if M else None,
                self._osqp_options,
            )

    # ----------------------------------------------------------------- properties

    @property
    def settings(self) -> MpcSettings:
        """The settings."""
        return self._settings

    @property
    def cspace_obstacles(self) -> list[Any]:
        """C_i = O_i ⊕ (−S), one per obstacle (uninflated)."""
        return list(self._cspace)

    @property
    def inflated_obstacles(self) -> InflatedObstacles:
        """The padded facet table with the per-segment inflated offsets."""
        return self._inflated

    @property
    def arena_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, limits)``: the arena rows ``A p_k <= limits[k]`` (untightened), k = 0..N."""
        return self._arena_A, self._arena_limits

    @property
    def terminal_error_template(self) -> tuple[np.ndarray, np.ndarray]:
        """``(D, ρ)``: the template of Π E(t_N) that the error point e keeps to."""
        return self._error_directions, self._error_support

    @property
    def error_sets(self) -> Any:
        """The error sets in use."""
        return self._error_sets

    @property
    def hold_envelope(self) -> HoldEnvelope:
        """What the fallback's position hold guarantees.

        Once a run of failed solves outlasts the last verified plan (made at ``t*``), the
        fallback holds the plan's rest point ``p_hold = p_N`` with
        ``u = clip(−k_p (p − p_hold) − k_d v, ±(u_max − w_max))`` from the measured state.
        At ``t* + N h`` the true state is ``(p_hold, v_N) + E(t_N)``; from there, with
        ``|w| <= w_max`` and the estimation error of the settings at every tick,
        ``|p_i(t) − p_hold,i| <= position_bound_i`` for all later t (when
        ``saturation_free``). The last segment of every plan is inflated by that box too
        (``hold_terminal_margin``), so ``p_hold`` plus the box clears every obstacle and
        the arena: the robot stays collision-free for as long as the hold lasts."""
        return self._hold_envelope

    @property
    def last_verified_plan(self) -> Plan | None:
        """The last plan that passed the exact check (None before the first)."""
        return self._last_verified

    @property
    def fallback_count(self) -> int:
        """How many ticks returned a fallback plan."""
        return self._fallback_count

    @property
    def tick_count(self) -> int:
        """How many times ``solve`` was called."""
        return self._tick

    @property
    def previous_plan(self) -> Plan | None:
        """The last plan returned."""
        return self._previous

    @property
    def program(self) -> MathematicalProgram:
        """The MathematicalProgram (for inspection), holding the last tick's coefficients
        and bounds; it is the single definition of the QP that both backends solve."""
        if self._program_update is not None:
            self._update_program(*self._program_update)
            self._program_update = None
        return self._prog

    @property
    def solver_backend(self) -> str:
        """``"osqp"`` (persistent workspace) or ``"drake"`` (Drake's OsqpSolver)."""
        return self._settings.solver_backend

    def reset(self) -> None:
        """Forgets the previous plan (the next tick starts from the initial guess)."""
        self._previous = None
        self._last_verified = None
        self._hold_point = None
        self._previous_solution = None
        self._previous_duals = None

    # ----------------------------------------------------------------- the tick

    def active_obstacles(self, position: np.ndarray) -> np.ndarray:
        """``(M,)`` bool: False for obstacles that the horizon cannot reach from ``position``."""
        if self._num_obstacles == 0:
            return np.zeros(0, dtype=bool)
        heights = self._inflated.normals @ np.asarray(position, dtype=float)
        return ~np.any(heights > self._cull_threshold, axis=1)

    def initial_state_violations(self, state: np.ndarray) -> list[str]:
        """Names of the segment-0 constraints that ``state`` itself violates (its position
        is fixed, so any of these makes the QP infeasible). Empty means a valid start."""
        state = self._check_state(state)
        position = state[:3]
        problems = []
        arena_slack = self._arena_limits[0] - self._arena_A @ position
        if np.any(arena_slack < 0):
            problems.append(f"arena (by {-arena_slack.min():.4g} m)")
        if self._num_obstacles:
            heights = self._inflated.normals @ position - self._inflated.offsets[0]
            best = heights.max(axis=1)
            for i in np.flatnonzero(best < 0):
                problems.append(f"obstacles[{i}] (by {-best[i]:.4g} m)")
        return problems

    def _check_state(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=float)
        if state.shape != (6,) or not np.all(np.isfinite(state)):
            raise NerfreachError(f"state: expected 6 finite numbers [p; v], got {state.shape}")
        return state

    def _shifted(self, plan: Plan, shift: int) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1, 6) and inputs (N, 3) of ``plan`` advanced by ``shift`` steps,
        padded with zero input (exact rollout)."""
        N = self._horizon
        shift = min(max(shift, 0), N)
        inputs = np.vstack([plan.inputs[shift:], np.zeros((shift, 3))])
        start = np.concatenate([plan.positions[shift], plan.velocities[shift]])
        return rollout(start, inputs, self._time_step), inputs

    def _shift_of(self, time: float) -> int:
        assert self._previous is not None
        return int(round((time - self._previous.times[0]) / self._time_step))

    def _reference(self, state: np.ndarray, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference positions (N+1, 3) for the facet selection and a warm start vector."""
        N, h = self._horizon, self._time_step
        guess = np.zeros(self._num_vars)
        sl = self._slices
        if self._previous is not None and self._shift_of(time) >= 0:
            states, inputs = self._shifted(self._previous, self._shift_of(time))
            positions = states[:, :3].copy()
            guess[sl["v"]] = states[:, 3:].ravel()
            guess[sl["u"]] = inputs.ravel()
            if self._previous_solution is not None:
                guess[sl["y"]] = self._previous_solution[sl["y"]]
                guess[sl["e"]] = self._previous_solution[sl["e"]]
            else:
                guess[sl["y"]] = self._goal_center
        else:
            positions = np.repeat(state[None, :3], N + 1, axis=0)
            if self._settings.initial_guess == "straight":
                offset = self._goal_center - state[:3]
                distance = float(np.linalg.norm(offset))
                if distance > 0:
                    reach = 0.5 * self._settings.max_speed * h * np.arange(N + 1)
                    fraction = np.minimum(1.0, reach / distance)
                    positions = state[:3] + fraction[:, None] * offset
            guess[sl["y"]] = self._goal_center
        positions[0] = state[:3]
        guess[sl["p"]] = positions.ravel()
        guess[sl["v"][:3]] = state[3:]
        return positions, guess

    def solve(self, state: np.ndarray, time: float = 0.0) -> Plan:
        """Plans from ``state`` (``[p; v]``, shape (6,)) at absolute time ``time`` (s).

        Returns a verified plan, or the fallback (the last verified plan shifted, then a
        position hold; see the module docstring) with ``fallback=True``. Consecutive calls
        are expected ``time_step`` apart; the shift of a plan is
        ``round((time − plan.times[0]) / time_step)``.
        """
        start = _time.perf_counter()
        state = self._check_state(state)
        time = float(time)
        s = self._settings
        N, M, h = self._horizon, self._num_obstacles, self._time_step
        if self._previous is not None and self._shift_of(time) < 0:
            self.reset()
        tick = self._tick
        self._tick += 1

        reference, guess = self._reference(state, time)
        active = self.active_obstacles(state[:3])
        selection = select_separating_facets(self._inflated, reference)

        if self._rebuild_each_tick:
            self._build_program()
        coefficients = lower = None
        if M:
            # Rows 2(iN + k) + s hold a_ik^T p_{k+s}: coefficients in (i, k, s, d) order.
            coefficients = np.broadcast_to(
                selection.normals.transpose(1, 0, 2)[:, :, None, :], (M, N, 2, 3)
            ).ravel()
            lower = np.repeat(selection.offsets.T, 2, axis=1) + s.constraint_tightening
            lower[~active] = -np.inf
            lower = lower.ravel()
        workspace = self._workspace
        if workspace is None:
            self._update_program(coefficients, lower, state)
        else:
            # The program itself is brought up to date only when it is looked at.
            self._program_update = (coefficients, lower, state)
            if M:
                workspace.set_obstacle_coefficients(coefficients)
                workspace.lower[workspace.block_rows["obstacles"]] = lower
            initial_rows = workspace.block_rows["initial"]
            workspace.lower[initial_rows] = state
            workspace.upper[initial_rows] = state

        facets = np.where(active[None, :], selection.indices, -1)
        status = ""
        solver_ms = 0.0
        iterations = -1
        plan: Plan | None = None
        if self._failure_injector is not None and self._failure_injector(tick):
            status = "injected failure"
        else:
            solve_start = _time.perf_counter()
            answer = self._solve_qp(guess, time, selection.indices, active)
            iterations = answer.iterations
            outcome, status = self._checked(answer, state, selection, active)
            if (
                outcome is None
                and s.refinement_iterations > 0
                and answer.solution is not None
                and (answer.solved or answer.iteration_limit)
            ):
                # The answer is not usable as it stands (typically a row violated by about the
                # solver tolerance, see ``MpcSettings.refinement_iterations``): continue from
                # it at a tighter tolerance, with polishing, and check again.
                refined = self._solve_qp(guess, time, selection.indices, active, answer)
                iterations += max(refined.iterations, 0)
                outcome, refined_status = self._checked(refined, state, selection, active)
                if outcome is None:
                    status = f"{status}; refinement: {refined_status}"
                else:
                    answer, status = refined, f"refined; {refined_status}"
            solver_ms = 1e3 * (_time.perf_counter() - solve_start)
            if outcome is not None:
                states, inputs = outcome
                plan = Plan(
                    success=True,
                    positions=states[:, :3],
                    velocities=states[:, 3:],
                    inputs=inputs,
                    times=time + h * np.arange(N + 1),
                    solve_ms=1e3 * (_time.perf_counter() - start),
                    fallback=False,
                    cost=answer.cost,
                    separating_facets=facets,
                    separating_normals=selection.normals,
                    separating_offsets=selection.offsets,
                    active_obstacles=active,
                    status=status,
                    solver_ms=solver_ms,
                    iterations=iterations,
                )
                self._previous_solution = answer.solution
                self._last_verified = plan
                self._hold_point = None
                if answer.duals is not None:
                    self._previous_duals = (
                        time,
                        answer.duals,
                        selection.indices.copy(),
                        active.copy(),
                    )
        if plan is None:
            plan = self._fallback(state, time, start, status, solver_ms, iterations)
        self._previous = plan
        return plan

    def _checked(
        self, answer: _QpAnswer, state: np.ndarray, selection: Any, active: np.ndarray
    ) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
        """``((states, inputs), status)`` when the answer's exact rollout passes every check,
        else ``(None, why)``. The inputs are clipped to U ⊖ W and rolled out from ``state``."""
        s = self._settings
        N, h = self._horizon, self._time_step
        accepted = answer.solution is not None and (
            answer.solved or (s.accept_iteration_limit and answer.iteration_limit)
        )
        if not accepted:
            return None, f"solver: {answer.status}"
        inputs = answer.solution[self._slices["u"]].reshape(N, 3)
        # Remove the solver's residual in v_N = v_0 + h Σ u_k (spread evenly; the QP's input
        # bounds are tightened so this stays inside U ⊖ W), then clip.
        residual = state[3:] + h * inputs.sum(axis=0)
        inputs = np.clip(
            inputs - residual / (N * h), -s.nominal_acceleration, s.nominal_acceleration
        )
        states = rollout(state, inputs, h)
        problems = self._violations(states, inputs, selection, active)
        if problems:
            return None, "check failed: " + "; ".join(problems[:3])
        return (states, inputs), ("solved" if answer.solved else "iteration limit; checked")

    def _update_program(
        self, coefficients: np.ndarray | None, lower: np.ndarray | None, state: np.ndarray
    ) -> None:
        """Writes a tick's obstacle rows and initial state into the MathematicalProgram."""
        N, M = self._horizon, self._num_obstacles
        if M:
            A = sp.csc_matrix(
                (coefficients[self._obstacle_perm], self._obstacle_indices, self._obstacle_indptr),
                shape=(2 * N * M, 3 * (N + 1)),
            )
            self._obstacle_binding.evaluator().UpdateCoefficients(
                A, lower, np.full(2 * N * M, np.inf)
            )
        self._initial_binding.evaluator().set_bounds(state, state)

    def _solve_qp(
        self,
        guess: np.ndarray,
        time: float,
        facets: np.ndarray,
        active: np.ndarray,
        refine: _QpAnswer | None = None,
    ) -> _QpAnswer:
        """Solves the tick's QP with the configured backend; with ``refine`` (an earlier
        answer of this tick), the refinement solve: warm-started from it, at
        ``refinement_tolerance`` with polishing."""
        workspace = self._workspace
        if workspace is None:
            options = self._options if refine is None else self._refinement_options
            result = self._solver.Solve(self._prog, guess, options)
            try:
                iterations = int(result.get_solver_details().iter)
            except Exception:  # pragma: no cover - details always exist for OSQP
                iterations = -1
            outcome = result.get_solution_result()
            return _QpAnswer(
                solution=result.GetSolution(),
                duals=None,
                cost=float(result.get_optimal_cost()),
                iterations=iterations,
                solved=result.is_success(),
                iteration_limit=outcome == SolutionResult.kIterationLimit,
                status=outcome.name,
            )
        if refine is not None:
            return workspace.solve(refine.solution, refine.duals, self._refinement_overrides)
        if not self._settings.warm_start:
            return workspace.solve(None, None)
        return workspace.solve(guess, self._shifted_duals(time, facets, active))

    def _shifted_duals(
        self, time: float, facets: np.ndarray, active: np.ndarray
    ) -> np.ndarray | None:
        """The last solve's duals moved to ``time``; an obstacle row's dual is kept only where
        the same facet of the same (active) obstacle is imposed again."""
        if self._previous_duals is None or self._workspace is None:
            return None
        N = self._horizon
        then, duals, old_facets, old_active = self._previous_duals
        shift = int(round((time - then) / self._time_step))
        if shift < 0 or shift > N:
            return None
        shifted = self._workspace.shift_duals(duals, shift)
        if self._num_obstacles:
            moved = np.full_like(old_facets, -2)
            moved[: N - shift] = old_facets[shift:]
            keep = (moved == facets) & (active & old_active)[None, :]  # (N, M)
            rows = self._workspace.block_rows["obstacles"]
            shifted[rows] *= np.repeat(keep.T, 2, axis=1).ravel()
        return shifted

    def _fallback(
        self,
        state: np.ndarray,
        time: float,
        start: float,
        status: str,
        solver_ms: float,
        iterations: int,
    ) -> Plan:
        """The last verified plan shifted to ``time`` while it lasts, then a position hold at
        its rest point (see ``hold_envelope``); a hold at the current position when no plan
        was ever verified."""
        self._fallback_count += 1
        N, M, h = self._horizon, self._num_obstacles, self._time_step
        verified = self._last_verified
        shift = -1
        if verified is not None:
            shift = int(round((time - verified.times[0]) / h))
        hold_point = None
        if verified is not None and 0 <= shift < N:
            states, inputs = self._shifted(verified, shift)
            status = f"{status}; fallback: last verified plan shifted by {shift}"
        elif verified is not None and shift >= N:
            hold_point = verified.positions[-1].copy()
            states, inputs = self._hold_rollout(state, hold_point)
            status = (
                f"{status}; fallback: position hold at the last verified plan's rest point, "
                f"{shift - N} ticks past its end"
            )
        else:
            if self._hold_point is None:
                self._hold_point = state[:3].copy()
            hold_point = self._hold_point.copy()
            states, inputs = self._hold_rollout(state, hold_point)
            status = f"{status}; fallback: no verified plan, position hold"
        if verified is not None and shift >= 0:
            step = min(shift, N)

            def pad(array: np.ndarray) -> np.ndarray:
                rest = np.repeat(array[-1:], step, axis=0)
                return np.concatenate([array[step:], rest], axis=0)

            facets = pad(verified.separating_facets)
            normals = pad(verified.separating_normals)
            offsets = pad(verified.separating_offsets)
            active = verified.active_obstacles.copy()
        else:
            facets = np.full((N, M), -1)
            normals = np.zeros((N, M, 3))
            offsets = np.full((N, M), -np.inf)
            active = np.zeros(M, dtype=bool)
        return Plan(
            success=False,
            positions=states[:, :3],
            velocities=states[:, 3:],
            inputs=inputs,
            times=time + h * np.arange(N + 1),
            solve_ms=1e3 * (_time.perf_counter() - start),
            fallback=True,
            cost=float("nan"),
            separating_facets=facets,
            separating_normals=normals,
            separating_offsets=offsets,
            active_obstacles=active,
            status=status,
            solver_ms=solver_ms,
            iterations=iterations,
            hold_point=hold_point,
        )

    def _hold_rollout(
        self, state: np.ndarray, hold_point: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1, 6) and inputs (N, 3) of the hold law in closed loop from ``state``
        (nominal: no error); only ``inputs[0]``, the law at the measured state, is applied."""
        s = self._settings
        N, h = self._horizon, self._time_step
        stiffness, damping = s.hold_gains
        states = np.empty((N + 1, 6))
        inputs = np.empty((N, 3))
        states[0] = state
        for k in range(N):
            inputs[k] = hold_input(
                states[k], hold_point, stiffness, damping, s.nominal_acceleration
            )
            states[k + 1] = rollout(states[k], inputs[k][None], h)[-1]
        return states, inputs

    def _violations(
        self, states: np.ndarray, inputs: np.ndarray, selection: Any, active: np.ndarray
    ) -> list[str]:
        """Exact check of a rolled-out plan against the untightened constraints."""
        s = self._settings
        positions, velocities = states[:, :3], states[:, 3:]
        problems = []
        if not np.isfinite(states).all():
            return ["non-finite plan"]
        if np.abs(inputs).max() > s.nominal_acceleration:
            problems.append("input bound")
        if np.abs(velocities[1:]).max() > s.max_speed:
            problems.append("speed bound")
        rest = np.abs(velocities[-1]).max()
        if rest > s.rest_tolerance:
            problems.append(f"terminal rest ({rest:.3g} m/s)")
        arena = (positions @ self._arena_A.T - self._arena_limits).max()
        if arena > 0:
            problems.append(f"arena (by {arena:.3g} m)")
        if self._num_obstacles and active.any():
            # heights[k, i, s] = a_ki^T p_{k+s}: both ends of every segment, one batched product.
            ends = np.stack((positions[:-1], positions[1:]), axis=2)  # (N, 3, 2)
            heights = np.matmul(selection.normals, ends)  # (N, M, 2)
            slack = np.minimum(heights[..., 0], heights[..., 1]) - selection.offsets
            worst = slack[:, active].min()
            if worst < 0:
                problems.append(f"separating half-space (by {-worst:.3g} m)")
        return problems
