"""Route + corridor build time (DESIGN §6b): the grid search and the Iris regions per scene.

For every hard scene (and S1/S2) over a few seeds it resolves the scenario, computes the
C-space obstacles (reported apart: that is the scenario's cost, paid once), then times
``plan_route`` and ``build_corridor`` with the scenario's settings and prints per scene the
median and worst of route, corridor and their sum over the seeds (wall time, and the
process's CPU time for the sum, which a loaded machine inflates less), the number of regions,
the route's length, and the statuses. The targets of issue 7 (route + corridor) are
<= 0.3 s at 100 obstacles (clutter100) and <= 2 s at 1000 (clutter1000). The machine's load
average is printed beside the figures: timings on a shared machine are noisy. A
correctness target: every scene but ``noroute`` gets a route and a corridor that covers it
("found", "ok"), and ``noroute`` gets "no route". Writes ``outputs/bench/corridor_build.json``.

Usage::

    .venv/bin/python benchmarks/bench_corridor_build.py                 # all scenes, seeds 0-2
    .venv/bin/python benchmarks/bench_corridor_build.py --seeds 0-4 --scenes clutter100
    .venv/bin/python benchmarks/bench_corridor_build.py --quick     # seed 0 of three scenes
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _report import Target, write_results
from bench_navigation import parse_seeds

from nerfreach.planning.paths.corridor import build_corridor
from nerfreach.planning.paths.route import plan_route
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

SCENES = (
    "clutter100",
    "clutter1000",
    "forest",
    "window",
    "slalom",
    "bugtrap",
    "maze",
    "noroute",
    "s1",
    "s2",
)
TARGETS_S = {"clutter100": 0.3, "clutter1000": 2.0}
QUICK_SCENES = ("clutter100", "noroute", "s2")
NO_ROUTE_SCENES = ("noroute",)


def build_once(name: str, seed: int) -> dict:
    """Resolves one scene and times its route and corridor."""
    resolved = resolve_scenario(load_scenario(scenario_path(name), seed=seed))
    began = time.perf_counter()
    obstacles = resolved.cspace_obstacles()
    cspace_s = time.perf_counter() - began
    began, cpu = time.perf_counter(), time.process_time()
    route = plan_route(
        resolved.free_arena,
        obstacles,
        resolved.start_position,
        resolved.goal,
        resolved.route_settings,
    )
    route_s = time.perf_counter() - began
    corridor = build_corridor(route, resolved.free_arena, obstacles, resolved.corridor_settings)
    total_s = time.perf_counter() - began
    corridor_s = total_s - route_s
    total_cpu_s = time.process_time() - cpu
    return {
        "obstacles": len(obstacles),
        "cspace_s": cspace_s,
        "route_s": route_s,
        "corridor_s": corridor_s,
        "total_s": total_s,
        "total_cpu_s": total_cpu_s,
        "regions": corridor.num_regions,
        "length": route.length(),
        "route": route.status,
        "corridor": corridor.status,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=parse_seeds, default=None, help="default 0-2")
    parser.add_argument("--scenes", nargs="*", default=None, choices=SCENES)
    parser.add_argument("--quick", action="store_true", help=f"seed 0 of {', '.join(QUICK_SCENES)}")
    args = parser.parse_args(argv)
    seeds = args.seeds or ([0] if args.quick else parse_seeds("0-2"))
    scenes = args.scenes or list(QUICK_SCENES if args.quick else SCENES)
    figures: dict[str, dict] = {}
    targets: list[Target] = []
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    header = (
        f"{'scene':<12} {'obst':>5} {'seeds':>5} {'cspace_s':>8} {'route_s':>14} "
        f"{'corridor_s':>14} {'total_s':>14} {'total_cpu_s':>14} {'target':>6} "
        f"{'regions':>7} {'route_m':>7}  statuses"
    )
    print(header)
    print("-" * len(header))
    for name in scenes:
        rows = [build_once(name, seed) for seed in seeds]

        def cell(key: str, rows=rows) -> str:
            values = np.array([row[key] for row in rows])
            return f"{np.median(values):.3f}/{values.max():.3f}"

        statuses = sorted({f"{row['route']}|{row['corridor']}" for row in rows})
        target = TARGETS_S.get(name)
        print(
            f"{name:<12} {rows[0]['obstacles']:>5} {len(rows):>5} "
            f"{np.median([r['cspace_s'] for r in rows]):>8.3f} {cell('route_s'):>14} "
            f"{cell('corridor_s'):>14} {cell('total_s'):>14} {cell('total_cpu_s'):>14} "
            f"{'-' if target is None else f'{target:g}':>6} "
            f"{np.median([r['regions'] for r in rows]):>7.0f} "
            f"{np.median([r['length'] for r in rows]):>7.2f}  {', '.join(statuses)}"
        )
        figures[name] = {
            "obstacles": rows[0]["obstacles"],
            "seeds": list(seeds),
            **{
                f"{key}_{stat}": float(fn([row[key] for row in rows]))
                for key in ("route_s", "corridor_s", "total_s", "total_cpu_s")
                for stat, fn in (("median", np.median), ("max", np.max))
            },
            "regions_median": float(np.median([row["regions"] for row in rows])),
            "statuses": statuses,
        }
        if target is not None:
            worst = figures[name]["total_s_max"]
            targets.append(Target(f"{name} route + corridor, worst", worst, "<=", target, "s"))
        expected = "no route|no route" if name in NO_ROUTE_SCENES else "found|ok"
        targets.append(
            Target(f"{name} statuses", ", ".join(statuses), "==", expected, correctness=True)
        )
    print(
        "cells: median/worst over the seeds; total = route + corridor (C-space apart), wall "
        "time and this process's CPU time (close to the wall time on an idle machine)"
    )
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return write_results("corridor_build", figures, targets, quick=args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
