"""The ``nerfreach arm`` subcommand: its help, bad input, and one run end to end (slow)."""

from __future__ import annotations

import json

import pytest

from nerfreach.cli import main


def test_arm_help_lists_the_packaged_scenes(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["arm", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "--out" in text and "shelf" in text and "pick_place" in text


def test_missing_scene_file_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["arm", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_shelf_run_reaches_the_goal_certified_and_writes_its_files(tmp_path):
    out = tmp_path / "run"
    assert main(["arm", "shelf", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["goals_reached"] == metrics["goals"] == 1
    assert metrics["collision_free"] and metrics["min_certified_clearance_m"] > 0.0
    assert metrics["regions"] >= 2 and metrics["raw_regions_colliding"] >= 0
    html = (out / "recording.html").read_text()
    assert "<html" in html.lower() and len(html) > 10_000
    assert (out / "trajectory.csv").read_text().startswith("t,q1,")
