"""Lemma 1 (costates, bang-bang inputs, contact trajectories) against independent references.

The contact trajectory is re-simulated with ``scipy.integrate.solve_ivp`` from its own
initial contact point under its own bang-bang input; the costates are compared with
``scipy.linalg.expm``; the supporting values with :func:`support_function` (the two views of
DESIGN section 4 agree) and with Monte-Carlo trajectories (no sample beyond a facet).
"""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nerfreach.errors import NerfreachError
from nerfreach.reach import Box, LinearSystem, TimeVaryingSystem, lemma1_contact, support_function

DOUBLE_INTEGRATOR = LinearSystem.double_integrator(3)
OSCILLATOR = LinearSystem(np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]]))
COUPLED = LinearSystem(
    np.array([[-0.2, 1.0, 0.0], [-1.0, -0.1, 0.5], [0.0, -0.5, 0.1]]),
    np.array([[0.0, 0.3], [1.0, 0.0], [0.2, 1.0]]),
)
TIME_VARYING = TimeVaryingSystem(
    A=lambda t: np.array([[0.0, 1.0], [-(1.0 + 0.5 * np.sin(t)), -0.2]]),
    B=lambda t: np.array([[0.0], [1.0 + 0.3 * np.cos(2.0 * t)]]),
)
SYSTEMS = {"di": DOUBLE_INTEGRATOR, "osc": OSCILLATOR, "3d": COUPLED, "ltv": TIME_VARYING}


def matrices(system, t):
    if isinstance(system, TimeVaryingSystem):
        return system.matrices(t)
    return system.A, system.B


def resimulate(system, result, index):
    """Integrates z' = A z + B u*(tau) with solve_ivp between the input's breakpoints."""
    breaks = result.input_breakpoints[index]
    values = result.input_values[index]
    state = result.initial_contacts[index].copy()
    samples = {0.0: state.copy()}
    for a, b, u in zip(breaks[:-1], breaks[1:], values, strict=True):
        inside = result.times[(result.times > a) & (result.times <= b)]
        solution = scipy.integrate.solve_ivp(
            lambda s, z, u=u: matrices(system, s)[0] @ z + matrices(system, s)[1] @ u,
            (a, b),
            state,
            t_eval=np.union1d(inside, [b]),
            rtol=1e-11,
            atol=1e-12,
        )
        for time, column in zip(solution.t, solution.y.T, strict=True):
            samples[float(time)] = column
        state = solution.y[:, -1]
    return np.array([samples[float(time)] for time in result.times])


def problem(name, seed=0):
    system = SYSTEMS[name]
    rng = np.random.default_rng(seed)
    n, m = system.state_dim, system.input_dim
    a, b = rng.uniform(-0.3, 0.3, (2, n))
    initial_set = Box(np.minimum(a, b), np.maximum(a, b) + 0.05)
    a, b = rng.uniform(-1.0, 1.0, (2, m))
    input_set = Box(np.minimum(a, b), np.maximum(a, b) + 0.1)
    return system, initial_set, input_set, rng.normal(size=(8, n))


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_supporting_values_equal_support_function(name):
    system, initial_set, input_set, directions = problem(name)
    t = 1.6
    result = lemma1_contact(system, initial_set, input_set, t, directions, num_steps=40)
    expected = support_function(system, initial_set, input_set, t, directions)
    tolerance = 1e-7 if name == "ltv" else 1e-10
    np.testing.assert_allclose(result.supporting_values, expected, rtol=tolerance, atol=tolerance)


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_contact_trajectory_is_a_valid_trajectory(name):
    system, initial_set, input_set, directions = problem(name, seed=1)
    t = 1.3
    result = lemma1_contact(system, initial_set, input_set, t, directions, num_steps=25)
    assert np.all(initial_set.contains(result.initial_contacts))
    for index in range(directions.shape[0]):
        values = result.input_values[index]
        assert np.all(values >= input_set.lower - 1e-12) and np.all(
            values <= input_set.upper + 1e-12
        )
        breaks = result.input_breakpoints[index]
        assert breaks[0] == 0.0 and breaks[-1] == pytest.approx(t) and np.all(np.diff(breaks) > 0)
        simulated = resimulate(system, result, index)
        np.testing.assert_allclose(result.trajectories[index], simulated, rtol=1e-7, atol=1e-8)
        # The facet <l, z> = rho is touched by this valid trajectory's end point.
        touching = directions[index] @ simulated[-1]
        assert touching == pytest.approx(result.supporting_values[index], rel=1e-7, abs=1e-8)


