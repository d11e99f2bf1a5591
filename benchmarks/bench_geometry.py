"""Timings of the polytope geometry core (prints figures and the target beside each).

Run: ``.venv/bin/python benchmarks/bench_geometry.py``. Each figure is the best of several
repeats (wall clock, one BLAS thread), which is the least disturbed by other load.

Targets: the hull of 1e5 points <= 50 ms; the exact Minkowski sum of a 900-facet hull and a
cuboid <= 10 ms; coal and the hand-written GJK agree on every distance (a correctness
target). Writes ``outputs/bench/geometry.json``; ``--quick`` times 1e4 points, few repeats.

Distances are timed twice on the same pairs: coal (what ``geometry.distance`` and the
clearance check use in 3-D) and the hand-written GJK (kept for other dimensions and common
points of overlapping sets), with the Drake QPs as the exact reference.
"""

import os

# Small products with an inner dimension of 3 are slower with OpenBLAS threads, badly so on
# a shared machine; the figures are single-threaded.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np
from _report import Target, write_results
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

FIGURES: dict[str, float] = {}
"""Each reported figure (ms), by name."""
QUICK = False
"""``--quick``: every timing is the best of at most two repeats."""


def best_time_ms(function, repeats: int = 10) -> float:
    """The best of ``repeats`` wall-clock timings of ``function()``, in milliseconds."""
    if QUICK:
        repeats = min(repeats, 2)
    function()
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        timings.append(time.perf_counter() - start)
    return 1e3 * min(timings)


def report(name: str, value_ms: float, target_ms: float | None = None, extra: str = "") -> None:
    FIGURES[name.strip()] = value_ms
    target = ""
    if target_ms is not None:
        verdict = "met" if value_ms <= target_ms else "MISSED"
        target = f"(target <= {target_ms:g} ms, {verdict})"
    print(f"{name:<58s} {value_ms:9.3f} ms  {target:<27s} {extra}".rstrip())


def ellipsoid_surface(count: int, rng: np.random.Generator) -> np.ndarray:
    points = rng.normal(size=(count, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    return points * [0.3, 0.2, 0.1]


def main(argv: list[str] | None = None) -> int:
    global QUICK
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1e4 points, at most 2 repeats")
    args = parser.parse_args(argv)
    QUICK = args.quick
    rng = np.random.default_rng(0)
    print("nerfreach geometry benchmark (best of repeats, wall clock)")
    cloud_size = 10_000 if QUICK else 100_000
    hull_label = f"hull of {cloud_size:.0e} uniform points in a cube".replace("e+0", "e")
    distance_gaps = []

    cube_cloud = rng.uniform(-1.0, 1.0, size=(cloud_size, 3))
    hull = convex_hull(cube_cloud)
    report(
        hull_label,
        best_time_ms(lambda: convex_hull(cube_cloud)),
        50.0,
        f"{hull.num_facets} facets, {hull.num_vertices} vertices",
    )
    report(
        "  (scipy ConvexHull alone, for reference)", best_time_ms(lambda: ConvexHull(cube_cloud))
    )
    ball_cloud = rng.normal(size=(cloud_size, 3))
    ball_cloud *= (rng.uniform(size=(cloud_size, 1)) ** (1 / 3)) / np.linalg.norm(
        ball_cloud, axis=1, keepdims=True
    )
    report("hull of 1e5 uniform points in a ball", best_time_ms(lambda: convex_hull(ball_cloud)))
    sphere_cloud = ellipsoid_surface(cloud_size, rng) / [0.3, 0.2, 0.1]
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
        distance_gaps.append(abs(by_coal - by_gjk))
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
    positions = rng.uniform(-2.0, 2.0, size=(100 if QUICK else 1000, 3))

    def sweep_coal() -> list[float]:
        return [
            translated_distance(body, cuboid, position, common_point=False)[0]
            for position in positions
        ]

    def sweep_gjk() -> list[float]:
        vertices = body.vertices
        return [max(0.0, gjk(vertices + position, cuboid.vertices)[0]) for position in positions]

    gap = float(np.max(np.abs(np.array(sweep_coal()) - np.array(sweep_gjk()))))
    distance_gaps.append(gap)
    report(
        f"clearance sweep (coal): {len(positions)} x translated_distance(body, cuboid, p)",
        best_time_ms(sweep_coal, repeats=3),
    )
    report(
        f"clearance sweep (hand-written GJK): {len(positions)} x gjk(body + p, cuboid)",
        best_time_ms(sweep_gjk, repeats=3),
        None,
        f"max |coal - GJK| over the {len(positions)} poses = {gap:.1e} m",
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
    minkowski_label = f"exact Minkowski sum: {body.num_facets}-facet hull ⊕ cuboid"
    targets = [
        Target(hull_label, FIGURES[hull_label], "<=", 50.0, "ms"),
        Target(minkowski_label, FIGURES[minkowski_label], "<=", 10.0, "ms"),
        Target(
            "largest |coal - GJK| distance", max(distance_gaps), "<=", 1e-6, "m", correctness=True
        ),
    ]
    return write_results("geometry", FIGURES, targets, quick=QUICK)


if __name__ == "__main__":
    raise SystemExit(main())
