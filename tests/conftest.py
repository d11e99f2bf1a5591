"""Shared test scenes (fixtures). Planning: the MPC scene of the planning tests (``mpc_scene``)
with its independent references (exact dynamics by the matrix exponential, constraints
re-derived from the error sets); the random C-space clutter of the route and corridor
tests (``clutter_scene``)."""

from __future__ import annotations

import os

# Thread pools, set before numpy or torch is imported (they read these once); a value the user
# set is kept. numpy/scipy's OpenBLAS runs one thread: the tests' matrices are tiny, and a
# second BLAS thread only waits on a busy core (a 6 x 6 expm took 18 ms instead of 47 us on a
# loaded 2-core machine). Under pytest-xdist each worker gets an equal share of the cores for
# torch's OpenMP/MKL threads, so that N workers do not each start a pool as wide as the machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    _THREADS = max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_variable, str(_THREADS))

import functools
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg

from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, MpcSettings, Plan
from nerfreach.reach import Box, ErrorSets, LinearSystem, error_sets


def _uses_module_fixture(item: pytest.Item) -> bool:
    """Whether ``item`` uses a module-scoped fixture (a trained model, rendered photos)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(
        definitions and definitions[-1].scope == "module"
        for definitions in info.name2fixturedefs.values()
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``make test``: ``-n auto --dist loadgroup``) the slow tests start
    first, so that no 10 s test is left for one worker at the end, and each module's slow
    tests and its tests that use a module-scoped fixture form one group that runs on one
    worker, so that the fixture (a trained model, rendered photos) is built once, not once
    per worker and again whenever another module's test ran in between. The order elsewhere
    is pytest's."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        return
    for item in items:
        if item.get_closest_marker("slow") is not None or _uses_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable


@functools.lru_cache(maxsize=32)
def _transition(dt: float) -> np.ndarray:
    A = np.zeros((9, 9))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 6:9] = np.eye(3)
    return scipy.linalg.expm(A * dt)


def exact_step(state: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """x(t) for x' = A x + B u, via the matrix exponential of the augmented system."""
    return (_transition(float(dt)) @ np.concatenate([state, u]))[:6]


@functools.lru_cache(maxsize=32)
def settings_error_sets(settings: MpcSettings) -> ErrorSets:
    """The error sets of the settings' boxes, built here (not by the MPC)."""
    estimation = Box.symmetric(
        [settings.estimation_error_position] * 3 + [settings.estimation_error_velocity] * 3
    )
    actuation = Box.symmetric([settings.actuation_error] * 3)
    return error_sets(
        LinearSystem.double_integrator(3),
        estimation,
        actuation,
        settings.time_step,
        settings.horizon,
    )


def closed_loop(scene, problem: MpcProblem, steps: int, seed: int):
    """Applies ``plan.inputs[0] + w`` (w uniform in W, constant per period) each period from
    ``scene.start``, exactly integrated: ``(states, plans, applied inputs)``."""
    rng = np.random.default_rng(seed)
    s = problem.settings
    state = scene.start.copy()
    states, plans, applied = [state], [], []
    for tick in range(steps):
        plan = problem.solve(state, time=tick * s.time_step)
        u = plan.inputs[0] + rng.uniform(-s.actuation_error, s.actuation_error, 3)
        state = exact_step(state, u, s.time_step)
        plans.append(plan)
        applied.append(u)
        states.append(state)
    return np.array(states), plans, np.array(applied)


