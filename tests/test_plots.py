"""Navigation figures: files are written, are not blank, and bad paths are reported."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.plots import plot_timeseries, plot_trajectory_3d


def scene():
    arena = Polytope.box([0, 0, 0], [8, 8, 8])
    obstacles = [Polytope.box([2, 2, 0], [3, 5, 4]), Polytope.box([5, 1, 3], [6, 3, 6])]
    goal = Polytope.box([7.2, 7.2, 7.2], [7.8, 7.8, 7.8])
    body = Polytope.from_points(np.random.default_rng(0).normal(scale=0.2, size=(20, 3)))
    times = np.linspace(0.0, 10.0, 101)
    positions = np.column_stack([0.75 * times, 0.75 * times, 0.75 * times])
    reach = [(t, Polytope.box([0.75 * t - 0.3] * 3, [0.75 * t + 0.3] * 3)) for t in (2.0, 5.0)]
    return arena, obstacles, goal, body, times, positions, reach


def assert_not_blank(path):
    image = imread(path)[..., :3]
    assert image.shape[0] > 200 and image.shape[1] > 200
    assert image.std() > 0.05
    non_white = np.mean(image.min(axis=-1) < 0.9)
    assert non_white > 0.02
    colours = np.unique((image * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 20


def test_trajectory_figure_is_written_and_not_blank(tmp_path):
    arena, obstacles, goal, body, _, positions, reach = scene()
    path = plot_trajectory_3d(
        tmp_path / "out" / "trajectory.png",
        arena,
        obstacles,
        goal,
        body,
        positions,
        reachable_sets=reach,
        title="test",
        planned_positions=positions[:20] + 0.1,
        dpi=80,
    )
    assert path.is_file()
    assert_not_blank(path)
    assert not list((tmp_path / "out").glob(".*"))  # no temporary left behind


def test_timeseries_figure_is_written_and_not_blank(tmp_path):
    _, _, _, _, times, positions, _ = scene()
    speeds = np.full(len(times), 1.3)
    inputs = np.column_stack([np.sin(times), np.cos(times), 0 * times])[:-1]
    dense_times = np.linspace(0, 10, 1001)
    clearances = 1.0 + np.sin(dense_times)
    path = plot_timeseries(
        tmp_path / "timeseries.png",
        times,
        speeds,
        inputs,
        clearances,
        clearance_times=dense_times,
        speed_limit=1.5,
        input_limit=2.0,
        title="t",
        dpi=80,
    )
    assert_not_blank(path)
    # Velocities instead of speeds, inputs with K rows, no obstacles (inf clearance), SVG.
    svg = plot_timeseries(
        tmp_path / "timeseries.svg",
        times,
        np.ones((len(times), 3)),
        np.zeros((len(times), 3)),
        np.full(len(times), np.inf),
    )
    assert svg.read_text().lstrip().startswith("<?xml")


def test_bad_paths_and_arrays(tmp_path):
    arena, obstacles, goal, body, times, positions, _ = scene()
    with pytest.raises(NerfreachError, match="suffix"):
        plot_trajectory_3d(tmp_path / "x.xyz", arena, obstacles, goal, body, positions)
    with pytest.raises(NerfreachError, match="directory"):
        plot_trajectory_3d(tmp_path, arena, obstacles, goal, body, positions)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(NerfreachError, match="cannot write"):
        plot_trajectory_3d(blocker / "t.png", arena, obstacles, goal, body, positions)
    with pytest.raises(NerfreachError, match="positions"):
        plot_trajectory_3d(tmp_path / "t.png", arena, obstacles, goal, body, positions[:, :2])
    with pytest.raises(NerfreachError, match="speeds"):
        plot_timeseries(tmp_path / "s.png", times, times[:-1], np.zeros((100, 3)), times)
    with pytest.raises(NerfreachError, match="inputs"):
        plot_timeseries(tmp_path / "s.png", times, times, np.zeros((5, 3)), times)
    with pytest.raises(NerfreachError, match="clearances"):
        plot_timeseries(tmp_path / "s.png", times, times, np.zeros((100, 3)), times[:5])


def _purple_pixels(path) -> int:
    """Pixels near the route's colour #7b3fb5 (123, 63, 181)."""
    image = imread(path)[..., :3] * 255.0
    return int(np.sum(np.linalg.norm(image - np.array([123.0, 63.0, 181.0]), axis=-1) < 40.0))


def test_route_and_corridor_are_drawn(tmp_path):
    arena, obstacles, goal, body, _, positions, _ = scene()
    route = np.array([[0.5, 0.5, 0.5], [4.0, 6.0, 5.0], [7.5, 7.5, 7.5]])
    regions = [Polytope.box([0.2] * 3, [4.5, 6.5, 5.5]), Polytope.box([3.5, 5.5, 4.5], [7.9] * 3)]
    common = dict(body_poses=0, dpi=80)
    plain = plot_trajectory_3d(
        tmp_path / "plain.png", arena, obstacles, goal, body, positions, **common
    )
    drawn = plot_trajectory_3d(
        tmp_path / "corridor.png",
        arena,
        obstacles,
        goal,
        body,
        positions,
        route=route,
        regions=regions,
        **common,
    )
    assert_not_blank(drawn)
    assert _purple_pixels(drawn) > _purple_pixels(plain) + 100
    # An empty route (no route found) draws nothing and is no error.
    empty = plot_trajectory_3d(
        tmp_path / "empty.png",
        arena,
        obstacles,
        goal,
        body,
        positions,
        route=np.zeros((0, 3)),
        **common,
    )
    assert _purple_pixels(empty) < _purple_pixels(drawn)
    with pytest.raises(NerfreachError, match="route"):
        plot_trajectory_3d(
            tmp_path / "bad.png", arena, obstacles, goal, body, positions, route=[1, 2]
        )
