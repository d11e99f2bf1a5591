"""Campaign rows on disk, results.csv and the summary's figures, on hand-made rows."""

import csv

import numpy as np
import pytest

from nerfreach.campaigns.figures import FIGURE_FILES, write_figures
from nerfreach.campaigns.results import (
    flatten_row,
    interrupted_runs,
    mark_started,
    read_rows,
    write_results_csv,
    write_row,
)
from nerfreach.campaigns.schema import Campaign, RunSpec
from nerfreach.campaigns.summary import group_stats, write_summary


def _row(seed, variant, reached=True, collisions=0, clearance=0.2, ticks=(1.0, 2.0), ttg=5.0):
    run = RunSpec("s9", "/x/s9.yaml", seed, "facets", 1.0, 1.0, variant)
    metrics = {
        "scenario": "s9",
        "seed": seed,
        "goal_reached": reached,
        "time_to_goal_s": ttg if reached else None,
        "min_clearance_m": clearance,
        "collisions": collisions,
        "mpc_solve_ms": {"median": float(np.median(ticks)), "p95": 0.0, "max": max(ticks)},
        "fallbacks": 1,
    }
    return {
        **run.keys(),
        "status": "ok",
        "error": "",
        "metrics": metrics,
        "tick_ms": list(ticks),
        "run_wall_s": 1.0,
        "worker": "h:1",
    }


def test_rows_round_trip_and_in_flight_markers(tmp_path):
    run = RunSpec("s9", "/x/s9.yaml", 3, "facets", 1.0, 1.0, "default")
    mark_started(tmp_path, run)
    assert interrupted_runs(tmp_path) == [run.run_id]
    row = _row(3, "default")
    row["files"] = {"trajectory.csv": "t\n0\n"}
    write_row(tmp_path, row)
    assert interrupted_runs(tmp_path) == []
    assert (tmp_path / "recordings" / run.run_id / "trajectory.csv").read_text() == "t\n0\n"
    (tmp_path / "runs" / "broken.json").write_text("{not json")
    rows = read_rows(tmp_path)
    assert list(rows) == [run.run_id] and "files" not in rows[run.run_id]
    flat = flatten_row(rows[run.run_id])
    assert flat["mpc_solve_ms_median"] == 1.5 and flat["collisions"] == 0
    assert flat["tick_ms_p50"] == pytest.approx(1.5) and flat["seed"] == 3


def test_results_csv_has_every_metric_and_keeps_the_order(tmp_path):
    rows = [_row(1, "default"), _row(0, "no_tube")]
    rows[1]["metrics"]["guide_status"] = "x"  # a key only some rows have
    write_results_csv(tmp_path, rows)
    with open(tmp_path / "results.csv", newline="") as stream:
        table = list(csv.DictReader(stream))
    assert [row["run_id"] for row in table] == [rows[0]["run_id"], rows[1]["run_id"]]
    assert table[0]["guide_status"] == "" and table[1]["guide_status"] == "x"
    assert table[0]["goal_reached"] == "true" and table[0]["time_to_goal_s"] == "5.0"


def test_summary_figures_match_a_hand_count(tmp_path):
    rows = [
        _row(0, "default", ticks=(1.0, 3.0)),
        _row(1, "default", reached=False, clearance=0.5, ticks=(2.0,)),
        _row(0, "no_tube", collisions=2, clearance=-0.01, ticks=(1.0,)),
        _row(1, "no_tube", ttg=7.0, ticks=(1.0,)),
        _row(0, "cvxpy", ticks=(10.0, 30.0)),
        _row(1, "cvxpy", ticks=(20.0,)),
    ]
    rows.append({**_row(2, "no_tube"), "status": "crashed", "error": "RayActorError: died"})
    stats = group_stats(rows)
    default = stats[("s9", "facets", 1.0, 1.0, "random", 1.0, "default")]
    assert (default.runs, default.successes, default.collided_runs) == (2, 1, 0)
    assert default.tick_quantile(0.5) == 2.0  # ticks 1, 2, 3
    no_tube = stats[("s9", "facets", 1.0, 1.0, "random", 1.0, "no_tube")]
    # 3 runs (one crashed: a failure), one collided (reached but not a success).
    assert (no_tube.runs, no_tube.failed, no_tube.successes) == (3, 1, 1)
    assert (no_tube.collided_runs, no_tube.collisions) == (1, 2)
    assert no_tube.clearance_quantile(0.0) == -0.01
    summary = write_summary(tmp_path, Campaign(name="hand"), rows).read_text()
    assert "| s9 | facets | default | 2 | 50 % | 0 | 0 |" in summary
    assert "| s9 | facets | no_tube | 3 (1 failed) | 33 % | 1 | 2 |" in summary
    # cvxpy over default ticks: medians 20 / 2.
    assert "| s9 | facets | 2 | 20 | 10× |" in summary
    assert "RayActorError: died" in summary
    for path in write_figures(tmp_path, rows):
        assert path.name in FIGURE_FILES and path.stat().st_size > 1000


