"""A 4-run campaign on a local Ray: rows, results.csv, summary, figures, resuming, --record."""

import csv
import json

import pytest

from nerfreach.campaigns import evaluate
from nerfreach.campaigns.figures import FIGURE_FILES
from nerfreach.campaigns.results import is_timing_column
from nerfreach.runs import RunMetrics

CAMPAIGN = """
name: tiny
scenarios: [s2]
seeds: [0, 1]
variants: [default, no_tube]
duration_s: 1.5
"""


def _table(path):
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    return [{k: v for k, v in row.items() if not is_timing_column(k)} for row in rows]


@pytest.mark.slow
def test_local_ray_campaign_writes_rows_and_resumes(tmp_path, capsys):
    campaign = tmp_path / "tiny.yaml"
    campaign.write_text(CAMPAIGN)
    out = tmp_path / "out"
    report = evaluate(campaign, out, workers=2, progress=False)
    assert (report.total, report.ran, report.skipped, report.errors) == (4, 4, 0, 0)

    rows = [json.loads(path.read_text()) for path in sorted((out / "runs").glob("*.json"))]
    assert len(rows) == 4 and all(row["status"] == "ok" for row in rows)
    for row in rows:
        metrics = RunMetrics.from_dict(row["metrics"])  # every metrics.json field is there
        assert metrics.seed == row["seed"] and metrics.mpc_ticks == len(row["tick_ms"]) == 15
    with open(out / "results.csv", newline="") as stream:
        columns = next(csv.reader(stream))
    assert {"collisions", "min_clearance_m", "mpc_solve_ms_median", "tick_ms_p99"} <= set(columns)
    table = _table(out / "results.csv")
    assert [(r["seed"], r["variant"]) for r in table] == [
        ("0", "default"),
        ("0", "no_tube"),
        ("1", "default"),
        ("1", "no_tube"),
    ]
    summary = (out / "summary.md").read_text()
    assert "| s2 | facets | default | 2 |" in summary and "no_tube" in summary
    for name in FIGURE_FILES:
        assert (out / "figures" / name).stat().st_size > 1000

    # A rerun skips every done row and rewrites the same table.
    again = evaluate(campaign, out, workers=2, progress=False)
    assert (again.ran, again.skipped) == (0, 4)
    assert _table(out / "results.csv") == table

    # A run in flight when a campaign was killed: reported, run again, same row.
    victim = rows[1]["run_id"]
    (out / "runs" / f"{victim}.json").unlink()
    (out / "runs" / f"{victim}.started").write_text("")
    # An errored row is run again too.
    failed = dict(rows[2], status="error", error="RuntimeError: flaky", metrics={})
    (out / "runs" / f"{failed['run_id']}.json").write_text(json.dumps(failed))
    capsys.readouterr()
    resumed = evaluate(campaign, out, workers=1, progress=True, record=True)
    assert resumed.interrupted == (victim,) and resumed.ran == 2 and resumed.errors == 0
    assert "in flight" in capsys.readouterr().out
    assert not (out / "runs" / f"{victim}.started").exists()
    recording = out / "recordings" / victim
    assert (recording / "recording.html").stat().st_size > 1000
    assert (recording / "trajectory.csv").read_text().startswith("t,px,")
    assert _table(out / "results.csv") == table