@pytest.mark.parametrize("name", ["di", "osc", "3d"])
def test_costates_and_bang_bang_inputs(name):
    system, initial_set, input_set, directions = problem(name, seed=2)
    t = 2.0
    result = lemma1_contact(system, initial_set, input_set, t, directions, num_steps=20)
    for j, tau in enumerate(result.times):
        expected = directions @ scipy.linalg.expm(system.A * (t - tau))
        np.testing.assert_allclose(result.costates[:, j], expected, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(result.costates[:, -1], directions, atol=1e-14)
    # u* maximises <B^T c(tau), u> over the box: compare with the best corner.
    weights = result.costates @ system.B  # (k, M+1, m)
    corners = np.where(weights > 0, input_set.upper, input_set.lower)
    best = np.einsum("kjm,kjm->kj", weights, corners)
    attained = np.einsum("kjm,kjm->kj", weights, result.inputs)
    np.testing.assert_allclose(attained[:, :-1], best[:, :-1], atol=1e-9)
    # The initial contact point attains the support of X0 in c(0).
    np.testing.assert_allclose(
        np.einsum("kn,kn->k", result.initial_contacts, result.costates[:, 0]),
        initial_set.support(result.costates[:, 0]),
        atol=1e-12,
    )


def test_monte_carlo_samples_stay_behind_every_facet():
    system, initial_set, input_set, directions = problem("di", seed=3)
    t = 1.0
    result = lemma1_contact(system, initial_set, input_set, t, directions)
    rng = np.random.default_rng(9)
    steps = 10
    Phi, Gamma = system.discretize(t / steps)
    ends = []
    for _ in range(300):
        state = rng.uniform(initial_set.lower, initial_set.upper)
        corners = np.where(rng.random((steps, 3)) < 0.5, input_set.lower, input_set.upper)
        for u in corners:
            state = Phi @ state + Gamma @ u
        ends.append(state)
    projections = np.array(ends) @ directions.T
    assert np.all(projections <= result.supporting_values + 1e-9)


def test_switching_times_of_double_integrator_are_exact():
    """For l = [d; v], w_i(tau) = v_i + (t - tau) d_i switches at tau = t + v_i / d_i."""
    direction = np.array([1.0, -2.0, 0.5, -0.5, 0.4, 0.0])
    t = 2.0
    result = lemma1_contact(
        DOUBLE_INTEGRATOR, Box.symmetric(np.full(6, 0.1)), Box.symmetric(np.ones(3)), t, direction
    )
    expected = sorted(tau for tau in (t - 0.5, t + 0.4 / -2.0) if 0 < tau < t)
    np.testing.assert_allclose(result.switching_times[0], expected, atol=1e-14)


@settings(max_examples=25, deadline=None)
@given(
    direction=arrays(np.float64, 6, elements=st.floats(-2.0, 2.0)),
    bounds=arrays(np.float64, (2, 3), elements=st.floats(-2.0, 2.0)),
    t=st.floats(0.0, 2.5),
)
def test_views_agree_for_random_asymmetric_boxes(direction, bounds, t):
    input_set = Box(bounds.min(axis=0), bounds.max(axis=0))
    initial_set = Box(np.full(6, -0.2), np.linspace(0.0, 0.5, 6))
    result = lemma1_contact(DOUBLE_INTEGRATOR, initial_set, input_set, t, direction, num_steps=8)
    value = support_function(DOUBLE_INTEGRATOR, initial_set, input_set, t, direction)
    assert result.supporting_values[0] == pytest.approx(value, rel=1e-11, abs=1e-11)


def test_input_at_and_time_zero():
    system, initial_set, input_set, directions = problem("osc", seed=4)
    result = lemma1_contact(system, initial_set, input_set, 3.0, directions[:2], num_steps=10)
    assert result.input_at(0, 1.0).shape == (1,)
    assert result.input_at(1, np.array([0.0, 1.5, 3.0])).shape == (3, 1)
    zero = lemma1_contact(system, initial_set, input_set, 0.0, directions)
    np.testing.assert_allclose(zero.supporting_values, initial_set.support(directions))
    assert zero.final_contacts.shape == (8, 2)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"t": -1.0}, "t"),
        ({"num_steps": 0}, "num_steps"),
        ({"directions": np.ones((2, 3))}, "directions"),
        ({"input_set": Box.symmetric([1.0, 1.0])}, "input_set"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    arguments = {
        "system": OSCILLATOR,
        "initial_set": Box.symmetric([0.1, 0.1]),
        "input_set": Box.symmetric([1.0]),
        "t": 1.0,
        "directions": np.ones((2, 2)),
    }
    arguments.update(kwargs)
    with pytest.raises(NerfreachError, match=f"^{name}"):
        lemma1_contact(**arguments)


def _fast_rotation_case():
    """The issue's case: A = [[0, 500], [-500, 0]], B = [0; 1], t = 2, U = [-1, 1], X0 = {0}.

    For l = [1, 0], ``B^T Phi(r)^T l = sin(500 r)``, so the support is the closed form
    ``int_0^2 |sin(500 r)| dr = (2 N + 1 - cos(1000 - N pi)) / 500`` with N = floor(1000 / pi)
    = 318 half periods (and 318 switches of the bang-bang input).
    """
    omega, t = 500.0, 2.0
    system = TimeVaryingSystem.from_lti(
        LinearSystem(np.array([[0.0, omega], [-omega, 0.0]]), np.array([[0.0], [1.0]]))
    )
    half_periods = int(np.floor(omega * t / np.pi))
    exact = (2 * half_periods + 1.0 - np.cos(omega * t - half_periods * np.pi)) / omega
    return system, Box.symmetric([1.0]), t, np.array([1.0, 0.0]), exact, half_periods


@pytest.mark.slow  # about 4 s alone, 14 s on a loaded machine: 318 switches, 2 ODE solves
def test_ltv_switch_grid_is_sized_from_the_dynamics():
    """A fixed 201-point grid found 81 of the 318 switches and a support of -0.033."""
    system, input_set, t, direction, exact, half_periods = _fast_rotation_case()
    result = lemma1_contact(system, np.zeros(2), input_set, t, direction)
    assert exact == pytest.approx(1.2728752, abs=1e-7)
    assert result.switching_times[0].size == half_periods
    switches = np.pi * np.arange(1, half_periods + 1) / 500.0  # sin(500 (t - tau)) = 0
    np.testing.assert_allclose(np.sort(t - result.switching_times[0]), switches, atol=1e-9)
    value = float(result.supporting_values[0])
    assert exact - 1e-12 <= value <= exact + 1e-6
    assert 0.0 < result.error_bounds[0] < 1e-6


def test_sign_change_refinement_recovers_switches_a_coarse_grid_misses():
    from nerfreach.reach.support import ltv_sign_changes

    def weights(taus):
        return np.sin(500.0 * np.asarray(taus))[:, None, None]  # (q, 1, 1)

    coarse = np.linspace(0.0, 2.0, 201)  # 2.5 rad per interval: aliases most roots away
    (roots, direction, component), grid = ltv_sign_changes(weights, 2.0, coarse)
    assert grid.size > coarse.size
    np.testing.assert_allclose(np.sort(roots), np.pi * np.arange(1, 319) / 500.0, atol=1e-9)
    assert np.all(direction == 0) and np.all(component == 0)