def test_dispatch_prefers_a_scene_the_worker_has_resolved():
    from collections import deque

    from nerfreach.campaigns.engine import _next_run, _scene

    runs = [
        RunSpec("a", "/a.yaml", seed, "facets", 1.0, 1.0, variant)
        for seed in (0, 1)
        for variant in ("default", "no_tube")
    ]
    todo = deque(runs)
    first, second = set(), set()
    taken = _next_run(todo, first, [first, second])
    first.add(_scene(taken))
    assert taken == runs[0]
    taken = _next_run(todo, second, [first, second])  # seed 0 is held: take seed 1
    second.add(_scene(taken))
    assert taken == runs[2]
    assert _next_run(todo, first, [first, second]) == runs[1]
    assert _next_run(todo, second, [first, second]) == runs[3]
    assert not todo


def _error_row(seed, variant, errors, scale, collisions=0, penetration=0.0):
    run = RunSpec(
        "s9", "/x/s9.yaml", seed, "facets", 1.0, 1.0, variant, errors=errors, error_scale=scale
    )
    row = _row(seed, variant, collisions=collisions)
    row.update(run.keys())
    row["metrics"]["max_penetration_m"] = penetration
    return row


def test_ablation_table_counts_collisions_per_variant_and_marks_the_design_bounds(tmp_path):
    rows = [
        _error_row(0, "default", "random", 1.0),
        _error_row(1, "default", "random", 1.0),
        _error_row(0, "no_tube", "random", 1.0),
        _error_row(1, "no_tube", "random", 1.0, collisions=3, penetration=0.004),
        _error_row(0, "default", "adversarial", 4.0),
        _error_row(1, "default", "adversarial", 4.0, collisions=1, penetration=0.0012),
        _error_row(0, "no_tube", "adversarial", 4.0, collisions=5, penetration=0.031),
        _error_row(1, "no_tube", "adversarial", 4.0, collisions=2, penetration=0.02),
    ]
    summary = write_summary(tmp_path, Campaign(name="hand"), rows).read_text()
    assert "## Ablation: collisions per variant under random and adversarial errors" in summary
    # Totals over the scenes, then per scene; 1x is within the design bounds.
    assert "| random | 1 | design (guarantee) | 0 / 2 | 1 / 2 (4.0 mm) |" in summary
    assert "| adversarial | 4 | stress test | 1 / 2 (1.2 mm) | 2 / 2 (31.0 mm) |" in summary
    assert (
        "| s9 | facets | adversarial | 4 | stress test | 1 / 2 (1.2 mm) | 2 / 2 (31.0 mm) |"
        in summary
    )
    # The main table tells the error models apart.
    assert "| s9 | facets | adversarial | 4 | no_tube | 2 | 0 % | 2 | 7 |" in summary


def test_agent_collisions_count_as_collisions_and_have_their_own_section(tmp_path):
    rows = []
    for variant, hits in (("default", 0), ("constant_velocity", 3)):
        for controller in ("random", "adversarial"):
            row = _row(0, variant)
            row["agent_controller"] = controller
            row["metrics"].update({"agent_count": 1, "agent_collisions": hits})
            rows.append(row)
    stats = group_stats(rows)
    baseline = stats[
        ("s9", "facets", 1.0, 1.0, "random", 1.0, "constant_velocity, adversarial agents")
    ]
    assert (baseline.collisions, baseline.successes, baseline.agent_collided_runs) == (3, 0, 1)
    summary = write_summary(tmp_path, Campaign(name="hand"), rows).read_text()
    assert "## Agents" in summary
    assert "| s9 | facets | default, random agents | 1 | 0 | 0 | 100 % |" in summary
    assert "| s9 | facets | constant_velocity, adversarial agents | 1 | 3 | 1 | 100 % |" in summary
