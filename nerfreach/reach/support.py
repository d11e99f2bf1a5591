"""Support function of the reachable set R(t) of ``x' = A x + B u``, ``x(0) in X0``, ``u in U``.

For a direction ``l`` (Varaiya 2000; DESIGN section 4)::

    rho_R(t)(l) = rho_X0(Phi(t, 0)^T l) + int_0^t rho_U(B(s)^T Phi(t, s)^T l) ds,

with, for a box ``U = [lo, up]``, ``rho_U(w) = sum_i max(w_i lo_i, w_i up_i)``.

Three ways to evaluate it:

* ``"closed_form"`` (LTI with ``A^2 = 0``, e.g. the double integrator): ``Phi(r) = I + A r``,
  so ``w(r) = B^T Phi(r)^T l = w0 + r w1`` is affine in the time to go ``r = t - s`` and each
  term ``max(lo_i w_i, up_i w_i) = c_i w_i + h_i |w_i|`` integrates exactly; ``|w_i|`` is
  split at its root when ``w_i`` changes sign on ``[0, t]``.
* ``"quadrature"`` (any LTI): ``Phi(r) = expm(A r)``; the kinks of the integrand (sign changes
  of ``w_i(r)``, bracketed on a grid with ``||A|| dr <= 1/2`` and refined by the Illinois
  method) are breakpoints, and each smooth piece is integrated by 10-point Gauss-Legendre.
* ``"ode"`` (LTV, or LTI for checks): the costate ``c' = -A(s)^T c``, ``c(t) = l``, integrated
  backwards by ``scipy.integrate.solve_ivp`` (DOP853, dense output). The input integral is
  Gauss-Legendre between the kinks of ``rho_U(B^T c)``, found on a grid sized from the
  dynamics (:func:`ltv_grid`: at least 16 points per period of the fastest mode, the largest
  ``|eigenvalue|`` of ``A(s)``) and verified by refining it until no new sign change appears
  (:func:`ltv_sign_changes`). The value is computed at two tolerances; the finer one is
  rounded outward by their difference (an a-posteriori bound on the integrator's error, as
  the coarse error dominates the fine one), so it never comes out under the exact support.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.integrate
import scipy.linalg

from nerfreach.errors import NerfreachError
from nerfreach.geometry.validation import as_directions, as_time
from nerfreach.reach.sets import Box, check_set, set_support
from nerfreach.reach.systems import LinearSystem, TimeVaryingSystem

METHODS = ("auto", "closed_form", "quadrature", "ode")
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(10)
ODE_RTOL = 1e-10
ODE_ATOL = 1e-12


def box_support(lower: np.ndarray, upper: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``rho_[lower, upper](w) = <w, c> + <|w|, h>`` over the last axis of ``W``."""
    return W @ ((lower + upper) / 2.0) + np.abs(W) @ ((upper - lower) / 2.0)


