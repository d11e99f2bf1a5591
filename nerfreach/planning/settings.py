"""Settings and plans of the reachable-set MPC (DESIGN §6).

``MpcSettings`` configures an ``MpcProblem`` (immutable, validated field by field; named
presets in ``MPC_PRESETS``, ``MpcSettings.preset(name, **overrides)``). The settings are pure
data: whether the fallback's hold can saturate under their error boxes needs their reachable
sets and is checked where those exist (``nerfreach.planning.safety.hold_guarantee``: by
``MpcProblem`` and when a scenario is resolved). ``OSQP_OPTION_NAMES`` are the option names
accepted in ``MpcSettings.solver_options``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal, get_args

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.planning.qp.backends import BACKEND_NAMES
from nerfreach.planning.safety.hold import hold_spectral_radius
from nerfreach.reach import Box, ErrorSets, LinearSystem, error_sets

__all__ = [
    "MPC_MODES",
    "MPC_PRESETS",
    "OSQP_OPTION_NAMES",
    "SOLVER_BACKENDS",
    "InitialGuess",
    "MpcMode",
    "MpcSettings",
    "SolverBackend",
]


MpcMode = Literal["facets", "corridor"]
InitialGuess = Literal["rest", "straight"]
SolverBackend = Literal["osqp", "drake", "cvxpy"]

MPC_MODES: tuple[str, ...] = get_args(MpcMode)
"""The values of ``MpcSettings.mode``."""
SOLVER_BACKENDS: tuple[str, ...] = get_args(SolverBackend)
"""The values of ``MpcSettings.solver_backend``."""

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
    """Weight of ||p_N − c_G||²: the nominal plan's end to G's Chebyshev centre c_G
    (``nerfreach.planning.mpc.goal_point``; the distance from the terminal reachable set to G
    left a dead zone as wide as the terminal tube, where nothing held the robot in G)."""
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
    """Weight of ||e||² + ||y − c_G||². e enters no other cost and y only the running goal
    terms, so without it (e, y) are not unique; the small pull makes the QP strictly convex
    in them and prefers the goal's centre among equally good plans."""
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
    initial_guess: InitialGuess = "rest"
    """Reference path at the first tick: "rest" (stay at the start: always feasible when the
    start is) or "straight" (straight line toward the goal's center)."""
    solver_tolerance: float = 1e-3
    """OSQP eps_abs and eps_rel."""
    max_iterations: int = 400
    """OSQP max_iter."""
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
    solver_backend: SolverBackend = "osqp"
    """"osqp": the ``osqp`` package with one persistent workspace, set up once from the
    MathematicalProgram's matrices and updated in place each tick (bounds and the obstacle
    rows' coefficients), warm-started from the shifted previous primal and dual solution.
    "drake": Drake's ``OsqpSolver`` on the MathematicalProgram (Drake 1.51 sets OSQP up anew
    on every solve and ignores the initial guess). "cvxpy": ``nerfreach.planning.qp.cvxpy_backend``
    on the same stacked matrices as the workspace. All solve the same QP."""
    backend: str = "daqp"
    """The QP's solver. One of ``nerfreach.planning.qp.BACKEND_NAMES`` ("daqp", the default:
    an exact active-set solver; "piqp", "osqp", "drake-clarabel", "drake-osqp", "cvxpy")
    answers the condensed QP (the inputs the only variables;
    ``nerfreach.planning.mpc.condensed_solver``); "program": the uncondensed
    MathematicalProgram with ``solver_backend`` and its OSQP options (``solver_tolerance``,
    ``max_iterations``, the refinement, ``solver_options``, ``warm_start``), which the
    condensed backends do not read. The exact check and the fallback are the same for
    every backend."""
    warm_start: bool = True
    """Warm-start the "osqp" backend from the shifted previous solution (False: each tick
    starts from zero; for comparison). Drake's OsqpSolver ignores initial guesses."""

    mode: MpcMode = "facets"
    """How obstacles enter the QP. "facets": per obstacle and segment, the facet of the
    inflated C-space obstacle that best separates the previous plan (the paper's form,
    DESIGN §6). "corridor": the rows of convex free regions along a route (DESIGN §6b),
    independent of the obstacle count; without regions (no route), those of "facets"."""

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
            self.solver_backend in SOLVER_BACKENDS,
            "solver_backend",
            " or ".join(f'"{b}"' for b in SOLVER_BACKENDS),
        )
        check(isinstance(self.warm_start, bool), "warm_start", "True or False")
        check(
            self.backend in ("program", *BACKEND_NAMES),
            "backend",
            '"program" or one of ' + ", ".join(f'"{b}"' for b in BACKEND_NAMES),
        )
        check(self.mode in MPC_MODES, "mode", " or ".join(f'"{m}"' for m in MPC_MODES))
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

    def default_error_sets(self) -> ErrorSets:
        """The error sets of the settings' boxes: E0 with half widths
        ``estimation_error_position`` / ``estimation_error_velocity``, W with
        ``actuation_error``, for the 3-D double integrator over the horizon."""
        estimation = Box.symmetric(
            np.array([self.estimation_error_position] * 3 + [self.estimation_error_velocity] * 3)
        )
        actuation = Box.symmetric(np.full(3, self.actuation_error))
        return error_sets(
            LinearSystem.double_integrator(3), estimation, actuation, self.time_step, self.horizon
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
