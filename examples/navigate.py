"""Navigate a scene built in code: a pillar row between start and goal, through the diagram.

Builds a scenario from the typed dataclasses of ``nerfreach.scenarios`` (no YAML file),
resolves it to polytopes, simulates the navigation diagram (reachable-set MPC, double
integrator with actuation and measurement error, Meshcat) and prints the run's metrics. With
``--meshcat`` a live viewer is served on loopback and the run plays in real time; the
recording is saved as a self-contained HTML page either way.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from nerfreach.diagrams.navigation import make_meshcat
from nerfreach.io_utils import atomic_write_text
from nerfreach.runs import run_navigation
from nerfreach.scenarios import resolve_scenario
from nerfreach.scenarios.schema import (
    ArenaSpec,
    MpcSpec,
    ObjectSpec,
    Scenario,
    StartSpec,
)


def pillar_row_scenario(mode: str, pillars: int = 5, duration_s: float = 20.0) -> Scenario:
    """A 6 m × 4 m × 2 m room with a row of full-height pillars across the straight line."""
    obstacles = [
        ObjectSpec(kind="box", size=[0.3, 0.3, 2.0], position=[3.0, 0.4 + 0.8 * i, 1.0])
        for i in range(pillars)
    ]
    return Scenario(
        name="pillar_row",
        seed=0,
        arena=ArenaSpec(lower=[0.0, 0.0, 0.0], upper=[6.0, 4.0, 2.0]),
        start=StartSpec(position=[0.5, 2.0, 1.0]),
        goal=ObjectSpec(kind="point", position=[5.5, 2.0, 1.0], tolerance=0.2),
        body=ObjectSpec(kind="box", size=[0.2, 0.2, 0.2]),
        obstacles=obstacles,
        mpc=MpcSpec(mode=mode),
        duration_s=duration_s,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("outputs/navigate"), help="folder")
    parser.add_argument(
        "--mode", choices=("facets", "corridor"), default="corridor", help="MPC mode"
    )
    parser.add_argument("--meshcat", action="store_true", help="serve a live Meshcat viewer")
    parser.add_argument("--quick", action="store_true", help="simulate 1 s only (tests)")
    args = parser.parse_args(argv)

    scenario = pillar_row_scenario(args.mode, duration_s=1.0 if args.quick else 20.0)
    resolved = resolve_scenario(scenario)
    meshcat = make_meshcat(live=args.meshcat)
    if args.meshcat:
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    result = run_navigation(resolved, meshcat=meshcat, record=True, realtime=args.meshcat)
    args.out.mkdir(parents=True, exist_ok=True)
    recording = atomic_write_text(args.out / "recording.html", meshcat.StaticHtml())
    metrics = result.metrics.to_dict()
    print(json.dumps({key: metrics[key] for key in ("goal_reached", "collisions")}))
    print(f"wrote {recording}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
