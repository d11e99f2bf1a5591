"""Runs of the navigation diagram: typed metrics, a run without files, the run folder."""

import json
import os

import numpy as np
import pytest

from nerfreach.diagrams.navigation import TRAJECTORY_COLUMNS
from nerfreach.errors import NerfreachError
from nerfreach.runs import RUN_FILES, RunMetrics, run_navigation, simulate
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

METRICS_JSON_KEYS = [
    "scenario",
    "seed",
    "goal_reached",
    "time_to_goal_s",
    "min_clearance_m",
    "collisions",
    "mpc_solve_ms",
    "fallbacks",
    "mpc_ticks",
    "sim_time_s",
    "sim_wall_s",
    "realtime_factor",
    "final_goal_distance_m",
    "final_speed_mps",
    "arena_violations",
    "max_integration_gap_m",
    "mode",
    "guarantee_from_tick",
    "safe_fallback_ticks",
    "max_penetration_m",
]
WALL_CLOCK_KEYS = ("sim_wall_s", "realtime_factor", "mpc_solve_ms")


def _without_wall_clock(metrics: dict) -> dict:
    return {key: value for key, value in metrics.items() if key not in WALL_CLOCK_KEYS}


def test_run_navigation_writes_nothing_and_simulate_writes_the_same_run(tmp_path, monkeypatch):
    resolved = resolve_scenario(load_scenario(scenario_path("s2"), seed=3))
    monkeypatch.chdir(tmp_path)
    result = run_navigation(resolved, duration_s=1.5)
    assert os.listdir(tmp_path) == []
    metrics = result.metrics
    assert isinstance(metrics, RunMetrics)
    assert list(metrics.to_dict()) == METRICS_JSON_KEYS
    assert metrics.scenario == "s2" and metrics.seed == 3
    assert metrics.mpc_ticks == len(result.solve_ms) == 15
    assert metrics.sim_time_s == pytest.approx(1.5)
    # The metrics describe the returned trajectory (independent recomputation).
    positions = result.trajectory.positions
    assert metrics.final_goal_distance_m == pytest.approx(resolved.goal_distance(positions[-1]))
    assert metrics.final_speed_mps == pytest.approx(
        np.linalg.norm(result.trajectory.velocities[-1])
    )
    assert metrics.mpc_solve_ms.max == pytest.approx(result.solve_ms.max())

    run = tmp_path / "run"
    stored = simulate(resolved, run, duration_s=1.5)
    for name in RUN_FILES:
        assert (run / name).is_file(), name
    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk == stored.to_dict()
    # The same seeds give the same run, with or without the recording.
    assert _without_wall_clock(on_disk) == _without_wall_clock(metrics.to_dict())
    header = (run / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == TRAJECTORY_COLUMNS
    assert RunMetrics.from_dict(on_disk) == stored


def test_guide_metrics_round_trip_through_metrics_json():
    data = {
        **{key: 0 for key in METRICS_JSON_KEYS},
        "scenario": "wall",
        "time_to_goal_s": None,
        "mpc_solve_ms": {"median": 1.0, "p95": 2.0, "max": 3.0},
        "guide_status": "no path",
        "guide_regions": 4,
        "guide_path_length_m": None,
        "guide_build_s": 0.5,
    }
    metrics = RunMetrics.from_dict(data)
    assert metrics.guide is not None and metrics.guide.regions == 4
    assert metrics.to_dict() == data


def test_bad_duration_is_a_one_line_error():
    resolved = resolve_scenario(load_scenario(scenario_path("s2"), seed=0))
    with pytest.raises(NerfreachError, match="duration_s"):
        run_navigation(resolved, duration_s=-1.0)
