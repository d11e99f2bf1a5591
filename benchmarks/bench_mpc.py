"""MPC tick time, QP backends side by side (``--backends``).

Closed-loop runs (exact ZOH integration, random actuation error inside W) from (0.5, 0.5, 0.5)
to a goal box at (7.5, 7.5, 7.5) among 10 random cuboids (horizon 20, a 0.6 m cuboid body,
mode "facets"), for several seeds; each tick is timed (row selection, update, solve, check).
Every backend named in ``--backends`` runs on the same seeds, seed by seed in turn, so that
all see the same load: a condensed-QP backend (``MpcSettings.backend``: "daqp", "piqp",
"osqp", "drake-clarabel", "drake-osqp", "cvxpy") or the uncondensed program ("program": one
persistent OSQP workspace; "program-drake": Drake's OsqpSolver on it).

Packaged scenes: S2 (facets), clutter100 and clutter1000 (corridor: route and Iris regions
first, then the MPC alone in closed loop) report the same tick figures and the time to goal,
per backend. Last, scenario S1 runs through the whole Drake diagram (MPC, reachable-set
estimator, plant; no NeRF steps) for a few seeds per backend and its simulated time is
compared with the wall time.

Targets (first backend of ``--backends``): 10-cuboid tick median <= 0.5 ms, p99 <= 1.5 ms;
S2 tick <= 0.8 / 2.5 ms; clutter1000 tick <= 1.0 / 3 ms; S1 diagram >= 60x real time; time
to goal S1 <= 4.85 s and S2 <= 5.0 s; every applied input in U ⊖ W. Wall times depend on the
machine's load (printed beside them); read the ratios between backends of one run.

``--compare GIT_REF`` prints only the scene figures, for this tree and for the code of a git
commit side by side (each run in a fresh process). Writes ``outputs/bench/mpc.json``;
``--quick`` runs one seed of 30 ticks, S2 and one S1 diagram run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _report import Target, write_results
from git_tree import ROOT, exported_tree

from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, MpcSettings, rollout
from nerfreach.planning.qp import BACKEND_NAMES

ARENA = Polytope.box([0, 0, 0], [8, 8, 8])
BODY = Polytope.box([-0.3, -0.3, -0.3], [0.3, 0.3, 0.3])
GOAL = Polytope.box([7.1, 7.1, 7.1], [7.9, 7.9, 7.9])
START = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
FIGURES: dict[str, dict] = {}
"""Each printed block's tick figures (``print_figures``), by its label."""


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


BACKENDS = ("program", "program-drake", *BACKEND_NAMES)
"""The names ``--backends`` takes."""


def with_backend(settings: MpcSettings, backend: str) -> MpcSettings:
    """``settings`` solved by ``backend`` (one of ``BACKENDS``)."""
    if backend == "program-drake":
        return replace(settings, backend="program", solver_backend="drake")
    return replace(settings, backend=backend)


def run(settings: MpcSettings, seed: int, ticks: int) -> dict:
    obstacles = random_cuboids(seed)
    problem = MpcProblem(settings, ARENA, BODY, GOAL, obstacles, None)
    return closed_loop(problem, START, seed, ticks, GOAL.contains, stop_at_goal=False)


def closed_loop(
    problem: MpcProblem, state: np.ndarray, seed: int, ticks: int, in_goal, stop_at_goal: bool
) -> dict:
    """Runs ``problem`` for ``ticks`` ticks from ``state`` (exact ZOH, actuation error drawn
    in W from seed ``100 + seed``) and returns each tick's wall, CPU and in-OSQP times and
    iterations, the refined ticks, the fallbacks and the time the goal was first reached
    (``in_goal(position)``; None if never). ``stop_at_goal`` ends the run there."""
    settings = problem.settings
    rng = np.random.default_rng(100 + seed)
    state = state.copy()
    wall, cpu, solver, iterations = [], [], [], []
    refined = 0
    input_excess = -np.inf  # the largest |u_i| beyond U ⊖ W over the applied inputs
    reached = None
    for tick in range(ticks):
        cpu_start = time.process_time()
        plan = problem.solve(state, time=tick * settings.time_step)
        cpu.append(1e3 * (time.process_time() - cpu_start))
        wall.append(plan.solve_ms)
        solver.append(plan.solver_ms)
        iterations.append(plan.iterations)
        refined += "refine" in plan.status
        input_excess = max(
            input_excess, float(np.max(np.abs(plan.inputs[0]))) - settings.nominal_acceleration
        )
        w = rng.uniform(-settings.actuation_error, settings.actuation_error, 3)
        state = rollout(state, (plan.inputs[0] + w)[None], settings.time_step)[-1]
        if reached is None and in_goal(state[:3]):
            reached = (tick + 1) * settings.time_step
            if stop_at_goal:
                break
    return {
        "wall": wall,
        "cpu": cpu,
        "solver": solver,
        "iterations": iterations,
        "fallbacks": problem.fallback_count,
        "refined": refined,
        "reached": reached,
        "input_excess": input_excess,
    }


