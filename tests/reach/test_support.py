"""Support functions of R(t) against independent references.

References: per-direction ``scipy.integrate.quad`` of the integrand built from
``scipy.linalg.expm``; the hand-derived double-integrator formula; Monte-Carlo trajectories
(random piecewise-constant, random bang-bang inputs with random switching times, random
initial points) integrated by exact zero-order hold (``scipy.linalg.expm`` of the augmented
matrix) or ``scipy.integrate.solve_ivp``.
"""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.reach import Box, LinearSystem, TimeVaryingSystem, support_function

OSCILLATOR = LinearSystem(np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]]))
COUPLED = LinearSystem(
    np.array([[-0.2, 1.0, 0.0], [-1.0, -0.1, 0.5], [0.0, -0.5, 0.1]]),
    np.array([[0.0, 0.3], [1.0, 0.0], [0.2, 1.0]]),
)
DOUBLE_INTEGRATOR = LinearSystem.double_integrator(3)


def reference_support(system, initial_set, input_set, t, direction):
    """rho_X0(expm(A t)^T l) + quad of rho_U(B^T expm(A r)^T l) over [0, t]."""
    A, B = system.A, system.B

    def integrand(r):
        w = B.T @ scipy.linalg.expm(A * r).T @ direction
        return float(np.maximum(w * input_set.lower, w * input_set.upper).sum())

    grid = np.linspace(0.0, t, 41)
    values = np.array([B.T @ scipy.linalg.expm(A * r).T @ direction for r in grid])
    kinks = [
        scipy.optimize.brentq(
            lambda r, i=i: (B.T @ scipy.linalg.expm(A * r).T @ direction)[i], grid[j], grid[j + 1]
        )
        for i in range(B.shape[1])
        for j in np.flatnonzero(values[:-1, i] * values[1:, i] < 0)
    ]
    integral, _ = scipy.integrate.quad(
        integrand, 0.0, t, points=kinks or None, epsabs=1e-11, epsrel=1e-11, limit=200
    )
    start = scipy.linalg.expm(A * t).T @ direction
    return initial_set.support(start) + integral


def random_asymmetric_box(rng, dim, scale=1.0):
    a, b = rng.uniform(-scale, scale, (2, dim))
    return Box(np.minimum(a, b), np.maximum(a, b) + 0.05)


@pytest.mark.parametrize(
    "system", [DOUBLE_INTEGRATOR, OSCILLATOR, COUPLED], ids=["di", "osc", "3d"]
)
def test_methods_match_scipy_quad_reference(system):
    rng = np.random.default_rng(1)
    n, m = system.state_dim, system.input_dim
    initial_set = random_asymmetric_box(rng, n, 0.5)
    input_set = random_asymmetric_box(rng, m, 1.5)
    directions = rng.normal(size=(4, n))
    t = 1.7
    expected = [reference_support(system, initial_set, input_set, t, d) for d in directions]
    methods = ["quadrature", "ode"] + (["closed_form"] if system.is_nilpotent else [])
    for method in methods:
        values = support_function(system, initial_set, input_set, t, directions, method=method)
        np.testing.assert_allclose(values, expected, rtol=1e-8, atol=1e-8, err_msg=method)
    auto = support_function(system, initial_set, input_set, t, directions)
    np.testing.assert_allclose(auto, expected, rtol=1e-10, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(
    position=arrays(np.float64, 3, elements=st.floats(-2.0, 2.0)),
    velocity=arrays(np.float64, 3, elements=st.floats(-2.0, 2.0)),
    bounds=arrays(np.float64, (2, 3), elements=st.floats(-2.0, 2.0)),
    t=st.floats(0.0, 3.0),
)
def test_closed_form_matches_quadrature_for_asymmetric_boxes(position, velocity, bounds, t):
    lower, upper = bounds.min(axis=0), bounds.max(axis=0)
    input_set = Box(lower, upper)
    initial_set = Box(np.full(6, -0.1), np.full(6, 0.2))
    direction = np.concatenate([position, velocity])
    closed = support_function(DOUBLE_INTEGRATOR, initial_set, input_set, t, direction)
    quadrature = support_function(
        DOUBLE_INTEGRATOR, initial_set, input_set, t, direction, method="quadrature"
    )
    assert abs(closed - quadrature) <= 1e-10 * (1.0 + abs(closed))


def test_double_integrator_position_formula():
    """For l = [d; 0] from the origin under |u_i| <= w_i: sum_i w_i |d_i| t^2 / 2."""
    widths = np.array([0.5, 1.0, 2.0])
    d = np.array([0.3, -0.7, 0.2])
    for t in (0.25, 1.0, 2.5):
        value = support_function(
            DOUBLE_INTEGRATOR, np.zeros(6), Box.symmetric(widths), t, np.concatenate([d, 0 * d])
        )
        assert value == pytest.approx(np.sum(widths * np.abs(d)) * t * t / 2.0, rel=1e-14)


def zoh_matrices(system, step):
    """Exact zero-order hold through scipy's expm of the augmented matrix."""
    n, m = system.B.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n], augmented[:n, n:] = system.A, system.B
    exponential = scipy.linalg.expm(augmented * step)
    return exponential[:n, :n], exponential[:n, n:]