class MpcScene:
    """A 5 m box with two cuboids between start and goal, and a small asymmetric body."""

    exact_step = staticmethod(exact_step)
    error_sets = staticmethod(settings_error_sets)
    closed_loop = closed_loop

    def __init__(self) -> None:
        self.settings = MpcSettings(horizon=15, time_step=0.1, max_acceleration=2.0, max_speed=1.5)
        self.arena = Polytope.box([0, 0, 0], [5, 5, 5])
        self.arena_upper = 5.0
        self.body = Polytope.box([-0.2, -0.25, -0.15], [0.25, 0.2, 0.15])
        self.goal = Polytope.box([4.0, 4.0, 4.0], [4.6, 4.6, 4.6])
        self.obstacles = (
            Polytope.box([1.6, 1.5, 1.4], [3.0, 3.1, 3.2]),
            Polytope.box([3.2, 3.4, 2.8], [4.2, 4.8, 3.6]),
        )
        self.start = np.array([0.6, 0.6, 0.6, 0.0, 0.0, 0.0])
        self.start.flags.writeable = False

    def problem(self, settings: MpcSettings | None = None, **kwargs) -> MpcProblem:
        """The MPC of this scene (error sets built by the test, from the settings)."""
        settings = self.settings if settings is None else settings
        return MpcProblem(
            settings,
            self.arena,
            self.body,
            self.goal,
            list(self.obstacles),
            settings_error_sets(settings),
            **kwargs,
        )

    def check_plan_constraints(self, problem: MpcProblem, plan: Plan, state: np.ndarray) -> None:
        """Re-derives every constraint from the settings and error sets and checks the plan."""
        s = problem.settings
        N, h = s.horizon, s.time_step
        es = settings_error_sets(s)
        # dynamics: positions/velocities are the exact response to the inputs from the state
        x = state.copy()
        assert np.allclose(plan.positions[0], state[:3])
        assert np.allclose(plan.velocities[0], state[3:])
        for k in range(N):
            x = exact_step(x, plan.inputs[k], h)
            np.testing.assert_allclose(plan.positions[k + 1], x[:3], atol=1e-9)
            np.testing.assert_allclose(plan.velocities[k + 1], x[3:], atol=1e-9)
        assert np.all(np.abs(plan.inputs) <= s.max_acceleration - s.actuation_error + 1e-12)
        assert np.all(np.abs(plan.velocities[1:]) <= s.max_speed + 1e-12)
        assert np.all(np.abs(plan.velocities[-1]) <= s.rest_tolerance)
        # arena: body + tube + chord margin inside the box, at both ends of each segment
        axes = np.vstack([np.eye(3), -np.eye(3)])
        # The last segment also covers the fallback hold's envelope box around the rest point.
        hold_box = problem.hold_envelope.position_bound

        def with_hold(tube, normals):
            tube = np.array(tube, dtype=float)
            tube[-1] = np.maximum(tube[-1], np.abs(normals) @ hold_box)
            return tube

        tube = with_hold(es.position_tube_support(axes), axes)  # (N, 6)
        body_support = (axes @ self.body.vertices.T).max(axis=1)
        arena_b = np.concatenate([[self.arena_upper] * 3, [0.0] * 3])
        eps = s.exact_chord_deviation
        for k in range(N):
            limit = arena_b - body_support - tube[k] - eps
            for point in (plan.positions[k], plan.positions[k + 1]):
                assert np.all(axes @ point <= limit + 1e-12)
        # separating half-spaces, offsets re-derived
        for i, cspace in enumerate(problem.cspace_obstacles):
            A = cspace.A / np.linalg.norm(cspace.A, axis=1, keepdims=True)
            b = cspace.b / np.linalg.norm(cspace.A, axis=1)
            tube_i = with_hold(es.position_tube_support(-A), A)  # (N, m)
            for k in range(N):
                j = plan.separation.facets[k, i]
                if j < 0:
                    # culled: the whole plan must still be beyond some inflated facet of C_i
                    offsets = b + tube_i[k] + np.abs(A).sum(axis=1) * eps
                    ends = np.minimum(A @ plan.positions[k], A @ plan.positions[k + 1])
                    assert (ends - offsets).max() > 0
                    continue
                offset = b[j] + tube_i[k, j] + np.abs(A[j]).sum() * eps
                np.testing.assert_allclose(plan.separation.offsets[k, i], offset, atol=1e-12)
                np.testing.assert_allclose(plan.separation.normals[k, i], A[j], atol=1e-12)
                assert A[j] @ plan.positions[k] >= offset
                assert A[j] @ plan.positions[k + 1] >= offset


