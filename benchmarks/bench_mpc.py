"""MPC tick time: horizon 20, 10 random cuboids in an 8 m arena, a 0.6 m cuboid body.

Closed-loop runs (exact ZOH integration, random actuation error inside W) from (0.5, 0.5, 0.5)
to a goal box at (7.5, 7.5, 7.5), for several seeds; each tick is timed (facet selection,
update, solve, check). For each solver backend ("osqp": the osqp package with one persistent,
warm-started workspace; "drake": Drake's OsqpSolver on the MathematicalProgram), built-once
(updated in place) and rebuilt-each-tick are run side by side on the same seeds. Targets:
median <= 2 ms, p99 <= 10 ms (built once, default backend).

Last, scenario S1 runs through the whole Drake diagram (MPC, reachable-set estimator, plant,
Meshcat recording; no NeRF steps) for a few seeds and its simulated time is compared with
the wall time. Target: at least 10x faster than real time. `bench_navigation.py` runs S1 and
S2 for seeds 0-19 with the full table.

Wall times depend on the machine's load; the CPU time of the process is printed beside them.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, MpcSettings, rollout

ARENA = Polytope.box([0, 0, 0], [8, 8, 8])
BODY = Polytope.box([-0.3, -0.3, -0.3], [0.3, 0.3, 0.3])
GOAL = Polytope.box([7.1, 7.1, 7.1], [7.9, 7.9, 7.9])
START = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])


def random_cuboids(seed: int, count: int = 10) -> list[Polytope]:
    """Cuboids with centers in [1, 7]^3 and sides 0.6-1.6 m, clear of start and goal."""
    rng = np.random.default_rng(seed)
    cuboids = []
    while len(cuboids) < count:
        center = rng.uniform(1.0, 7.0, 3)
        half = rng.uniform(0.3, 0.8, 3)
        if min(np.linalg.norm(center - 0.5), np.linalg.norm(center - 7.5)) < 2.0:
            continue
        cuboids.append(Polytope.box(center - half, center + half))
    return cuboids


def run(settings: MpcSettings, seed: int, ticks: int, rebuild: bool) -> dict:
    obstacles = random_cuboids(seed)
    problem = MpcProblem(settings, ARENA, BODY, GOAL, obstacles, None, rebuild_each_tick=rebuild)
    rng = np.random.default_rng(100 + seed)
    state = START.copy()
    wall, cpu, solver, iterations = [], [], [], []
    reached = None
    for tick in range(ticks):
        cpu_start = time.process_time()
        plan = problem.solve(state, time=tick * settings.time_step)
        cpu.append(1e3 * (time.process_time() - cpu_start))
        wall.append(plan.solve_ms)
        solver.append(plan.solver_ms)
        iterations.append(plan.iterations)
        w = rng.uniform(-settings.actuation_error, settings.actuation_error, 3)
        state = rollout(state, (plan.inputs[0] + w)[None], settings.time_step)[-1]
        if reached is None and GOAL.contains(state[:3]):
            reached = tick * settings.time_step
    return {
        "wall": wall,
        "cpu": cpu,
        "solver": solver,
        "iterations": iterations,
        "fallbacks": problem.fallback_count,
        "reached": reached,
    }


def summary(values: list[float]) -> str:
    v = np.asarray(values)
    return (
        f"median {np.median(v):6.2f}  p95 {np.percentile(v, 95):6.2f}  "
        f"p99 {np.percentile(v, 99):6.2f}  max {v.max():6.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--ticks", type=int, default=120)
    parser.add_argument("--s1-seeds", type=int, default=5, help="S1 runs for the speed figure")
    parser.add_argument(
        "--backends", nargs="+", default=["osqp", "drake"], choices=["osqp", "drake"]
    )
    args = parser.parse_args()
    base = MpcSettings(horizon=20, time_step=0.1)
    print(f"MPC tick, horizon {base.horizon}, 10 cuboids, {args.seeds} seeds x {args.ticks}")
    print(f"default backend: {base.solver_backend}")
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    results = {}
    variants = [
        (f"{backend}, {label}", backend, rebuild)
        for backend in args.backends
        for label, rebuild in (("built once", False), ("rebuilt each tick", True))
    ]
    for label, backend, rebuild in variants:
        settings = replace(base, solver_backend=backend)
        runs = [run(settings, seed, args.ticks, rebuild) for seed in range(args.seeds)]
        merged = {key: sum((r[key] for r in runs), []) for key in ("wall", "cpu", "solver")}
        merged["iterations"] = sum((r["iterations"] for r in runs), [])
        merged["fallbacks"] = sum(r["fallbacks"] for r in runs)
        merged["reached"] = [r["reached"] for r in runs]
        results[label] = merged
    for label, merged in results.items():
        ticks = len(merged["wall"])
        print(f"\n[{label}]")
        print(f"  tick wall ms   {summary(merged['wall'])}   (target median <= 2, p99 <= 10)")
        print(f"  tick CPU ms    {summary(merged['cpu'])}   (target median <= 2, p99 <= 10)")
        print(f"  in OSQP ms     {summary(merged['solver'])}")
        print(f"  OSQP iters     {summary(merged['iterations'])}")
        print(f"  fallbacks      {merged['fallbacks']} of {ticks} ticks")
        reached = ", ".join("-" if r is None else f"{r:.1f}" for r in merged["reached"])
        print(f"  goal reached at (s, per seed): {reached}")
    if args.s1_seeds > 0:
        s1_speed(args.s1_seeds)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


def s1_speed(num_seeds: int) -> None:
    """Prints how much faster than real time the S1 diagram simulates."""
    import tempfile
    from pathlib import Path

    from nerfreach.runs import simulate
    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    simulated = wall = 0.0
    with tempfile.TemporaryDirectory(prefix="bench_mpc_s1_") as work:
        for seed in range(num_seeds):
            resolved = resolve_scenario(load_scenario(scenario_path("s1"), seed=seed))
            metrics = simulate(resolved, Path(work) / str(seed), seed=seed, figures=False)
            simulated += metrics.sim_time_s
            wall += metrics.sim_wall_s
    print(
        f"\n[S1 diagram, seeds 0-{num_seeds - 1}] {simulated:.0f} s simulated in {wall:.2f} s "
        f"wall: {simulated / wall:.1f}x real time   (target >= 10x, NeRF steps excluded)"
    )


if __name__ == "__main__":
    main()