def zoh_simulation(system, start, inputs, step, matrices=None):
    """Final state of x' = A x + B u under the piecewise-constant ``inputs`` (exact)."""
    Phi, Gamma = matrices or zoh_matrices(system, step)
    state = start.copy()
    for u in inputs:
        state = Phi @ state + Gamma @ u
    return state


def ivp_simulation(system, start, switch_times, inputs, t):
    """solve_ivp piece by piece for a piecewise-constant input (restart at each switch)."""
    A, B = system.A, system.B
    breaks = np.concatenate([[0.0], switch_times, [t]])
    state = start.copy()
    for (a, b), u in zip(zip(breaks[:-1], breaks[1:], strict=True), inputs, strict=True):
        if b <= a:
            continue
        state = scipy.integrate.solve_ivp(
            lambda s, x, u=u: A @ x + B @ u, (a, b), state, rtol=1e-11, atol=1e-12
        ).y[:, -1]
    return state


def sample_in_box(rng, box, count):
    return rng.uniform(box.lower, box.upper, size=(count, box.dim))


@pytest.mark.parametrize(
    "system", [DOUBLE_INTEGRATOR, OSCILLATOR, COUPLED], ids=["di", "osc", "3d"]
)
def test_monte_carlo_trajectories_end_inside(system):
    rng = np.random.default_rng(7)
    n, m = system.state_dim, system.input_dim
    initial_set = random_asymmetric_box(rng, n, 0.3)
    input_set = random_asymmetric_box(rng, m, 1.0)
    t = 1.2
    directions = rng.normal(size=(40, n))
    bounds = support_function(system, initial_set, input_set, t, directions)
    ends = []
    steps = 12
    matrices = zoh_matrices(system, t / steps)
    for start in sample_in_box(rng, initial_set, 60):
        random_inputs = sample_in_box(rng, input_set, steps)
        ends.append(zoh_simulation(system, start, random_inputs, t / steps, matrices))
        corners = np.where(rng.random((steps, m)) < 0.5, input_set.lower, input_set.upper)
        ends.append(zoh_simulation(system, start, corners, t / steps, matrices))
    for start in sample_in_box(rng, initial_set, 8):
        switches = np.sort(rng.uniform(0.0, t, 3))
        corners = np.where(rng.random((4, m)) < 0.5, input_set.lower, input_set.upper)
        ends.append(ivp_simulation(system, start, switches, corners, t))
    projections = np.array(ends) @ directions.T
    assert np.all(projections <= bounds + 1e-8)
    # Tightness (each bound attained by a valid trajectory) is tested in tests/reach/test_lemma1.py.


def test_polytope_and_point_initial_sets():
    rng = np.random.default_rng(3)
    input_set = Box([-1.0, -0.5, 0.0], [0.5, 1.0, 1.0])
    point = rng.normal(size=6)
    directions = rng.normal(size=(5, 6))
    values = support_function(DOUBLE_INTEGRATOR, point, input_set, 0.8, directions)
    as_box = support_function(DOUBLE_INTEGRATOR, Box(point, point), input_set, 0.8, directions)
    np.testing.assert_allclose(values, as_box, atol=1e-12)

    class VertexSet:  # anything with vertices works like a geometry.Polytope
        vertices = rng.normal(size=(10, 6))

    polytope_values = support_function(DOUBLE_INTEGRATOR, VertexSet(), input_set, 0.8, directions)
    ends = []
    matrices = zoh_matrices(DOUBLE_INTEGRATOR, 0.1)
    for vertex in VertexSet.vertices:
        corners = np.where(rng.random((8, 3)) < 0.5, input_set.lower, input_set.upper)
        ends.append(zoh_simulation(DOUBLE_INTEGRATOR, vertex, corners, 0.1, matrices))
    assert np.all(np.array(ends) @ directions.T <= polytope_values + 1e-9)


def test_geometry_polytope_initial_set():
    rng = np.random.default_rng(4)
    system = OSCILLATOR
    polytope = Polytope.from_points(rng.normal(size=(12, 2)))
    input_set = Box([-1.0], [0.4])
    directions = rng.normal(size=(4, 2))
    values = support_function(system, polytope, input_set, 1.0, directions)
    expected = [reference_support(system, polytope, input_set, 1.0, d) for d in directions]
    np.testing.assert_allclose(values, expected, rtol=1e-9, atol=1e-9)


def time_varying_example():
    return TimeVaryingSystem(
        A=lambda t: np.array([[0.0, 1.0], [-(1.0 + 0.5 * np.sin(t)), -0.2]]),
        B=lambda t: np.array([[0.0], [1.0 + 0.3 * np.cos(2.0 * t)]]),
    )