def affine_input_integral(
    W0: np.ndarray, W1: np.ndarray, t, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """Exact ``int_0^t rho_[lower, upper](W0 + r W1) dr`` over the last axis (broadcasting).

    ``max(lo w, up w) = c w + h |w|`` with ``c, h`` the box centre and half width; ``w`` is affine
    in ``r``, so ``int |w| = t (|w(0)| + |w(t)|) / 2`` without a sign change and
    ``t (w(0)^2 + w(t)^2) / (2 (|w(0)| + |w(t)|))`` with one.
    """
    t = np.asarray(t, dtype=np.float64)
    end = W0 + t * W1
    start_abs = np.abs(W0)
    end_abs = np.abs(end)
    total = start_abs + end_abs
    absolute = t * total / 2.0
    crossing = W0 * end < 0.0
    if crossing.any():
        safe_total = np.where(crossing, total, 1.0)
        absolute = np.where(crossing, t * (W0 * W0 + end * end) / (2.0 * safe_total), absolute)
    center = (lower + upper) / 2.0
    half = (upper - lower) / 2.0
    return (t * (W0 + end) / 2.0) @ center + absolute @ half


def check_input_set(input_set, input_dim: int) -> Box:
    """Checks that the input set is a Box of dimension ``input_dim``."""
    if not isinstance(input_set, Box):
        raise NerfreachError(f"input_set: expected a Box, got {type(input_set).__name__}")
    if input_set.dim != input_dim:
        raise NerfreachError(f"input_set: expected dimension {input_dim}, got {input_set.dim}")
    return input_set


def check_system(system) -> LinearSystem | TimeVaryingSystem:
    """Checks that ``system`` is a LinearSystem or a TimeVaryingSystem."""
    if not isinstance(system, (LinearSystem, TimeVaryingSystem)):
        raise NerfreachError(
            f"system: expected a LinearSystem or TimeVaryingSystem, got {type(system).__name__}"
        )
    return system


def resolve_method(system, method: str) -> str:
    """Picks the evaluation method for ``"auto"`` and checks an explicit one fits the system."""
    if method not in METHODS:
        raise NerfreachError(f"method: expected one of {METHODS}, got {method!r}")
    if isinstance(system, TimeVaryingSystem):
        if method not in ("auto", "ode"):
            raise NerfreachError(f"method: a TimeVaryingSystem needs 'ode', got {method!r}")
        return "ode"
    if method == "auto":
        return "closed_form" if system.is_nilpotent else "quadrature"
    if method == "closed_form" and not system.is_nilpotent:
        raise NerfreachError("method: 'closed_form' needs A @ A == 0 (e.g. a double integrator)")
    return method


# --- general LTI: kinks and Gauss-Legendre quadrature ----------------------------------------


def batch_expm(matrices: np.ndarray) -> np.ndarray:
    """``expm`` of each matrix in a (q, n, n) stack, vectorised.

    Scaling and squaring with one scale for the whole stack (every scaled matrix has 1-norm
    <= 1/4) and a degree-18 Taylor polynomial (truncation below 1e-28 relative), evaluated by
    Horner's rule with batched products; ``scipy.linalg.expm`` loops in Python per matrix.
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    if matrices.shape[0] == 0:
        return matrices.copy()
    norm = float(np.abs(matrices).sum(axis=-2).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    scaled = matrices / (2.0**squarings)
    identity = np.eye(matrices.shape[-1])
    result = identity + scaled / 18.0
    for degree in range(17, 0, -1):
        result = identity + (scaled @ result) / degree
    for _ in range(squarings):
        result = result @ result
    return result


def transitions(A: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``expm(A r)`` for each ``r`` in ``times``: (q, n, n)."""
    times = np.asarray(times, dtype=np.float64)
    return batch_expm(A[None, :, :] * times[:, None, None])


def input_weights(A: np.ndarray, B: np.ndarray, L: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``w(r) = B^T expm(A r)^T l`` for each time to go ``r`` and direction row ``l``: (q, k, m)."""
    return (L @ transitions(A, times)) @ B


def refine_roots(
    function, left: np.ndarray, right: np.ndarray, f_left: np.ndarray, f_right: np.ndarray
) -> np.ndarray:
    """Vectorised Illinois (regula falsi) for roots bracketed by ``f_left * f_right < 0``.

    ``function(r)`` evaluates all brackets' functions at their own points ``r`` (b,) -> (b,).
    """
    left, right = left.copy(), right.copy()
    f_left, f_right = f_left.copy(), f_right.copy()
    side = np.zeros(left.shape, dtype=np.int8)
    scale = np.maximum(np.abs(right - left).max(initial=0.0), 1e-300)
    for _ in range(60):
        point = (left * f_right - right * f_left) / (f_right - f_left)
        point = np.clip(point, np.minimum(left, right), np.maximum(left, right))
        value = function(point)
        move_right = value * f_right < 0.0  # root in [point, right]
        left = np.where(move_right, point, left)
        f_left = np.where(move_right, value, f_left)
        right = np.where(move_right, right, point)
        f_right = np.where(move_right, f_right, value)
        # Illinois: halve the stale end's value when the same end stays twice.
        stale_left = (~move_right) & (side == -1)
        stale_right = move_right & (side == 1)
        f_left = np.where(stale_left, f_left / 2.0, f_left)
        f_right = np.where(stale_right, f_right / 2.0, f_right)
        side = np.where(move_right, 1, -1).astype(np.int8)
        exact = value == 0.0
        left = np.where(exact, point, left)
        right = np.where(exact, point, right)
        if np.all(np.abs(right - left) <= 1e-15 * scale + 4e-16 * np.abs(left)):
            break
    return (left + right) / 2.0


def kinks(
    A: np.ndarray, B: np.ndarray, L: np.ndarray, grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times to go in ``grid``'s span where some ``w_i(r)`` changes sign between grid points.

    The grid is verified by refinement: it is doubled (midpoints added) until the doubled
    grid brackets exactly the sign changes of the one before (as :func:`ltv_sign_changes`).

    Returns:
        ``(roots, direction_index, component_index)``, each (b,).
    """
    W = input_weights(A, B, L, grid)  # (q, k, m)
    for _ in range(MAX_REFINEMENTS):
        finer = np.empty(2 * grid.size - 1)
        finer[0::2] = grid
        finer[1::2] = (grid[:-1] + grid[1:]) / 2.0
        finer_W = np.empty((finer.size,) + W.shape[1:])
        finer_W[0::2] = W
        finer_W[1::2] = input_weights(A, B, L, finer[1::2])
        settled = np.count_nonzero(W[:-1] * W[1:] < 0.0) == np.count_nonzero(
            finer_W[:-1] * finer_W[1:] < 0.0
        )
        if settled:
            break
        grid, W = finer, finer_W
    else:
        raise NerfreachError(
            f"system: the input switches did not settle after {MAX_REFINEMENTS} grid doublings"
        )
    interval, direction, component = np.nonzero(W[:-1] * W[1:] < 0.0)
    if interval.size == 0:
        return np.zeros(0), direction, component
    rows = L[direction]  # (b, n)
    columns = B[:, component].T  # (b, n)

    def evaluate(points: np.ndarray) -> np.ndarray:
        Phi = transitions(A, points)  # (b, n, n)
        return np.einsum("bi,bij,bj->b", rows, Phi, columns)

    roots = refine_roots(
        evaluate,
        grid[interval],
        grid[interval + 1],
        W[interval, direction, component],
        W[interval + 1, direction, component],
    )
    return roots, direction, component


def kink_times(A: np.ndarray, B: np.ndarray, L: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Times to go in ``grid``'s span where some ``w_i(r)`` (some direction) changes sign."""
    return kinks(A, B, L, grid)[0]


def uniform_grid(A: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The sorted ``times`` (must hold 0) subdivided so that each step has ``||A|| dr <= 1/2``."""
    norm = float(np.linalg.norm(A, 2))
    points = [times[:1]]
    for start, stop in zip(times[:-1], times[1:], strict=True):
        pieces = max(1, math.ceil((stop - start) * norm * 2.0))
        points.append(np.linspace(start, stop, pieces + 1)[1:])
    return np.concatenate(points)


def cumulative_input_integral(
    A: np.ndarray,
    B: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    L: np.ndarray,
    times: np.ndarray,
) -> np.ndarray:
    """``int_0^tau rho_U(B^T expm(A r)^T l) dr`` for each sorted ``tau`` in ``times``: (q, k).

    ``times`` must start at 0. The integrand is analytic between its kinks, so Gauss-Legendre
    on the pieces between grid points and kinks is accurate to rounding for ``||A|| dr <= 1/2``.
    """
    times = np.asarray(times, dtype=np.float64)
    grid = uniform_grid(A, times)
    breaks = np.union1d(grid, kink_times(A, B, L, grid))
    starts, stops = breaks[:-1], breaks[1:]
    keep = stops > starts
    starts, stops = starts[keep], stops[keep]
    half = (stops - starts) / 2.0
    nodes = (starts + half)[:, None] + half[:, None] * _GAUSS_NODES[None, :]  # (p, 10)
    values = box_support(lower, upper, input_weights(A, B, L, nodes.ravel()))  # (p*10, k)
    values = values.reshape(nodes.shape + (L.shape[0],))
    pieces = np.einsum("pgk,g,p->pk", values, _GAUSS_WEIGHTS, half)
    cumulative = np.vstack([np.zeros((1, L.shape[0])), np.cumsum(pieces, axis=0)])
    ends = np.concatenate([starts[:1], stops])
    index = np.searchsorted(ends, times)
    index = np.clip(index, 0, ends.size - 1)
    return cumulative[index]


# --- LTV: costate ODE --------------------------------------------------------------------------

# Grid points per period of the fastest mode: sign changes of a sinusoid at frequency
# ``omega`` are pi / omega apart, so each such gap holds 8 grid intervals.
POINTS_PER_PERIOD = 16
# Eigenvalue samples of A(s) over [0, t] that size the grid.
EIGENVALUE_SAMPLES = 33
# Refinement doublings before giving up on a stable set of sign changes.
MAX_REFINEMENTS = 12
# The fine tolerance is this factor below ODE_RTOL / ODE_ATOL.
FINE_TOLERANCE_FACTOR = 1e-2


def ltv_grid(system: TimeVaryingSystem, t: float, minimum: int = 200) -> np.ndarray:
    """A uniform grid on ``[0, t]`` fine enough for the fastest mode of ``A(s)``.

    The largest ``|eigenvalue|`` (and the 2-norm, for non-normal growth) of ``A(s)`` at
    :data:`EIGENVALUE_SAMPLES` times bounds the rate ``omega`` at which the costate turns;
    the grid has ``max(minimum, POINTS_PER_PERIOD * omega t / (2 pi))`` intervals.
    """
    samples = np.linspace(0.0, t, EIGENVALUE_SAMPLES)
    rate = 0.0
    for s in samples:
        A = np.asarray(system.A(float(s)), dtype=np.float64)
        rate = max(rate, float(np.abs(np.linalg.eigvals(A)).max()), float(np.linalg.norm(A, 2)))
    intervals = max(int(minimum), math.ceil(POINTS_PER_PERIOD * rate * t / (2.0 * math.pi)))
    return np.linspace(0.0, t, intervals + 1)


def ltv_sign_changes(weights, t: float, grid: np.ndarray, verify: bool = True):
    """Sign changes of every ``w_i`` of every direction on ``[0, t]``, verified by refinement.

    Args:
        weights: ``taus (q,) -> (q, k, m)`` the switching functions ``w(s) = B(s)^T c(s)``.
        t: the final time.
        grid: the starting grid (:func:`ltv_grid`).
        verify: double the grid until it settles; False takes ``grid`` as already verified
            (e.g. by the same switching functions at another tolerance).

    Returns:
        ``(roots, direction_index, component_index)`` (each (b,)) and the verified grid. The
        grid is doubled until the doubled grid brackets exactly the same sign changes.

    Raises:
        NerfreachError: when :data:`MAX_REFINEMENTS` doublings do not settle.
    """
    values = weights(grid)
    for _ in range(MAX_REFINEMENTS if verify else 0):
        finer = np.empty(2 * grid.size - 1)
        finer[0::2] = grid
        finer[1::2] = (grid[:-1] + grid[1:]) / 2.0
        finer_values = np.empty((finer.size,) + values.shape[1:])
        finer_values[0::2] = values
        finer_values[1::2] = weights(finer[1::2])
        coarse_count = int(np.count_nonzero(values[:-1] * values[1:] < 0.0))
        fine_count = int(np.count_nonzero(finer_values[:-1] * finer_values[1:] < 0.0))
        grid, values = finer, finer_values
        if fine_count == coarse_count:
            break
    else:
        if verify:
            raise NerfreachError(
                f"system: the input switches did not settle after {MAX_REFINEMENTS} grid doublings"
            )
    interval, direction, component = np.nonzero(values[:-1] * values[1:] < 0.0)
    if interval.size == 0:
        return (np.zeros(0), direction, component), grid

    def evaluate(points: np.ndarray) -> np.ndarray:
        return weights(points)[np.arange(points.size), direction, component]

    roots = refine_roots(
        evaluate,
        grid[interval],
        grid[interval + 1],
        values[interval, direction, component],
        values[interval + 1, direction, component],
    )
    return (roots, direction, component), grid


def costate_weights(system: TimeVaryingSystem, solution, k: int, n: int):
    """``taus (q,) -> (q, k, m)``: ``B(s)^T c(s)`` from a dense costate solution."""

    def weights(taus: np.ndarray) -> np.ndarray:
        taus = np.asarray(taus, dtype=np.float64)
        C = np.asarray(solution(taus), dtype=np.float64).T.reshape(taus.size, k, n)
        B = np.stack([np.asarray(system.B(float(s)), dtype=np.float64) for s in taus])
        return C @ B

    return weights


# The LTV integrand is smooth between grid points and kinks, and the grid resolves the fastest
# mode to 1/16 of a period: 5-point Gauss-Legendre (exact to degree 9) is at round-off there.
_LTV_NODES, _LTV_WEIGHTS = np.polynomial.legendre.leggauss(5)


def _ltv_support_once(
    system, initial_set, lower, upper, L, t, rtol, atol, grid, solution=None, verify=True
):
    """One evaluation of the ODE support value at the given tolerances: (k,) and the grid."""
    k, n = L.shape
    if solution is None:
        solution = costate_solution(system, L, t, dense_output=True, rtol=rtol, atol=atol).sol
    weights = costate_weights(system, solution, k, n)
    (roots, _, _), grid = ltv_sign_changes(weights, t, grid, verify=verify)
    breaks = np.union1d(grid, roots)
    starts, stops = breaks[:-1], breaks[1:]
    keep = stops > starts
    starts, stops = starts[keep], stops[keep]
    half = (stops - starts) / 2.0
    nodes = ((starts + half)[:, None] + half[:, None] * _LTV_NODES[None, :]).ravel()
    integrand = box_support(lower, upper, weights(nodes)).reshape(starts.size, -1, k)
    integral = np.einsum("pgk,g,p->k", integrand, _LTV_WEIGHTS, half)
    initial_costates = np.asarray(solution(0.0), dtype=np.float64).reshape(k, n)
    return set_support(initial_set, initial_costates) + integral, grid


def ltv_support(
    system: TimeVaryingSystem,
    initial_set,
    lower: np.ndarray,
    upper: np.ndarray,
    L,
    t: float,
    coarse_solution=None,
    grid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ODE support values rounded outward, and their error bounds: (k,), (k,).

    The value at tolerances ``FINE_TOLERANCE_FACTOR`` below ``(ODE_RTOL, ODE_ATOL)`` plus
    ``|fine - coarse|`` (plus round-off of the sum): the coarse error bounds the fine one.

    Args:
        coarse_solution: the dense costate solution at ``(ODE_RTOL, ODE_ATOL)`` if the
            caller has it (Lemma 1 does).
        grid: a switch grid already verified for these switching functions.
    """
    verified = grid is not None
    coarse, grid = _ltv_support_once(
        system,
        initial_set,
        lower,
        upper,
        L,
        t,
        ODE_RTOL,
        ODE_ATOL,
        ltv_grid(system, t) if grid is None else grid,
        solution=coarse_solution,
        verify=not verified,
    )
    fine, _ = _ltv_support_once(
        system,
        initial_set,
        lower,
        upper,
        L,
        t,
        ODE_RTOL * FINE_TOLERANCE_FACTOR,
        ODE_ATOL * FINE_TOLERANCE_FACTOR,
        grid,
        verify=False,
    )
    bound = np.abs(fine - coarse) + 8.0 * np.finfo(float).eps * (1.0 + np.abs(fine))
    return fine + bound, bound


def costate_solution(
    system: TimeVaryingSystem,
    L: np.ndarray,
    t: float,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    dense_output: bool = False,
    rtol: float = ODE_RTOL,
    atol: float = ODE_ATOL,
):
    """Integrates ``c' = -A(s)^T c`` from ``c(t) = l`` back to ``s = 0`` for every row ``l``.

    When ``lower``/``upper`` are given it also integrates ``J(s) = int_s^t rho_U(B^T c) ds``.
    The state is ``[C.ravel(), J]`` with ``C`` (k, n) holding the costates as rows.
    """
    k, n = L.shape
    with_integral = lower is not None

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        C = y[: k * n].reshape(k, n)
        A = np.asarray(system.A(s), dtype=np.float64)
        d_costate = -(C @ A)
        if not with_integral:
            return d_costate.ravel()
        assert lower is not None and upper is not None  # with_integral
        W = C @ np.asarray(system.B(s), dtype=np.float64)
        return np.concatenate([d_costate.ravel(), -box_support(lower, upper, W)])

    initial = L.ravel() if not with_integral else np.concatenate([L.ravel(), np.zeros(k)])
    solution = scipy.integrate.solve_ivp(
        rhs,
        (t, 0.0),
        initial,
        method="DOP853",
        rtol=rtol,
        atol=atol,
        dense_output=dense_output,
    )
    if not solution.success:
        raise NerfreachError(f"system: the costate ODE failed ({solution.message})")
    return solution


# --- the public function --------------------------------------------------------------------


def support_function(
    system: LinearSystem | TimeVaryingSystem,
    initial_set,
    input_set: Box,
    t: float,
    directions,
    method: str = "auto",
) -> np.ndarray | float:
    """Support function of the reachable set ``R(t)`` in each direction.

    ``rho_R(t)(l) = rho_X0(Phi(t)^T l) + int_0^t rho_U(B^T Phi(t - s)^T l) ds`` (module doc).

    Args:
        system: a :class:`LinearSystem` or :class:`TimeVaryingSystem`.
        initial_set: X0: a :class:`Box`, a ``geometry.Polytope`` or a point (n,).
        input_set: U, a :class:`Box` of dimension m (symmetric or not).
        t: the time >= 0 in seconds.
        directions: (n,) or (k, n) state-space directions (any length, not normalised).
        method: ``"auto"`` (closed form if ``A^2 = 0``, quadrature for other LTI, ODE for LTV),
            or one of ``"closed_form"``, ``"quadrature"``, ``"ode"``.

    Returns:
        (k,) support values, or a float for one (n,) direction.
    """
    system = check_system(system)
    n, m = system.state_dim, system.input_dim
    initial_set = check_set(initial_set, n, "initial_set")
    input_set = check_input_set(input_set, m)
    time = as_time(t, "t")
    L, single = as_directions(directions, n)
    chosen = resolve_method(system, method)
    lower, upper = input_set.lower, input_set.upper

    if time == 0.0:
        values = set_support(initial_set, L)
    elif chosen == "closed_form":
        assert isinstance(system, LinearSystem)  # resolve_method: closed_form is LTI only
        A, B = system.A, system.B
        LA = L @ A
        values = set_support(initial_set, L + time * LA) + affine_input_integral(
            L @ B, LA @ B, time, lower, upper
        )
    elif chosen == "quadrature":
        assert isinstance(system, LinearSystem)  # resolve_method: quadrature is LTI only
        A, B = system.A, system.B
        if system.is_nilpotent:
            transition = np.eye(n) + A * time
        else:
            transition = scipy.linalg.expm(A * time)
        integral = cumulative_input_integral(A, B, lower, upper, L, np.array([0.0, time]))[-1]
        values = set_support(initial_set, L @ transition) + integral
    else:
        tv_system = (
            system if isinstance(system, TimeVaryingSystem) else TimeVaryingSystem.from_lti(system)
        )
        values, _ = ltv_support(tv_system, initial_set, lower, upper, L, time)
    return float(values[0]) if single else np.asarray(values)
