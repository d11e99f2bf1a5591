"""The demo end to end on tiny settings: every output is written, and a rerun is cached."""

import json

import pytest

from nerfreach.demo import DemoSettings, run_demo
from nerfreach.runs import RUN_FILES

TINY = DemoSettings(views=12, image_size=48, train_iterations=40)
"""Every stage on tiny inputs (40 training steps: the hull still covers the object, IoU ~0.7;
this test checks the outputs and the cache, not the reconstruction)."""


@pytest.mark.slow
def test_demo_writes_every_output_and_reuses_the_cache(tmp_path, capsys):
    out = tmp_path / "outputs"
    summary = run_demo(out, settings=TINY)
    for name in ("s1", "s2"):
        run = out / "runs" / name
        for file in RUN_FILES:
            assert (run / file).is_file(), (name, file)
        metrics = summary["runs"][name]
        assert metrics["collisions"] == 0
    for file in ("point_cloud.ply", "hull.obj", "hull.json", "metrics.json"):
        assert (out / "object" / file).is_file()
    assert (out / "figures" / "reachable_sets.png").is_file()
    hull = json.loads((out / "object" / "hull.json").read_text())
    assert {"A", "b", "vertices", "margin"} <= set(hull)
    assert json.loads((out / "summary.json").read_text())["runs"].keys() == {"s1", "s2"}

    capsys.readouterr()
    run_demo(out, settings=TINY)
    second = capsys.readouterr().out
    assert second.count("up to date") == 7, second
    assert "running" not in second
