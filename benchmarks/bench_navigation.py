"""Navigation benchmark: S1 and S2 over many seeds, with random actuation error inside W.

For every scenario and seed it runs the whole diagram (``nerfreach.runs.simulate``:
MPC, reachable sets, plant with a seeded actuation error, Meshcat recording) and prints a
table: goal reached, time to goal, the independent check's minimum clearance and collision
count, fallbacks, and the MPC's median solve time. Runs where the coarse C-space grid finds
no path (``nerfreach.scenarios.path_exists``) are flagged and not counted against the goal
target. It also prints S1's simulated speed against real time (NeRF steps excluded: the
scenarios use hulls already on disk or built in).

Targets: zero collisions in every run; the goal reached in every run where a path exists;
S1 simulated at least 10x faster than real time. The first two are correctness targets
(counted in ``--quick`` runs too). Writes ``outputs/bench/navigation.json``.

Usage::

    .venv/bin/python benchmarks/bench_navigation.py            # S1 and S2, seeds 0-19
    .venv/bin/python benchmarks/bench_navigation.py --quick    # seed 0
    .venv/bin/python benchmarks/bench_navigation.py --seeds 0-4,7 --scenarios s1
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from _report import Target, write_results

from nerfreach.runs import simulate
from nerfreach.scenarios import load_scenario, path_exists, resolve_scenario, scenario_path

REALTIME_TARGET = 10.0


def parse_seeds(text: str) -> list[int]:
    """Parses ``"0-19"``, ``"0,3,5"`` or ``"0-4,7"`` into a list of seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            first, last = (int(value) for value in part.split("-", 1))
            seeds.extend(range(first, last + 1))
        else:
            seeds.append(int(part))
    if not seeds:
        raise argparse.ArgumentTypeError(f"--seeds: expected e.g. 0-19 or 0,3,5, got {text!r}")
    return seeds


def run_one(name: str, seed: int, work_dir: Path) -> dict:
    """Simulates one scenario and seed; returns its metrics plus ``path_exists``."""
    resolved = resolve_scenario(load_scenario(scenario_path(name), seed=seed))
    exists = bool(path_exists(resolved))
    run_dir = work_dir / f"{name}_seed{seed}"
    start = time.perf_counter()
    metrics = simulate(resolved, run_dir, seed=seed, figures=False).to_dict()
    metrics["run_wall_s"] = time.perf_counter() - start
    metrics["path_exists"] = exists
    shutil.rmtree(run_dir, ignore_errors=True)  # recordings are a few MB each
    return metrics


def _format(value, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def print_table(name: str, rows: list[dict]) -> dict:
    """Prints one scenario's per-seed table and its totals; returns the totals."""
    header = (
        f"{'seed':>4} {'path':>4} {'goal':>4} {'t_goal[s]':>9} {'min_clr[m]':>10} "
        f"{'collis':>6} {'fallbk':>6} {'med_ms':>7} {'p95_ms':>7} {'sim/real':>8}"
    )
    print(f"\n{name.upper()}")
    print(header)
    print("-" * len(header))
    for row in rows:
        solve = row["mpc_solve_ms"]
        flag = "" if row["path_exists"] else "  <- no path found"
        print(
            f"{row['seed']:>4} {_format(row['path_exists']):>4} {_format(row['goal_reached']):>4} "
            f"{_format(row['time_to_goal_s'], 1):>9} {_format(row['min_clearance_m'], 3):>10} "
            f"{row['collisions']:>6} {row['fallbacks']:>6} {solve['median']:>7.2f} "
            f"{solve['p95']:>7.2f} {_format(row['realtime_factor'], 1):>8}{flag}"
        )
    with_path = [row for row in rows if row["path_exists"]]
    reached = sum(row["goal_reached"] for row in with_path)
    collisions = sum(row["collisions"] for row in rows)
    colliding_runs = sum(row["collisions"] > 0 for row in rows)
    fallbacks = sum(row["fallbacks"] for row in rows)
    ticks = sum(row["mpc_ticks"] for row in rows)
    clearances = [row["min_clearance_m"] for row in rows if row["min_clearance_m"] is not None]
    print(
        f"totals: runs {len(rows)}, no path found {len(rows) - len(with_path)}, "
        f"goal reached {reached}/{len(with_path)} where a path exists (target: all), "
        f"collisions {collisions} in {colliding_runs} runs (target: 0), "
        f"fallbacks {fallbacks}/{ticks} ticks, "
        f"smallest clearance {min(clearances) if clearances else float('nan'):.3f} m"
    )
    missed = [row["seed"] for row in with_path if not row["goal_reached"]]
    if missed:
        print(f"  goal missed (path exists) for seeds {missed}")
    return {
        "runs": len(rows),
        "seeds": [row["seed"] for row in rows],
        "no_path_found": len(rows) - len(with_path),
        "goal_reached": reached,
        "with_path": len(with_path),
        "collisions": collisions,
        "fallbacks": fallbacks,
        "ticks": ticks,
        "min_clearance_m": min(clearances) if clearances else None,
        "time_to_goal_s": [row["time_to_goal_s"] for row in rows],
        "tick_median_ms": [row["mpc_solve_ms"]["median"] for row in rows],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=parse_seeds, default=None, help="e.g. 0-19 or 0,3,5")
    parser.add_argument("--quick", action="store_true", help="seed 0 only")
    parser.add_argument(
        "--scenarios", nargs="+", default=["s1", "s2"], help="packaged scenario names"
    )
    args = parser.parse_args(argv)
    seeds = args.seeds or ([0] if args.quick else list(range(20)))

    all_rows: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_navigation_") as work:
        for name in args.scenarios:
            rows = []
            for seed in seeds:
                metrics = run_one(name, seed, Path(work))
                rows.append(metrics)
                print(
                    f"  {name} seed {seed}: goal {_format(metrics['goal_reached'])}, "
                    f"collisions {metrics['collisions']}, {metrics['run_wall_s']:.1f} s",
                    flush=True,
                )
            all_rows[name] = rows
    figures: dict[str, dict] = {}
    targets: list[Target] = []
    for name, rows in all_rows.items():
        totals = figures[name] = print_table(name, rows)
        targets.append(Target(f"{name} collisions", totals["collisions"], "==", 0, "", True))
        targets.append(
            Target(
                f"{name} goal reached where a path exists",
                totals["goal_reached"],
                "==",
                totals["with_path"],
                correctness=True,
            )
        )

    if "s1" in all_rows:
        rows = all_rows["s1"]
        factors = [row["realtime_factor"] for row in rows if row["realtime_factor"]]
        sim_time = sum(row["sim_time_s"] for row in rows)
        wall = sum(row["sim_wall_s"] for row in rows)
        print(
            f"\nS1 simulated speed: {sim_time / wall:.1f}x real time overall "
            f"({sim_time:.0f} s simulated in {wall:.1f} s; per run median "
            f"{statistics.median(factors):.1f}x, min {min(factors):.1f}x) "
            f"(target >= {REALTIME_TARGET:.0f}x; MPC, reachable sets, plant and Meshcat "
            f"recording included, NeRF steps excluded)"
        )
        figures["s1_realtime_factor"] = {"value": sim_time / wall}
        targets.append(Target("S1 simulated, times real time", sim_time / wall, ">=", 10.0))
    return write_results("navigation", figures, targets, quick=args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