def scene_run(name: str, ticks: int, seed: int = 0, backend: str | None = None) -> dict:
    """A packaged scenario's MPC alone in closed loop (exact ZOH, actuation error in W); in
    corridor mode the route and corridor are planned first (their time reported apart)."""
    from nerfreach.planning.paths.corridor import plan_corridor
    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    resolved = resolve_scenario(load_scenario(scenario_path(name), seed=seed))
    settings = resolved.mpc_settings()
    if backend is not None:
        settings = with_backend(settings, backend)
    problem = MpcProblem(
        settings, resolved.arena, resolved.body, resolved.goal, list(resolved.obstacles), None
    )
    state = resolved.start_state.copy()
    corridor_s = 0.0
    if settings.mode == "corridor":
        began = time.perf_counter()
        corridor = plan_corridor(
            resolved.free_arena,
            resolved.cspace_obstacles(),
            state[:3],
            resolved.goal,
            resolved.route_settings,
            resolved.corridor_settings,
        )
        corridor_s = time.perf_counter() - began
        problem.set_corridor(corridor)
    return {
        "mode": settings.mode,
        "obstacles": len(resolved.obstacles),
        "corridor_s": corridor_s,
        **closed_loop(problem, state, seed, ticks, resolved.goal_reached, stop_at_goal=True),
    }


def print_figures(label: str, merged: dict) -> None:
    ticks = len(merged["wall"])
    print(f"\n[{label}]")
    print(f"  tick wall ms   {summary(merged['wall'])}   (target median <= 2, p99 <= 10)")
    print(f"  tick CPU ms    {summary(merged['cpu'])}")
    if "solver" in merged:
        print(f"  in solver ms   {summary(merged['solver'])}")
    print(f"  solver iters   {summary(merged['iterations'])}")
    print(f"  refined ticks  {merged['refined']} of {ticks}")
    print(f"  fallbacks      {merged['fallbacks']} of {ticks} ticks")
    FIGURES[label] = {
        "ticks": ticks,
        **{
            f"{key}_{stat}": float(fn(np.asarray(merged[key])))
            for key in ("wall", "cpu", "iterations")
            for stat, fn in (
                ("median", np.median),
                ("p99", lambda v: np.percentile(v, 99)),
                ("max", np.max),
            )
        },
        "refined": merged["refined"],
        "fallbacks": merged["fallbacks"],
    }


