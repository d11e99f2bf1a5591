"""Clutter benchmark: the hard scenes in the three planning modes (DESIGN §6b, issue 7).

For every packaged hard scene (forest, window, slalom, bugtrap, maze, clutter100,
clutter1000, noroute) and mode (``facets``, ``facets`` + the global guide, ``corridor``) it
simulates the whole diagram (``nerfreach.runs.run_navigation``: MPC, reachable sets, plant
with seeded actuation and measurement errors; no recording) over several seeds and prints one
row per scene and mode: success (goal reached; for a scene without a route: ended without a
collision, holding), collisions of the independent clearance check, the MPC tick's median
and p99 over all ticks of all seeds, the route + corridor build (corridor mode; the guide's
build in guide mode), the time to goal, fallbacks and re-plans. The facets runs (plain and
guided) with 1000 obstacles are capped at ``--cap-1000`` seconds (their ticks take most of a
second each, so a whole run takes many minutes); their rows say so.

It then measures the MPC tick against the obstacle count (10, 100, 1000 random cuboids,
clutter1000's generator) for both modes over a short run, and draws it as
``bench_clutter.png``; and compares the time to goal on S1 and S2 in corridor mode with
facets mode (target: within 10 %).

Targets (issue 7): success 100 % where a route exists; 0 collisions everywhere; route +
corridor build ≤ 0.3 s at 100 obstacles and ≤ 2 s at 1000; corridor tick at 1000 obstacles
median ≤ 2 ms and p99 ≤ 10 ms; S1/S2 time to goal corridor vs facets within 10 %. No
collision is a correctness target, counted in ``--quick`` runs too (seed 0 of forest and
noroute in corridor mode, no tick-count figure). Writes ``outputs/bench/clutter.json``.

Usage (runs take long on a shared machine; it prints progress as it goes)::

    nice .venv/bin/python benchmarks/bench_clutter.py                     # 5 seeds
    nice .venv/bin/python benchmarks/bench_clutter.py --quick             # seconds
    nice .venv/bin/python benchmarks/bench_clutter.py --scenes forest window --modes corridor
    nice .venv/bin/python benchmarks/bench_clutter.py --out outputs/bench_clutter.png
    nice .venv/bin/python benchmarks/bench_clutter.py --compare HEAD~1   # S1/S2 only, both trees
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _report import Target, write_results
from bench_navigation import _format, parse_seeds
from git_tree import ROOT, exported_tree

from nerfreach.runs import run_navigation
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

SCENES = ("forest", "window", "slalom", "bugtrap", "maze", "clutter100", "clutter1000", "noroute")
MODES = ("facets", "guide", "corridor")
"""``guide`` is ``facets`` with ``mpc.global_guide``."""
NO_ROUTE_SCENES = ("noroute",)
QUICK_SCENES = ("forest", "noroute")
COUNTS = (10, 100, 1000)
TARGET_BUILD_S = {100: 0.3, 1000: 2.0}
TARGET_TICK_MS = {"median": 2.0, "p99": 10.0}


def scenario_for(name: str, mode: str, seed: int, count: int | None = None):
    """The packaged scene ``name`` in ``mode`` (and with ``count`` random cuboids)."""
    scenario = load_scenario(scenario_path(name), seed=seed)
    mpc = dataclasses.replace(
        scenario.mpc,
        mode="facets" if mode == "guide" else mode,
        global_guide=(mode == "guide"),
    )
    scenario = dataclasses.replace(scenario, mpc=mpc)
    if count is not None:
        random = dataclasses.replace(
            scenario.random_obstacles,
            count=int(count),
            max_tries=max(int(scenario.random_obstacles.max_tries), 20 * int(count)),
        )
        scenario = dataclasses.replace(scenario, random_obstacles=random)
    return scenario


def run_one(
    name: str,
    mode: str,
    seed: int,
    duration_s: float | None,
    count=None,
    cap_s: float | None = None,
    cap_from: int = 500,
) -> dict:
    """One run: its metrics (``metrics.json`` keys), the tick times and the build time.

    ``cap_s`` caps the run of the facets modes (plain and guided) in scenes with at least
    ``cap_from`` obstacles, whose ticks take a large part of a second each; the row says so.
    """
    resolved = resolve_scenario(scenario_for(name, mode, seed, count))
    capped = (
        cap_s is not None and mode in ("facets", "guide") and len(resolved.obstacles) >= cap_from
    )
    if capped:
        scene_duration = resolved.duration_s if duration_s is None else duration_s
        duration_s = min(float(scene_duration), float(cap_s))
    began = time.perf_counter()
    result = run_navigation(resolved, duration_s=duration_s)
    row = result.metrics.to_dict()
    row["run_wall_s"] = time.perf_counter() - began
    row["ticks_ms"] = np.asarray(result.solve_ms, dtype=float)
    row["obstacles"] = len(resolved.obstacles)
    row["mode_label"] = mode
    if mode == "corridor":
        row["build_s"] = (row["route_ms"] + row["corridor_ms"]) / 1000.0
    elif mode == "guide":
        row["build_s"] = row.get("guide_build_s")
    else:
        row["build_s"] = None
    row["hold_at_end"] = bool(row["final_speed_mps"] <= 0.05)
    row["capped_s"] = duration_s if capped else None
    return row


def succeeded(name: str, row: dict) -> bool:
    """Goal reached; in a scene without a route: no collision and at rest at the end."""
    if name in NO_ROUTE_SCENES:
        return row["collisions"] == 0 and row["hold_at_end"]
    return bool(row["goal_reached"])


def summarize(name: str, mode: str, rows: list[dict]) -> dict:
    """One table row: a scene and mode over its seeds."""
    ticks = np.concatenate([row["ticks_ms"] for row in rows]) if rows else np.zeros(0)
    goal_times = [row["time_to_goal_s"] for row in rows if row["time_to_goal_s"] is not None]
    builds = [row["build_s"] for row in rows if row["build_s"] is not None]
    return {
        "scene": name,
        "mode": mode,
        "runs": len(rows),
        "success": sum(succeeded(name, row) for row in rows),
        "collisions": sum(row["collisions"] for row in rows),
        "tick_median": float(np.median(ticks)) if ticks.size else None,
        "tick_p99": float(np.percentile(ticks, 99)) if ticks.size else None,
        "build_s": float(np.median(builds)) if builds else None,
        "build_max_s": float(np.max(builds)) if builds else None,
        "time_to_goal": float(np.mean(goal_times)) if goal_times else None,
        "fallbacks": sum(row["fallbacks"] for row in rows),
        "replans": sum(row.get("replans", 0) for row in rows),
        "statuses": sorted({str(row.get("route_status", "-")) for row in rows}),
        "obstacles": rows[0]["obstacles"] if rows else 0,
        "capped_s": max((row["capped_s"] or 0.0) for row in rows) if rows else 0.0,
    }


def print_table(summaries: list[dict]) -> None:
    header = (
        f"{'scene':<12} {'mode':<9} {'obst':>5} {'success':>8} {'coll':>4} {'tick_med':>8} "
        f"{'tick_p99':>8} {'build_s':>8} {'build_max':>9} {'t_goal_s':>8} {'fallbk':>6} "
        f"{'replan':>6}  route"
    )
    print("\n" + header)
    print("-" * len(header))
    for s in summaries:
        print(
            f"{s['scene']:<12} {s['mode']:<9} {s['obstacles']:>5} "
            f"{s['success']:>3}/{s['runs']:<4} {s['collisions']:>4} "
            f"{_format(s['tick_median']):>8} {_format(s['tick_p99']):>8} "
            f"{_format(s['build_s'], 3):>8} {_format(s['build_max_s'], 3):>9} "
            f"{_format(s['time_to_goal'], 1):>8} {s['fallbacks']:>6} {s['replans']:>6}  "
            f"{','.join(s['statuses'])}"
            + (f"  (runs capped at {s['capped_s']:g} s)" if s["capped_s"] else "")
        )


def check_targets(summaries: list[dict]) -> list[Target]:
    """The issue's targets of the scene table."""
    targets = []
    for s in summaries:
        if s["scene"] not in NO_ROUTE_SCENES and s["mode"] == "corridor":
            targets.append(Target(f"success {s['scene']} corridor", s["success"], "==", s["runs"]))
    collisions = sum(s["collisions"] for s in summaries)
    targets.append(Target("collisions, all runs", collisions, "==", 0, correctness=True))
    for s in summaries:
        if s["mode"] == "corridor" and s["scene"] in ("clutter100", "clutter1000"):
            target = TARGET_BUILD_S[100 if s["scene"] == "clutter100" else 1000]
            targets.append(
                Target(
                    f"route+corridor build {s['scene']} max", s["build_max_s"], "<=", target, "s"
                )
            )
        if s["mode"] == "corridor" and s["scene"] == "clutter1000":
            for key, target in TARGET_TICK_MS.items():
                value = s[f"tick_{key}"]
                targets.append(
                    Target(f"corridor tick {key} at 1000 obstacles", value, "<=", target, "ms")
                )
    return targets


