"""The ``arm`` subcommand: one certified run of a 7-DOF arm scene (DESIGN §6d)."""

from __future__ import annotations

import argparse
from pathlib import Path

from nerfreach.cli.arguments import print_summary
from nerfreach.package_data import packaged_names

__all__ = ["add_arm"]

_MODES = ("certified", "uncertified", "gcs")  # nerfreach.arm.run.ARM_MODES, without the import


def add_arm(subcommands) -> None:
    """``arm SCENE --out DIR``: certified regions, joint-space MPC, certified check."""
    arm = subcommands.add_parser(
        "arm",
        help="run the 7-DOF arm in an arm scene (certified joint-space regions and MPC)",
        description="Grow and certify joint-space regions along the scene's route, drive the "
        "arm with the joint-space corridor MPC, check the executed trajectory with certified "
        "clearance bounds, and write metrics.json, trajectory.csv and recording.html into DIR.",
    )
    arm.add_argument(
        "scene",
        help="arm scene YAML file, or a packaged scene's name: "
        + ", ".join(packaged_names("arm/scenes")),
    )
    arm.add_argument("--out", type=Path, required=True, help="run folder to write")
    arm.add_argument("--seed", type=int, default=None, help="override the scene's seed")
    arm.add_argument("--mode", choices=_MODES, default="certified", help="planner (baselines)")
    arm.add_argument("--no-recording", action="store_true", help="skip the Meshcat recording")
    arm.set_defaults(run=_run_arm)


def _run_arm(args: argparse.Namespace) -> int:
    from nerfreach.arm.kinematics import panda
    from nerfreach.arm.outputs import write_arm_run
    from nerfreach.arm.run import run_arm_scene
    from nerfreach.arm.scene import load_arm_scene, scene_obstacles

    scene = load_arm_scene(args.scene, seed=args.seed)
    run = run_arm_scene(scene, mode=args.mode)
    recording = None
    if not args.no_recording:
        from nerfreach.diagrams.arm import record_arm_run

        recording = record_arm_run(panda(), scene_obstacles(scene), run.times, run.positions)
    write_arm_run(run, args.out, recording)
    metrics = run.metrics()
    print_summary({k: v for k, v in metrics.items() if k != "legs"})
    return 0