@pytest.fixture(scope="session")
def mpc_scene() -> MpcScene:
    """The planning tests' MPC scene (see ``MpcScene``)."""
    return MpcScene()


class CorridorScene:
    """An L-shaped corridor by hand: a block fills the inner corner of a 6 × 6 × 3 m room;
    two boxes (along x, then along y) are the regions, clear of the block's C-space obstacle;
    the route runs along both."""

    exact_step = staticmethod(exact_step)
    error_sets = staticmethod(settings_error_sets)
    closed_loop = closed_loop

    def __init__(self) -> None:
        from nerfreach.planning.paths.corridor import Corridor
        from nerfreach.planning.paths.route import Route

        self.settings = MpcSettings(mode="corridor")
        self.arena = Polytope.box([0, 0, 0], [6, 6, 3])
        self.body = Polytope.box([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2])
        self.goal = Polytope.box([4.6, 4.6, 0.6], [5.4, 5.4, 1.4])
        self.obstacles = (Polytope.box([0.0, 2.0, 0.0], [4.0, 6.0, 3.0]),)
        self.regions = (
            Polytope.box([0.3, 0.3, 0.3], [5.7, 1.7, 2.7]),
            Polytope.box([4.3, 0.3, 0.3], [5.7, 5.7, 2.7]),
        )
        route = Route("found", np.array([[1.0, 1.0, 1.0], [5.0, 1.0, 1.0], [5.0, 5.0, 1.0]]), 0.0)
        self.corridor = Corridor(
            self.regions,
            route,
            "ok",
            0.0,
            seeds=np.array([[1.0, 1.0, 1.0], [5.0, 1.0, 1.0]]),
            arcs=np.array([[0.0, 4.7], [4.0, 8.0]]),
        )
        self.start = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
        self.start.flags.writeable = False

    def problem(self, settings: MpcSettings | None = None, obstacles=None, **kwargs) -> MpcProblem:
        """The corridor MPC of this scene with the corridor set."""
        settings = self.settings if settings is None else settings
        problem = MpcProblem(
            settings,
            self.arena,
            self.body,
            self.goal,
            list(self.obstacles if obstacles is None else obstacles),
            settings_error_sets(settings),
            **kwargs,
        )
        problem.set_corridor(self.corridor)
        return problem


@pytest.fixture(scope="session")
def corridor_scene() -> CorridorScene:
    """The planning tests' hand-made corridor scene (see ``CorridorScene``)."""
    return CorridorScene()


@dataclass(frozen=True)
class ClutterScene:
    """Random C-space boxes in a 3 m cube between a start at the origin and a goal box."""

    arena: Polytope
    start: np.ndarray
    goal: Polytope
    obstacles: list[Polytope]


@pytest.fixture(scope="session")
def clutter_scene():
    """``clutter_scene(seed, count)``: ``count`` C-space boxes (0.1-0.3 m obstacles grown by a
    0.2 m body) drawn with ``seed``, none within 0.3 m of the start or the goal box."""

    def make(seed: int, count: int) -> ClutterScene:
        rng = np.random.default_rng(seed)
        start = np.zeros(3)
        goal = Polytope.box([2.8, 2.8, 2.8], [3.1, 3.1, 3.1])
        obstacles: list[Polytope] = []
        while len(obstacles) < count:
            centre = rng.uniform(0.0, 3.0, 3)
            size = rng.uniform(0.1, 0.3, 3)
            box = Polytope.box(centre - size / 2 - 0.1, centre + size / 2 + 0.1)
            grown = box.inflate(0.3)
            if grown.contains(start) or np.any(grown.contains(goal.vertices)):
                continue
            obstacles.append(box)
        arena = Polytope.box([-0.2, -0.2, -0.2], [3.2, 3.2, 3.2])
        return ClutterScene(arena=arena, start=start, goal=goal, obstacles=obstacles)

    return make
