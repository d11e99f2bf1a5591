"""The subcommands that navigate: simulate, evaluate and demo.

Each ``add_<command>`` declares the subcommand's options on ``subcommands`` (the parent
parser's subparsers) and binds its ``_run_<command>``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nerfreach.cli.arguments import default_of, positive_int, print_summary
from nerfreach.package_data import packaged_names

__all__ = ["add_demo", "add_evaluate", "add_simulate"]


def add_simulate(subcommands) -> None:
    """``simulate SCENARIO --out DIR``: one run of the MPC in the Drake diagram."""
    simulate = subcommands.add_parser(
        "simulate",
        help="simulate a navigation scenario in the Drake diagram",
        description="Run the reachable-set MPC on SCENARIO.yaml and write the recording, "
        "trajectory, scene, metrics, figures and diagram into RUN.",
    )
    simulate.add_argument(
        "scenario",
        type=Path,
        help="scenario YAML file, or a packaged scenario's name: "
        + ", ".join(packaged_names("scenarios")),
    )
    simulate.add_argument("--out", type=Path, required=True, help="run folder to write")
    simulate.add_argument("--meshcat", action="store_true", help="serve a live Meshcat viewer")
    simulate.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    simulate.set_defaults(run=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    from nerfreach.runs import simulate
    from nerfreach.scenarios import PACKAGED_SCENARIOS, scenario_path

    scenario = args.scenario
    if not scenario.exists() and str(scenario) in PACKAGED_SCENARIOS:
        scenario = scenario_path(str(scenario))
    metrics = simulate(scenario, args.out, meshcat=args.meshcat, seed=args.seed)
    print_summary(metrics.to_dict())
    return 0


def add_evaluate(subcommands) -> None:
    """``evaluate CAMPAIGN --out DIR``: every run of a campaign, on Ray."""
    evaluate = subcommands.add_parser(
        "evaluate",
        help="run an evaluation campaign (scenes x seeds x modes x scales x variants) on Ray",
        description="Run every run of CAMPAIGN.yaml on Ray (embedded here by default, or on "
        "a cluster with --address) and write DIR/runs/*.json (one row per run; a rerun "
        "skips the done rows), results.csv, summary.md and figures.",
    )
    evaluate.add_argument(
        "campaign",
        type=Path,
        help="campaign YAML file, or a packaged campaign's name: "
        + ", ".join(packaged_names("campaigns")),
    )
    evaluate.add_argument("--out", type=Path, required=True, help="results folder to write")
    evaluate.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="Ray workers (default: this machine's CPUs, or the cluster's)",
    )
    evaluate.add_argument(
        "--address",
        default=None,
        help="join a running Ray cluster: auto, HOST:PORT or ray://HOST:PORT "
        "(default: start Ray here)",
    )
    evaluate.add_argument(
        "--record", action="store_true", help="also write each run's recording and trajectory"
    )
    evaluate.set_defaults(run=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from nerfreach.campaigns import evaluate

    report = evaluate(
        args.campaign,
        args.out,
        workers=args.workers,
        address=args.address,
        record=args.record,
    )
    print(
        f"{report.total} runs: {report.ran} run now, {report.skipped} already done, "
        f"{report.errors} errors, {report.crashed} crashed ({report.workers} workers, "
        f"{report.wall_s:.1f} s)"
    )
    for name in ("results.csv", "summary.md", "figures"):
        print(f"wrote {report.out_dir / name}")
    return 0


def add_demo(subcommands) -> None:
    """``demo``: the whole mission on the embedded default objects."""
    from nerfreach.demo import run_demo

    demo = subcommands.add_parser(
        "demo",
        help="the whole mission on the embedded default objects",
        description="Capture the procedural quadrotor, train, extract its hull, then simulate "
        "scenario S1 (it as the robot body) and S2 (it as the goal set). Cached steps are "
        "reused when their inputs did not change.",
    )
    demo.add_argument(
        "--out",
        type=Path,
        default=Path(default_of(run_demo, "out")),
        help="output folder (default %(default)s)",
    )
    demo.add_argument("--force", action="store_true", help="recompute every step")
    demo.set_defaults(run=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from nerfreach.demo import run_demo

    run_demo(args.out, force=args.force)
    return 0
