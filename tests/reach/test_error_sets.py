"""Error reachable sets E(t_k) and their tube bound, against independent references."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nerfreach.errors import NerfreachError
from nerfreach.reach import (
    Box,
    LinearSystem,
    TimeVaryingSystem,
    error_sets,
    support_function,
)

DOUBLE_INTEGRATOR = LinearSystem.double_integrator(3)
OSCILLATOR = LinearSystem(np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]]))
COUPLED = LinearSystem(
    np.array(
        [
            [-0.2, 1.0, 0.0, 0.0],
            [-1.0, -0.1, 0.5, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.3, 0.0, -1.5, -0.2],
        ]
    ),
    np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.2, 1.0]]),
)


def reflected(box):
    """-E0: the set of true errors x - x_hat = -n of the estimate x_hat = x + n, n in E0."""
    return Box(-box.upper, -box.lower)


def corner_directions(dim):
    import itertools

    D = np.array([d for d in itertools.product([-1, 0, 1], repeat=dim) if any(d)], dtype=float)
    return D / np.linalg.norm(D, axis=1)[:, None]


def lifted(D, n):
    L = np.zeros((D.shape[0], n))
    L[:, : D.shape[1]] = D
    return L


CASES = {
    "di-symmetric": (
        DOUBLE_INTEGRATOR,
        Box.symmetric([0.05, 0.05, 0.02, 0.1, 0.1, 0.05]),
        Box.symmetric([0.3, 0.3, 0.2]),
        3,
    ),
    "di-asymmetric": (
        DOUBLE_INTEGRATOR,
        Box([-0.1, -0.05, 0.0, -0.2, 0.0, 0.1], [0.05, 0.1, 0.02, 0.1, 0.3, 0.2]),
        Box([-1.0, 0.2, -0.3], [0.5, 0.6, 0.4]),
        3,
    ),
    "oscillator": (OSCILLATOR, Box([-0.1, -0.05], [0.2, 0.1]), Box([-1.0], [0.5]), 1),
    "coupled": (
        COUPLED,
        Box.symmetric([0.05, 0.1, 0.05, 0.1]),
        Box([-0.5, -0.2], [0.3, 0.4]),
        2,
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_position_support_matches_support_function(name):
    system, E0, W, p = CASES[name]
    sets = error_sets(system, E0, W, 0.1, 12)
    D = corner_directions(p) if p > 1 else np.array([[1.0], [-1.0]])
    values = sets.position_support(D)
    assert values.shape == (13, D.shape[0])
    for k, t in enumerate(sets.times):
        expected = support_function(
            system, reflected(E0), W, t, lifted(D, system.state_dim), method="ode"
        )
        np.testing.assert_allclose(values[k], expected, rtol=1e-8, atol=1e-9)
    full = sets.support(np.eye(system.state_dim))
    assert full.shape == (13, system.state_dim)


def test_double_integrator_box_half_widths_closed_form():
    half_p, half_v, half_w = (
        np.array([0.05, 0.04, 0.02]),
        np.array([0.1, 0.2, 0.05]),
        np.array([0.3, 0.5, 0.2]),
    )
    sets = error_sets(
        DOUBLE_INTEGRATOR,
        Box.symmetric(np.concatenate([half_p, half_v])),
        Box.symmetric(half_w),
        0.1,
        20,
    )
    t = sets.times[:, None]
    expected = half_p + t * half_v + half_w * t * t / 2.0
    np.testing.assert_allclose(sets.position_box_half_widths(), expected, rtol=1e-13, atol=1e-15)
    lower, upper = sets.position_box_bounds()
    np.testing.assert_allclose(lower, -expected, atol=1e-15)


def test_asymmetric_box_bounds_contain_monte_carlo_errors():
    system, E0, W, _ = CASES["di-asymmetric"]
    sets = error_sets(system, E0, W, 0.1, 10)
    lower, upper = sets.position_box_bounds()
    rng = np.random.default_rng(0)
    Phi, Gamma = system.discretize(0.1)
    for _ in range(200):
        error = -rng.uniform(E0.lower, E0.upper)  # x - x_hat = -n
        for k in range(11):
            assert np.all(error[:3] >= lower[k] - 1e-12) and np.all(error[:3] <= upper[k] + 1e-12)
            error = Phi @ error + Gamma @ np.where(rng.random(3) < 0.5, W.lower, W.upper)


@pytest.mark.parametrize("name", list(CASES))
def test_tube_bound_is_above_dense_sampling(name):
    system, E0, W, p = CASES[name]
    dt, steps, dense = 0.2, 10, 200
    D = corner_directions(p) if p > 1 else np.array([[1.0], [-1.0]])
    tube = error_sets(system, E0, W, dt, steps).position_tube_support(D)
    fine = error_sets(system, E0, W, dt / dense, steps * dense).position_support(D)
    sampled_max = np.array(
        [fine[k * dense : (k + 1) * dense + 1].max(axis=0) for k in range(steps)]
    )
    assert tube.shape == (steps, D.shape[0])
    assert np.all(tube >= sampled_max - 1e-12)
    # Not loose: within the stated h^2/8 curvature margin (and exact for symmetric boxes).
    margin = tube - sampled_max
    if name == "di-symmetric":
        assert margin.max() <= 1e-12
    assert margin.max() <= 0.05


def test_tube_contains_dense_monte_carlo_trajectories():
    """Random bang-bang error trajectories, sampled densely inside each interval."""
    system, E0, W, p = CASES["di-asymmetric"]
    dt, steps = 0.25, 8
    D = corner_directions(3)
    tube = error_sets(system, E0, W, dt, steps).position_tube_support(D)
    rng = np.random.default_rng(1)
    substeps = 25
    Phi, Gamma = system.discretize(dt / substeps)
    worst = -np.inf
    for _ in range(60):
        error = -rng.uniform(E0.lower, E0.upper)  # x - x_hat = -n
        for k in range(steps):
            for _ in range(substeps):
                u = np.where(rng.random(3) < 0.5, W.lower, W.upper)
                error = Phi @ error + Gamma @ u
                worst = max(worst, float((D @ error[:3] - tube[k]).max()))
    assert worst <= 1e-12


@settings(max_examples=25, deadline=None)
@given(
    half=arrays(np.float64, 6, elements=st.floats(0.0, 0.5)),
    bounds=arrays(np.float64, (2, 3), elements=st.floats(-1.0, 1.0)),
    dt=st.floats(0.01, 0.5),
)
def test_tube_bound_property(half, bounds, dt):
    W = Box(bounds.min(axis=0), bounds.max(axis=0))
    E0 = Box.symmetric(half)
    D = corner_directions(3)
    steps, dense = 5, 40
    tube = error_sets(DOUBLE_INTEGRATOR, E0, W, dt, steps).position_tube_support(D)
    fine = error_sets(DOUBLE_INTEGRATOR, E0, W, dt / dense, steps * dense).position_support(D)
    sampled_max = np.array(
        [fine[k * dense : (k + 1) * dense + 1].max(axis=0) for k in range(steps)]
    )
    assert np.all(tube >= sampled_max - 1e-12)


def test_off_centre_estimation_box_propagates_its_reflection():
    """x_hat = x + n with n in E0 = [0, 0.1] on x: the true error x - x_hat is in [-0.1, 0].

    Monte-Carlo of the diagram's own construction (true state, noisy estimate, nominal plan
    from the estimate, applied input with actuation error): every sampled true error stays
    inside E(t_k), and the extreme -0.1 along -x is reached, where propagating E0 instead of
    -E0 gives rho(-x) = 0.
    """
    E0 = Box([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    W = Box.symmetric([0.2, 0.2, 0.2])
    dt, steps = 0.1, 6
    sets = error_sets(DOUBLE_INTEGRATOR, E0, W, dt, steps)
    minus_x, plus_x = np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    assert sets.position_support(minus_x)[0, 0] == pytest.approx(0.1, abs=1e-15)
    assert sets.position_support(plus_x)[0, 0] == pytest.approx(0.0, abs=1e-15)
    Phi, Gamma = DOUBLE_INTEGRATOR.discretize(dt)
    rng = np.random.default_rng(4)
    D = corner_directions(3)
    bounds = sets.position_support(D)
    worst, reached = -np.inf, -np.inf
    for _ in range(400):
        truth = rng.uniform(-1.0, 1.0, 6)
        estimate = truth + rng.uniform(E0.lower, E0.upper)
        nominal = estimate.copy()
        for k in range(steps + 1):
            error = truth - nominal
            worst = max(worst, float((D @ error[:3] - bounds[k]).max()))
            if k == 0:
                reached = max(reached, float(minus_x @ error[:3]))
            u_nominal = rng.uniform(-1.0, 1.0, 3)
            applied = u_nominal + np.where(rng.random(3) < 0.5, W.lower, W.upper)
            truth = Phi @ truth + Gamma @ applied
            nominal = Phi @ nominal + Gamma @ u_nominal
    assert worst <= 1e-12
    assert reached == pytest.approx(0.1, abs=2e-3)
    assert sets.initial_error.lower[0] == -0.1 and sets.initial_error.upper[0] == 0.0


def test_general_lti_transitions_match_expm():
    system, E0, W, _ = CASES["coupled"]
    sets = error_sets(system, E0, W, 0.3, 5)
    for k, t in enumerate(sets.times):
        np.testing.assert_allclose(
            sets._transitions[k], scipy.linalg.expm(system.A * t), atol=1e-12
        )


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"num_steps": 0}, "num_steps"),
        ({"num_steps": 2.5}, "num_steps"),
        ({"estimation_error": Box.symmetric(np.ones(3))}, "estimation_error"),
        ({"actuation_error": Box.symmetric(np.ones(6))}, "actuation_error"),
        ({"system": TimeVaryingSystem.from_lti(DOUBLE_INTEGRATOR)}, "system"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    arguments = {
        "system": DOUBLE_INTEGRATOR,
        "estimation_error": Box.symmetric(np.full(6, 0.1)),
        "actuation_error": Box.symmetric(np.full(3, 0.1)),
        "dt": 0.1,
        "num_steps": 5,
    }
    arguments.update(kwargs)
    with pytest.raises(NerfreachError, match=f"^{name}"):
        error_sets(**arguments)


def test_bad_queries():
    sets = error_sets(OSCILLATOR, Box.symmetric([0.1, 0.1]), Box.symmetric([0.1]), 0.1, 3)
    with pytest.raises(NerfreachError, match="^system"):
        sets.position_box_half_widths()
    with pytest.raises(NerfreachError, match="^directions"):
        sets.position_support(np.ones((2, 3)))
    with pytest.raises(NerfreachError, match="^directions"):
        sets.position_support(np.array([[np.nan]]))
