"""Timings of the polytope geometry core (prints figures and the target beside each).

Run: ``.venv/bin/python benchmarks/bench_geometry.py``. Each figure is the best of several
repeats (wall clock, one BLAS thread), which is the least disturbed by other load.

Distances are timed twice on the same pairs: coal (what ``geometry.distance`` and the
clearance check use in 3-D) and the hand-written GJK (kept for other dimensions and common
points of overlapping sets), with the Drake QPs as the exact reference.
"""

import os

# Small products with an inner dimension of 3 are slower with OpenBLAS threads, badly so on
# a shared machine; the figures are single-threaded.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time

import numpy as np
from scipy.spatial import ConvexHull

from nerfreach.geometry import (
    Polytope,
    convex_hull,
    cspace_obstacle,
    distance,
    fibonacci_directions,
    minkowski_sum,
    signed_distance,
    simplify,
    translated_distance,
)
from nerfreach.geometry.distance import coal_shape, gjk


def best_time_ms(function, repeats: int = 10) -> float:
    """The best of ``repeats`` wall-clock timings of ``function()``, in milliseconds."""
    function()
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        timings.append(time.perf_counter() - start)
    return 1e3 * min(timings)


def report(name: str, value_ms: float, target_ms: float | None = None, extra: str = "") -> None:
    target = ""
    if target_ms is not None:
        verdict = "met" if value_ms <= target_ms else "MISSED"
        target = f"(target <= {target_ms:g} ms, {verdict})"
    print(f"{name:<58s} {value_ms:9.3f} ms  {target:<27s} {extra}".rstrip())