def test_time_varying_monte_carlo_inside():
    system = time_varying_example()
    rng = np.random.default_rng(5)
    initial_set = Box([-0.2, 0.0], [0.1, 0.3])
    input_set = Box([-1.0], [0.5])
    t = 2.0
    directions = rng.normal(size=(24, 2))
    bounds = support_function(system, initial_set, input_set, t, directions)
    ends = []
    for _ in range(25):
        start = sample_in_box(rng, initial_set, 1)[0]
        switches = np.sort(rng.uniform(0.0, t, 4))
        inputs = np.where(rng.random((5, 1)) < 0.5, input_set.lower, input_set.upper)
        inputs[rng.random(5) < 0.3] = rng.uniform(-1.0, 0.5, (1,))
        breaks = np.concatenate([[0.0], switches, [t]])
        state = start
        for (a, b), u in zip(zip(breaks[:-1], breaks[1:], strict=True), inputs, strict=True):
            state = scipy.integrate.solve_ivp(
                lambda s, x, u=u: system.A(s) @ x + system.B(s) @ u,
                (a, b),
                state,
                rtol=1e-10,
                atol=1e-12,
            ).y[:, -1]
        ends.append(state)
    assert np.all(np.array(ends) @ directions.T <= bounds + 1e-7)


@pytest.mark.parametrize("system", [DOUBLE_INTEGRATOR, COUPLED], ids=["di", "3d"])
def test_ltv_code_on_constant_system_matches_lti(system):
    rng = np.random.default_rng(6)
    n, m = system.state_dim, system.input_dim
    initial_set = random_asymmetric_box(rng, n, 0.4)
    input_set = random_asymmetric_box(rng, m, 1.0)
    directions = rng.normal(size=(7, n))
    lti = support_function(system, initial_set, input_set, 1.4, directions)
    ltv = support_function(
        TimeVaryingSystem.from_lti(system), initial_set, input_set, 1.4, directions
    )
    np.testing.assert_allclose(ltv, lti, rtol=1e-8, atol=1e-8)


def test_time_zero_is_initial_support():
    box = Box(np.arange(6.0), np.arange(6.0) + 1.0)
    directions = np.random.default_rng(0).normal(size=(4, 6))
    values = support_function(DOUBLE_INTEGRATOR, box, Box.symmetric(np.ones(3)), 0.0, directions)
    np.testing.assert_allclose(values, box.support(directions))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"t": -0.1}, "t"),
        ({"t": float("nan")}, "t"),
        ({"t": [1.0, 2.0]}, "t"),
        ({"directions": np.ones(5)}, "directions"),
        ({"directions": np.array([[np.nan] * 6])}, "directions"),
        ({"initial_set": Box.symmetric(np.ones(4))}, "initial_set"),
        ({"initial_set": "box"}, "initial_set"),
        ({"input_set": Box.symmetric(np.ones(2))}, "input_set"),
        ({"input_set": np.ones(3)}, "input_set"),
        ({"system": "double integrator"}, "system"),
        ({"method": "magic"}, "method"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    arguments = {
        "system": DOUBLE_INTEGRATOR,
        "initial_set": Box.symmetric(np.ones(6)),
        "input_set": Box.symmetric(np.ones(3)),
        "t": 1.0,
        "directions": np.ones((2, 6)),
    }
    arguments.update(kwargs)
    with pytest.raises(NerfreachError, match=f"^{name}"):
        support_function(**arguments)


def test_closed_form_refused_for_general_system():
    with pytest.raises(NerfreachError, match="^method"):
        support_function(
            OSCILLATOR, np.zeros(2), Box.symmetric([1.0]), 1.0, np.ones(2), method="closed_form"
        )


@pytest.mark.parametrize("t", [0.5, pytest.param(2.0, marks=pytest.mark.slow)])
def test_ode_support_is_rounded_outward_on_a_fast_rotation(t):
    """The ODE support of a 500 rad/s rotation never comes out under the closed form (79 and
    318 half periods; unrounded, the value is 2e-13 and 3e-12 under it)."""
    omega = 500.0
    system = TimeVaryingSystem.from_lti(
        LinearSystem(np.array([[0.0, omega], [-omega, 0.0]]), np.array([[0.0], [1.0]]))
    )
    half_periods = int(np.floor(omega * t / np.pi))
    exact = (2 * half_periods + 1.0 - np.cos(omega * t - half_periods * np.pi)) / omega
    value = support_function(system, np.zeros(2), Box.symmetric([1.0]), t, np.array([1.0, 0.0]))
    assert exact <= value <= exact + 1e-6


def test_lti_kinks_are_verified_by_refinement():
    """A grid far too coarse for a 500 rad/s rotation still yields all 318 kinks."""
    from nerfreach.reach.support import kinks

    A = np.array([[0.0, 500.0], [-500.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    roots, _, _ = kinks(A, B, np.array([[1.0, 0.0]]), np.linspace(0.0, 2.0, 201))
    np.testing.assert_allclose(np.sort(roots), np.pi * np.arange(1, 319) / 500.0, atol=1e-9)
