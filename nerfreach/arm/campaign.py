"""Arm campaign: every packaged arm scene × seeds × planners, one JSON row per run.

``python -m nerfreach.arm.campaign --out DIR [--seeds 10] [--modes certified uncertified gcs]``
writes ``DIR/runs/<scene>_<mode>_<seed>.json`` (the run's metrics; a rerun skips the rows
already written; the corridors of a scene and mode are grown once, with IrisZo's seed 0, and
the seeds vary the actuation and estimation noise) and ``DIR/summary.md``: per scene and
mode, the runs, the goals reached, the runs certified collision-free, the smallest certified
clearance, the regions, the IrisZo regions that held a collision, and the medians of the
planning times.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nerfreach.arm.run import ARM_MODES, grow_scene_corridors, run_arm_scene
from nerfreach.arm.scene import PACKAGED_ARM_SCENES, load_arm_scene
from nerfreach.io_utils import atomic_write_json, atomic_write_text

__all__ = ["run_arm_campaign", "summary_table"]


def run_arm_campaign(out: Path, scenes, seeds, modes) -> list[dict]:
    """Runs (or reads back) every row and writes the summary; returns the rows."""
    rows = []
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for scene_name in scenes:
        scene = load_arm_scene(scene_name)
        for mode in modes:
            corridors = None  # grown once per scene and mode (IrisZo seed 0), shared by seeds
            for seed in seeds:
                path = out / "runs" / f"{scene_name}_{mode}_{seed}.json"
                if path.is_file():
                    rows.append(json.loads(path.read_text()))
                    continue
                if corridors is None:
                    corridors = grow_scene_corridors(scene, mode, 0)
                metrics = run_arm_scene(scene, mode, seed, corridors).metrics()
                atomic_write_json(path, metrics)
                rows.append(metrics)
    atomic_write_text(out / "summary.md", summary_table(rows))
    return rows


def summary_table(rows: list[dict]) -> str:
    """A markdown table of the rows, one line per (scene, mode)."""
    lines = [
        "| scene | mode | runs | goals reached | collision-free (certified) | min clearance (m) "
        "| regions | IrisZo regions with a collision | grow + certify (s) | MPC tick median (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["scene"], r["mode"]) for r in rows})
    for scene, mode in keys:
        group = [r for r in rows if r["scene"] == scene and r["mode"] == mode]
        reached = sum(r["goals_reached"] for r in group)
        goals = sum(r["goals"] for r in group)
        free = sum(r["collision_free"] for r in group)
        ticks = [r["solve_ms_median"] for r in group if r["solve_ms_median"] is not None]
        tick = f"{np.median(ticks):.0f}" if ticks else "-"
        lines.append(
            f"| {scene} | {mode} | {len(group)} | {reached}/{goals} | {free}/{len(group)} | "
            f"{min(r['min_certified_clearance_m'] for r in group):.3f} | "
            f"{np.median([r['regions'] for r in group]):.0f} | "
            f"{sum(r['raw_regions_colliding'] for r in group)} | "
            f"{np.median([r['grow_s'] + r['certify_s'] for r in group]):.1f} | {tick} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """Command-line entry of the campaign."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--scenes", nargs="+", default=list(PACKAGED_ARM_SCENES))
    parser.add_argument("--modes", nargs="+", choices=ARM_MODES, default=list(ARM_MODES))
    args = parser.parse_args(argv)
    run_arm_campaign(args.out, args.scenes, range(args.seeds), args.modes)
    print((args.out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