def summary(values: list[float]) -> str:
    v = np.asarray(values)
    return (
        f"median {np.median(v):6.2f}  p95 {np.percentile(v, 95):6.2f}  "
        f"p99 {np.percentile(v, 99):6.2f}  max {v.max():6.2f}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--ticks", type=int, default=120)
    parser.add_argument("--s1-seeds", type=int, default=3, help="S1 runs per backend")
    parser.add_argument(
        "--backends",
        type=lambda text: text.split(","),
        default=["daqp", "program"],
        help=f"comma-separated, side by side, the first one judged: {', '.join(BACKENDS)}",
    )
    parser.add_argument(
        "--scenes",
        nargs="*",
        default=["s2", "clutter100", "clutter1000"],
        help="packaged scenarios for the tick figures of their own mode",
    )
    parser.add_argument("--scene-ticks", type=int, default=200)
    parser.add_argument(
        "--scene-seeds", type=int, default=1, help="scene seeds 0..K-1, pooled per scene"
    )
    parser.add_argument(
        "--compare",
        metavar="GIT_REF",
        help="also run the packaged scenes with the code of this git commit (exported to a "
        "temporary folder), interleaved seed by seed with this tree's runs, each run in a "
        "fresh process, so that both see the same load; figures side by side",
    )
    parser.add_argument("--quick", action="store_true", help="1 seed x 30 ticks, S2, one S1 run")
    args = parser.parse_args()
    unknown = [name for name in args.backends if name not in BACKENDS]
    if unknown:
        parser.error(f"--backends: unknown {', '.join(unknown)} (known: {', '.join(BACKENDS)})")
    if args.compare:
        compare_scenes(args.compare, args.scenes, args.scene_ticks, args.scene_seeds)
        return 0
    if args.quick:
        args.seeds, args.ticks = 1, 30
        args.scenes, args.scene_ticks, args.scene_seeds, args.s1_seeds = ["s2"], 30, 1, 1
    base = MpcSettings(horizon=20, time_step=0.1)
    print(f"MPC tick, horizon {base.horizon}, 10 cuboids, {args.seeds} seeds x {args.ticks}")
    print(f"backends side by side: {', '.join(args.backends)}")
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    cuboid_runs: dict[str, list[dict]] = {name: [] for name in args.backends}
    for seed in range(args.seeds):
        for name in args.backends:
            cuboid_runs[name].append(run(with_backend(base, name), seed, args.ticks))
    load = os.getloadavg()[0]
    input_excess = -np.inf
    for name, runs in cuboid_runs.items():
        merged = _merged(runs)
        input_excess = max([input_excess, *(r["input_excess"] for r in runs)])
        print_figures(f"10 cuboids, {name}", merged)
        reached = ", ".join("-" if r is None else f"{r:.1f}" for r in merged["reached"])
        print(f"  goal reached at (s, per seed): {reached}  (load average {load:.2f})")
    scene_labels: dict[tuple[str, str], str] = {}
    reached_at: dict[tuple[str, str], list] = {}
    for scene in args.scenes:
        runs_of: dict[str, list[dict]] = {name: [] for name in args.backends}
        for seed in range(args.scene_seeds):
            for name in args.backends:
                runs_of[name].append(scene_run(scene, args.scene_ticks, seed, name))
        load = os.getloadavg()[0]
        for name, runs in runs_of.items():
            input_excess = max([input_excess, *(r["input_excess"] for r in runs)])
            scene_labels[(scene, name)] = print_scene(f"{scene}, {name}", runs, load)
            reached_at[(scene, name)] = [r["reached"] for r in runs]
    speeds: dict[str, tuple[float, float | None]] = {}
    if args.s1_seeds > 0:
        for name in args.backends:
            speeds[name] = s1_speed(args.s1_seeds, name)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")
    first = args.backends[0]
    targets = _targets(first, scene_labels, reached_at, speeds.get(first))
    targets.append(
        Target("largest applied |u_i| beyond U ⊖ W", input_excess, "<=", 1e-9, "m/s²", True)
    )
    return write_results("mpc", FIGURES, targets, quick=args.quick)


def _merged(runs: list[dict]) -> dict:
    """The runs of one backend pooled."""
    merged: dict = {key: sum((r[key] for r in runs), []) for key in ("wall", "cpu", "solver")}
    merged["iterations"] = sum((r["iterations"] for r in runs), [])
    merged["fallbacks"] = sum(r["fallbacks"] for r in runs)
    merged["refined"] = sum(r["refined"] for r in runs)
    merged["reached"] = [r["reached"] for r in runs]
    return merged


def _targets(
    backend: str,
    scene_labels: dict[tuple[str, str], str],
    reached_at: dict[tuple[str, str], list],
    speed: tuple[float, float | None] | None,
) -> list[Target]:
    """The issue's targets for ``backend`` (the figures printed under its labels)."""
    label = f"10 cuboids, {backend}"
    targets = [
        Target(f"{label}: tick median", FIGURES[label]["wall_median"], "<=", 0.5, "ms"),
        Target(f"{label}: tick p99", FIGURES[label]["wall_p99"], "<=", 1.5, "ms"),
    ]
    for scene, median, p99 in (("s2", 0.8, 2.5), ("clutter1000", 1.0, 3.0)):
        if (scene, backend) in scene_labels:
            figures = FIGURES[scene_labels[(scene, backend)]]
            targets.append(
                Target(f"{scene} tick median", figures["wall_median"], "<=", median, "ms")
            )
            targets.append(Target(f"{scene} tick p99", figures["wall_p99"], "<=", p99, "ms"))
    times = [t for t in reached_at.get(("s2", backend), []) if t is not None]
    if times:
        targets.append(Target("S2 time to goal (MPC alone)", max(times), "<=", 5.0, "s"))
    if speed is not None:
        FIGURES["s1_realtime_factor"] = {"value": speed[0]}
        targets.append(Target("S1 diagram, times real time", speed[0], ">=", 60.0))
        if speed[1] is not None:
            targets.append(Target("S1 time to goal (diagram)", speed[1], "<=", 4.85, "s"))
    return targets


