"""Global guide benchmark: the MPC with and without ``mpc.global_guide`` (DESIGN §6).

For the wall scenario (a wall with a slot off to the side between start and goal: a local
minimum of the plain MPC's objective) and S1 over a few seeds, it simulates the whole diagram
twice, unguided and guided (Iris regions + GcsTrajectoryOptimization, the MPC tracking a
carrot on the path), and prints per run: goal reached, time to goal, the length of the
executed path, the independent check's collision count and minimum clearance, fallbacks,
and for the guided run the number of regions, the guide's path length and its build time.

Targets (correctness: counted in ``--quick`` runs too): the guided run gets through the wall
to the goal; no run collides. Writes ``outputs/bench/guide.json``.

Usage::

    .venv/bin/python benchmarks/bench_guide.py              # wall, S1 seeds 0-4
    .venv/bin/python benchmarks/bench_guide.py --s1-seeds 0-1
    .venv/bin/python benchmarks/bench_guide.py --quick      # the wall alone
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _report import Target, write_results
from bench_navigation import _format, parse_seeds

from nerfreach.runs import simulate
from nerfreach.scenarios import load_scenario, scenario_path


def executed_path_length(run_dir: Path) -> float:
    """Length of the executed trajectory (sum of the sampled steps), m."""
    data = np.genfromtxt(run_dir / "trajectory.csv", delimiter=",", names=True)
    positions = np.column_stack([data["px"], data["py"], data["pz"]])
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


def run_one(name: str, seed: int, guided: bool, work_dir: Path) -> dict:
    """Simulates one scenario, seed and mode; returns its metrics and the path length."""
    scenario = load_scenario(scenario_path(name), seed=seed)
    scenario = dataclasses.replace(
        scenario, mpc=dataclasses.replace(scenario.mpc, global_guide=guided)
    )
    run_dir = work_dir / f"{name}_{seed}_{'guided' if guided else 'plain'}"
    metrics = simulate(scenario, run_dir, seed=seed, figures=False).to_dict()
    metrics["path_length_m"] = executed_path_length(run_dir)
    return metrics


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--s1-seeds", type=parse_seeds, default=None, help="default 0-4")
    parser.add_argument("--quick", action="store_true", help="the wall alone, no S1 run")
    args = parser.parse_args(argv)
    s1_seeds = args.s1_seeds or ([] if args.quick else parse_seeds("0-4"))
    runs = [("wall", 0)] + [("s1", seed) for seed in s1_seeds]
    header = (
        f"{'scenario':<8} {'seed':>4} {'guide':<5} {'goal':<4} {'t_goal_s':>8} {'path_m':>7} "
        f"{'coll':>4} {'min_clr_m':>9} {'fallb':>5} {'regions':>7} {'guide_m':>7} "
        f"{'build_s':>7}"
    )
    print(header)
    print("-" * len(header))
    work_dir = Path(tempfile.mkdtemp(prefix="bench_guide_"))
    results = []
    try:
        for name, seed in runs:
            for guided in (False, True):
                m = run_one(name, seed, guided, work_dir)
                results.append((name, seed, guided, m))
                print(
                    f"{name:<8} {seed:>4} {_format(guided):<5} {_format(m['goal_reached']):<4} "
                    f"{_format(m['time_to_goal_s'], 1):>8} {_format(m['path_length_m']):>7} "
                    f"{m['collisions']:>4} {_format(m['min_clearance_m'], 3):>9} "
                    f"{m['fallbacks']:>5} {_format(m.get('guide_regions')):>7} "
                    f"{_format(m.get('guide_path_length_m')):>7} "
                    f"{_format(m.get('guide_build_s'), 3):>7}",
                    flush=True,
                )
    finally:
        shutil.rmtree(work_dir, ignore_errors=True)
    for guided in (False, True):
        chosen = [m for _, _, g, m in results if g == guided]
        reached = sum(m["goal_reached"] for m in chosen)
        collisions = sum(m["collisions"] for m in chosen)
        label = "guided" if guided else "plain"
        print(f"{label:<6}: goal reached {reached}/{len(chosen)}, collisions {collisions}")
    keys = ("goal_reached", "time_to_goal_s", "path_length_m", "collisions", "min_clearance_m")
    keys += ("fallbacks", "guide_regions", "guide_path_length_m", "guide_build_s")
    figures = {
        f"{name} seed {seed} {'guided' if guided else 'plain'}": {k: m.get(k) for k in keys}
        for name, seed, guided, m in results
    }
    wall_guided = next(m for name, _, guided, m in results if name == "wall" and guided)
    targets = [
        Target(
            "wall, guided: goal reached", bool(wall_guided["goal_reached"]), "==", True, "", True
        ),
        Target(
            "collisions, all runs", sum(m["collisions"] for *_, m in results), "==", 0, "", True
        ),
    ]
    return write_results("guide", figures, targets, quick=args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