def ellipsoid_surface(count: int, rng: np.random.Generator) -> np.ndarray:
    points = rng.normal(size=(count, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    return points * [0.3, 0.2, 0.1]


def main() -> None:
    rng = np.random.default_rng(0)
    print("nerfreach geometry benchmark (best of repeats, wall clock)")

    cube_cloud = rng.uniform(-1.0, 1.0, size=(100_000, 3))
    hull = convex_hull(cube_cloud)
    report(
        "hull of 1e5 uniform points in a cube",
        best_time_ms(lambda: convex_hull(cube_cloud)),
        50.0,
        f"{hull.num_facets} facets, {hull.num_vertices} vertices",
    )
    report(
        "  (scipy ConvexHull alone, for reference)", best_time_ms(lambda: ConvexHull(cube_cloud))
    )
    ball_cloud = rng.normal(size=(100_000, 3))
    ball_cloud *= (rng.uniform(size=(100_000, 1)) ** (1 / 3)) / np.linalg.norm(
        ball_cloud, axis=1, keepdims=True
    )
    report("hull of 1e5 uniform points in a ball", best_time_ms(lambda: convex_hull(ball_cloud)))
    sphere_cloud = ellipsoid_surface(100_000, rng) / [0.3, 0.2, 0.1]
    sphere_hull = convex_hull(sphere_cloud)
    report(
        "hull of 1e5 points on a sphere surface (all on the hull)",
        best_time_ms(lambda: convex_hull(sphere_cloud), repeats=3),
        None,
        f"{sphere_hull.num_facets} facets",
    )

    body_points = ellipsoid_surface(452, rng)
    body = convex_hull(body_points)
    cuboid = Polytope.box([-0.5, -0.4, -0.3], [0.5, 0.4, 0.3])
    total = minkowski_sum(body, cuboid)
    report(
        f"exact Minkowski sum: {body.num_facets}-facet hull ⊕ cuboid",
        best_time_ms(lambda: minkowski_sum(body, cuboid), repeats=20),
        10.0,
        f"result {total.num_facets} facets, {total.num_vertices} vertices",
    )
    fresh_bodies = iter([convex_hull(body_points) for _ in range(21)])
    report(
        "  same, fresh hull each time (cone signs computed)",
        best_time_ms(lambda: minkowski_sum(next(fresh_bodies), cuboid), repeats=20),
        10.0,
    )
    loaded = iter([Polytope(A=body.A, b=body.b, vertices=body.vertices) for _ in range(21)])
    report(
        "  same, body without hull incidence (e.g. read from JSON)",
        best_time_ms(lambda: minkowski_sum(next(loaded), cuboid), repeats=20),
    )
    all_sums = (body.vertices[:, None] + cuboid.vertices[None]).reshape(-1, 3)
    report(
        f"  generic path: hull of all {all_sums.shape[0]} vertex sums",
        best_time_ms(lambda: convex_hull(all_sums), repeats=20),
    )
    report(
        f"cspace_obstacle(cuboid, {body.num_facets}-facet body)",
        best_time_ms(lambda: cspace_obstacle(cuboid, body), repeats=20),
    )
    big_body = convex_hull(ellipsoid_surface(1000, rng))
    report(
        f"exact Minkowski sum: {big_body.num_facets}-facet hull ⊕ cuboid",
        best_time_ms(lambda: minkowski_sum(big_body, cuboid), repeats=20),
    )

    separated = cuboid.translate([2.0, 0.3, 0.1])
    overlapping = cuboid.translate([0.5, 0.3, 0.1])
    small = cuboid.translate([1.5, -0.2, 0.4])
    for name, first, second in (
        (f"{body.num_facets}-facet hull to a separated cuboid", body, separated),
        (f"{body.num_facets}-facet hull to an overlapping cuboid", body, overlapping),
        ("cuboid to cuboid", cuboid, small),
    ):
        by_coal, by_gjk = distance(first, second), max(0.0, gjk(first.vertices, second.vertices)[0])
        report(
            f"distance (coal): {name}",
            best_time_ms(lambda a=first, b=second: distance(a, b), repeats=200),
            None,
            f"d = {by_coal:.9f} m",
        )
        report(
            f"distance (hand-written GJK): {name}",
            best_time_ms(lambda a=first, b=second: gjk(a.vertices, b.vertices), repeats=200),
            None,
            f"d = {by_gjk:.9f} m, |coal - GJK| = {abs(by_coal - by_gjk):.1e} m",
        )
    fresh = convex_hull(ellipsoid_surface(300, rng))
    report(
        f"coal hull of a new {fresh.num_facets}-facet polytope (once per polytope)",
        best_time_ms(lambda: coal_shape(convex_hull(fresh.vertices)), repeats=20)
        - best_time_ms(lambda: convex_hull(fresh.vertices), repeats=20),
    )
    positions = rng.uniform(-2.0, 2.0, size=(1000, 3))

    def sweep_coal() -> list[float]:
        return [
            translated_distance(body, cuboid, position, common_point=False)[0]
            for position in positions
        ]

    def sweep_gjk() -> list[float]:
        vertices = body.vertices
        return [max(0.0, gjk(vertices + position, cuboid.vertices)[0]) for position in positions]

    gap = float(np.max(np.abs(np.array(sweep_coal()) - np.array(sweep_gjk()))))
    report(
        "clearance sweep (coal): 1000 x translated_distance(body, cuboid, p)",
        best_time_ms(sweep_coal, repeats=3),
    )
    report(
        "clearance sweep (hand-written GJK): 1000 x gjk(body + p, cuboid)",
        best_time_ms(sweep_gjk, repeats=3),
        None,
        f"max |coal - GJK| over the 1000 poses = {gap:.1e} m",
    )
    report(
        "signed_distance(point, 900-facet hull), outside",
        best_time_ms(lambda: signed_distance([1.0, 1.0, 1.0], body), repeats=200),
    )

    from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver

    def drake_qp(solver) -> float:
        program = MathematicalProgram()
        x = program.NewContinuousVariables(3, "x")
        y = program.NewContinuousVariables(3, "y")
        program.AddLinearConstraint(body.A, np.full(body.num_facets, -np.inf), body.b, x)
        program.AddLinearConstraint(separated.A, np.full(6, -np.inf), separated.b, y)
        difference = np.hstack([np.eye(3), -np.eye(3)])
        program.AddQuadraticCost(2.0 * difference.T @ difference, np.zeros(6), np.hstack([x, y]))
        result = solver.Solve(program)
        return float(np.linalg.norm(result.GetSolution(x) - result.GetSolution(y)))

    for solver in (ClarabelSolver(), OsqpSolver()):
        name = type(solver).__name__
        report(
            f"  (reference: Drake {name} QP on the H-forms)",
            best_time_ms(lambda solver=solver: drake_qp(solver), repeats=10),
            None,
            f"d = {drake_qp(solver):.6f} m",
        )

    for max_facets in (20, 50, 100):
        result = simplify(body, max_facets)
        report(
            f"simplify {body.num_facets}-facet hull to <= {max_facets} facets (greedy)",
            best_time_ms(lambda k=max_facets: simplify(body, k), repeats=3),
            None,
            f"{result.polytope.num_facets} facets, volume excess {100 * result.volume_excess:.2f}%",
        )
    template = simplify(body, 100, directions=fibonacci_directions(100))
    report(
        "simplify with 100 Fibonacci template directions",
        best_time_ms(lambda: simplify(body, 100, directions=fibonacci_directions(100)), 5),
        None,
        f"{template.polytope.num_facets} facets, volume excess {100 * template.volume_excess:.2f}%",
    )
    report(
        "Polytope.inflate(0.01) of the 900-facet hull",
        best_time_ms(lambda: body.inflate(0.01), repeats=10),
    )
    report(
        "Polytope.from_halfspaces of the 900-facet hull (one LP)",
        best_time_ms(lambda: Polytope.from_halfspaces(body.A, body.b), repeats=10),
    )


if __name__ == "__main__":
    main()