def print_scene(title: str, runs: list[dict], load: float) -> str:
    """Prints the pooled tick figures of one scene's ``scene_run`` results (one per seed);
    returns the label it printed them under."""
    result: dict = {key: sum((r[key] for r in runs), []) for key in ("wall", "cpu", "iterations")}
    for key in ("refined", "fallbacks"):
        result[key] = sum(r[key] for r in runs)
    first = runs[0]
    title += f": {first['obstacles']} obstacles, mode {first['mode']}"
    if first["mode"] == "corridor":
        build = ", ".join(f"{r['corridor_s']:.2f}" for r in runs)
        title += f", route + corridor {build} s"
    title += f", seeds 0-{len(runs) - 1}"
    print_figures(title, result)
    reached = ", ".join("-" if r["reached"] is None else f"{r['reached']:.1f}" for r in runs)
    print(f"  goal reached at (s, per seed): {reached}  (load average {load:.2f})")
    return title


def _scene_run_in(tree: Path, name: str, ticks: int, seed: int) -> dict:
    """``scene_run`` in a fresh Python process whose ``nerfreach`` and ``bench_mpc`` are
    those of ``tree`` (the working directory comes first on a ``-c`` process's path)."""
    code = (
        "import json, sys; sys.path.insert(0, 'benchmarks'); import bench_mpc; "
        f"print(json.dumps(bench_mpc.scene_run({name!r}, {ticks}, {seed})))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(
            f"bench_mpc --compare: {name} seed {seed} in {tree} failed:\n{done.stderr}"
        )
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare_scenes(ref: str, scenes: list[str], ticks: int, seeds: int) -> None:
    """Tick figures of the packaged scenes for this tree and for git commit ``ref``."""
    with exported_tree(ref) as (commit, work):
        print(f"packaged scenes, this tree vs {ref} ({commit}); each run in a fresh process")
        print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        trees = {"this tree": ROOT, f"{ref} ({commit})": work}
        for name in scenes:
            runs: dict[str, list[dict]] = {label: [] for label in trees}
            for seed in range(seeds):
                for label, tree in trees.items():
                    runs[label].append(_scene_run_in(tree, name, ticks, seed))
            load = os.getloadavg()[0]
            for label, pooled in runs.items():
                print_scene(f"{name}, {label}", pooled, load)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


def s1_speed(num_seeds: int, backend: str) -> tuple[float, float | None]:
    """Prints and returns how much faster than real time the S1 diagram simulates with
    ``backend``, and the longest time to goal over the seeds (None if one never got there)."""
    import dataclasses
    import tempfile

    from nerfreach.runs import simulate
    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    simulated = wall = 0.0
    goal_times: list[float | None] = []
    with tempfile.TemporaryDirectory(prefix="bench_mpc_s1_") as work:
        for seed in range(num_seeds):
            scenario = load_scenario(scenario_path("s1"), seed=seed)
            program = backend == "program-drake"
            mpc = dataclasses.replace(scenario.mpc, backend="program" if program else backend)
            resolved = resolve_scenario(dataclasses.replace(scenario, mpc=mpc))
            metrics = simulate(resolved, Path(work) / str(seed), seed=seed, figures=False)
            simulated += metrics.sim_time_s
            wall += metrics.sim_wall_s
            goal_times.append(metrics.time_to_goal_s)
    longest = None if None in goal_times else max(t for t in goal_times if t is not None)
    print(
        f"\n[S1 diagram, {backend}, seeds 0-{num_seeds - 1}] {simulated:.0f} s simulated in "
        f"{wall:.2f} s wall: {simulated / wall:.1f}x real time, time to goal "
        f"{', '.join('-' if t is None else f'{t:.2f}' for t in goal_times)} s "
        f"(load average {os.getloadavg()[0]:.2f})"
    )
    return simulated / wall, longest


if __name__ == "__main__":
    raise SystemExit(main())