def tick_against_count(
    seeds, duration_s: float, modes=("facets", "corridor"), facets_1000_s: float | None = None
) -> dict:
    """``{mode: {count: (median, p99)}}`` of the MPC tick over short runs."""
    results: dict[str, dict[int, tuple[float, float]]] = {}
    for mode in modes:
        results[mode] = {}
        for count in COUNTS:
            ticks = []
            for seed in seeds:
                row = run_one(
                    "clutter1000", mode, seed, duration_s, count=count, cap_s=facets_1000_s
                )
                ticks.append(row["ticks_ms"])
                print(
                    f"  ticks {mode} {count} obstacles seed {seed}: median "
                    f"{np.median(row['ticks_ms']):.2f} ms ({row['run_wall_s']:.1f} s)",
                    flush=True,
                )
            values = np.concatenate(ticks)
            results[mode][count] = (float(np.median(values)), float(np.percentile(values, 99)))
    return results


def draw_counts(path: Path, results: dict) -> Path:
    """bench_clutter.png: tick median and p99 against the obstacle count, per mode."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from nerfreach.io_utils import atomic_save

    figure = Figure(figsize=(6.0, 4.2))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    colors = {"facets": "#b5534f", "corridor": "#7b3fb5"}
    for mode, by_count in results.items():
        counts = sorted(by_count)
        medians = [by_count[c][0] for c in counts]
        p99 = [by_count[c][1] for c in counts]
        color = colors.get(mode, "0.3")
        axes.plot(counts, medians, "o-", color=color, label=f"{mode} median")
        axes.plot(counts, p99, "s--", color=color, alpha=0.7, label=f"{mode} p99")
    axes.axhline(100.0, color="0.5", linewidth=0.8, linestyle=":", label="control period")
    axes.set_xscale("log")
    axes.set_yscale("log")
    axes.set_xlabel("obstacles")
    axes.set_ylabel("MPC tick [ms]")
    axes.set_title(f"MPC tick against obstacle count (load {os.getloadavg()[0]:.1f})")
    axes.grid(True, which="both", linewidth=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_save(path, lambda temporary: figure.savefig(temporary, dpi=120))


def time_to_goal_comparison(seeds, duration_s: float | None) -> list[Target]:
    """S1 and S2: mean time to goal in corridor mode against facets mode."""
    targets = []
    for name in ("s1", "s2"):
        times = {}
        for mode in ("facets", "corridor"):
            rows = [run_one(name, mode, seed, duration_s) for seed in seeds]
            for row in rows:
                print(
                    f"  {name} {mode} seed {row['seed']}: goal {_format(row['goal_reached'])}, "
                    f"t {_format(row['time_to_goal_s'], 1)} s",
                    flush=True,
                )
            times[mode] = {row["seed"]: row["time_to_goal_s"] for row in rows}
        both = [
            seed
            for seed in seeds
            if times["facets"].get(seed) is not None and times["corridor"].get(seed) is not None
        ]
        label = f"{name} time to goal, corridor / facets"
        if not both:
            targets.append(Target(label, None, "<=", 1.10))
            continue
        facets = float(np.mean([times["facets"][seed] for seed in both]))
        corridor = float(np.mean([times["corridor"][seed] for seed in both]))
        print(f"  {name}: corridor {corridor:.2f} s, facets {facets:.2f} s (seeds {both})")
        targets.append(Target(label, corridor / facets, "<=", 1.10))
    return targets


def _goal_times_in(tree: Path, seeds) -> list[list]:
    """``[name, mode, seed, time_to_goal_s, fallbacks]`` of S1 and S2 in both modes, run in
    a fresh Python process whose ``nerfreach`` and ``bench_clutter`` are those of ``tree``
    (the working directory comes first on a ``-c`` process's path)."""
    code = (
        "import json, sys; sys.path.insert(0, 'benchmarks'); from bench_clutter import run_one; "
        "rows = [(n, m, s, run_one(n, m, s, None)) for n in ('s1', 's2') "
        f"for m in ('facets', 'corridor') for s in {list(seeds)!r}]; "
        "print(json.dumps([[n, m, s, r['time_to_goal_s'], r['fallbacks']] for n, m, s, r in rows]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"bench_clutter --compare: the runs in {tree} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare_goal_times(ref: str, seeds) -> None:
    """S1 and S2 time to goal, facets and corridor mode, for this tree and git commit ``ref``
    (exported with ``git archive`` into a temporary folder), each tree in its own process."""
    with exported_tree(ref) as (commit, work):
        print(f"S1/S2 time to goal, this tree vs {ref} ({commit}), seeds {list(seeds)}")
        print(f"load average before: {open('/proc/loadavg').read().strip()}", flush=True)
        trees = {"this tree": ROOT, f"{ref} ({commit})": work}
        results = {label: _goal_times_in(tree, seeds) for label, tree in trees.items()}
    print(
        f"\n{'tree':<22} {'scene':<5} {'facets_s':>8} {'corridor_s':>10} {'ratio':>6} "
        f"{'fb_f':>4} {'fb_c':>4}  per seed (corridor)"
    )
    for label, rows in results.items():
        for name in ("s1", "s2"):
            mine = [row for row in rows if row[0] == name]
            both = [
                seed
                for seed in seeds
                if all(r[3] is not None for r in mine if r[2] == seed) and mine
            ]
            mean = {
                mode: float(np.mean([r[3] for r in mine if r[1] == mode and r[2] in both]))
                if both
                else float("nan")
                for mode in ("facets", "corridor")
            }
            fallbacks = {mode: sum(r[4] for r in mine if r[1] == mode) for mode in mean}
            per_seed = ", ".join(_format(r[3], 1) for r in mine if r[1] == "corridor")
            print(
                f"{label:<22} {name:<5} {mean['facets']:>8.2f} {mean['corridor']:>10.2f} "
                f"{mean['corridor'] / mean['facets']:>6.3f} {fallbacks['facets']:>4} "
                f"{fallbacks['corridor']:>4}  {per_seed}"
            )
    print(f"load average after: {open('/proc/loadavg').read().strip()}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=parse_seeds, default=None, help="default 0-4")
    parser.add_argument(
        "--quick", action="store_true", help="seed 0 of forest and noroute, corridor mode"
    )
    parser.add_argument("--scenes", nargs="+", default=None, choices=SCENES)
    parser.add_argument("--modes", nargs="+", default=None, choices=MODES)
    parser.add_argument(
        "--duration", type=float, default=None, help="cap each run (s); default the scene's"
    )
    parser.add_argument("--count-duration", type=float, default=3.0, help="tick-count runs (s)")
    parser.add_argument(
        "--cap-1000",
        type=float,
        default=10.0,
        help="cap (s) of the facets and guide runs with >= 500 obstacles (their ticks are slow)",
    )
    parser.add_argument("--skip-counts", action="store_true", help="no tick-count figure")
    parser.add_argument("--skip-s1s2", action="store_true", help="no S1/S2 comparison")
    parser.add_argument(
        "--out", type=Path, default=Path("outputs/bench_clutter.png"), help="the figure"
    )
    parser.add_argument(
        "--compare",
        metavar="GIT_REF",
        default=None,
        help="only the S1/S2 time-to-goal comparison, for this tree and a git commit",
    )
    args = parser.parse_args(argv)
    seeds = args.seeds or ([0] if args.quick else list(range(5)))
    if args.compare:
        compare_goal_times(args.compare, seeds)
        return 0
    scenes = args.scenes or list(QUICK_SCENES if args.quick else SCENES)
    modes = args.modes or (["corridor"] if args.quick else list(MODES))
    skip_counts = args.skip_counts or args.quick
    duration = args.duration
    print(f"load average at start: {open('/proc/loadavg').read().strip()}", flush=True)

    summaries = []
    for name in scenes:
        for mode in modes:
            rows = []
            for seed in seeds:
                row = run_one(name, mode, seed, duration, cap_s=args.cap_1000)
                rows.append(row)
                print(
                    f"  {name} {mode} seed {seed}: goal {_format(row['goal_reached'])}, "
                    f"collisions {row['collisions']}, tick median "
                    f"{np.median(row['ticks_ms']) if row['ticks_ms'].size else float('nan'):.2f}"
                    f" ms, {row['run_wall_s']:.1f} s wall",
                    flush=True,
                )
            summaries.append(summarize(name, mode, rows))
    print_table(summaries)

    count_rows: dict = {}
    if not skip_counts:
        count_rows = tick_against_count(
            seeds[:2], args.count_duration, facets_1000_s=min(args.count_duration, args.cap_1000)
        )
        print("\ntick against obstacle count (median / p99 ms):")
        for mode, by_count in count_rows.items():
            cells = ", ".join(f"{c}: {m:.2f} / {p:.2f}" for c, (m, p) in sorted(by_count.items()))
            print(f"  {mode:<9} {cells}")
        print(f"figure: {draw_counts(args.out, count_rows)}")

    targets = check_targets(summaries)
    if not args.skip_s1s2:
        targets += time_to_goal_comparison(seeds, None)
    print(f"load average at end: {open('/proc/loadavg').read().strip()}")
    figures = {
        "scenes": summaries,
        "tick_against_count": {
            mode: {str(count): {"median_ms": m, "p99_ms": p} for count, (m, p) in rows.items()}
            for mode, rows in count_rows.items()
        },
    }
    return write_results("clutter", figures, targets, quick=args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
