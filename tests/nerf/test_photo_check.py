"""The photo-consistency check against a ray-cast scene whose missing part is known."""

from __future__ import annotations

import numpy as np
import pytest

from nerfreach.geometry import Polytope
from nerfreach.nerf.data.cameras import Cameras
from nerfreach.nerf.extraction.photo_check import _sight_meets, unexplained_matter

CENTRE = np.array([0.16, 0.1, 0.04])
RADIUS = 0.05
SIZE = 48
VIEWS = 24


def _scene(nerf_box, with_ball: bool, plain: bool = False):
    """Views on an orbit of a red ball in front of a background of noise (a different
    colour at every pixel of every view, as a textured room seen from many places), or of
    one plain grey."""
    rng = np.random.default_rng(0)
    poses, images = [], []
    for k in range(VIEWS):
        pose, eye, directions, _ = nerf_box.orbit_rays(k, VIEWS, SIZE, radius=1.2, z_span=1.4)
        image = rng.uniform(0.0, 1.0, (SIZE * SIZE, 3))
        if plain:
            image[:] = 0.5
        if with_ball:
            offset = eye - CENTRE
            along = directions @ offset
            hit = along**2 - (offset @ offset - RADIUS**2) > 0
            image[hit] = [0.85, 0.1, 0.1]
        poses.append(pose)
        images.append(image.reshape(SIZE, SIZE, 3))
    focal = np.full(VIEWS, 1.1 * SIZE)
    cameras = Cameras(
        camera_to_world=np.stack(poses),
        fx=focal,
        fy=focal,
        cx=np.full(VIEWS, SIZE / 2),
        cy=np.full(VIEWS, SIZE / 2),
        width=SIZE,
        height=SIZE,
    )
    return cameras, (np.stack(images) * 255).round().astype(np.uint8)


def _check(nerf_box, with_ball: bool, plain: bool = False) -> dict:
    cameras, images = _scene(nerf_box, with_ball, plain)
    hull = Polytope.box(np.array([-0.06, -0.06, -0.06]), np.array([0.06, 0.06, 0.06]))
    spacing = 0.01
    return unexplained_matter(
        hull.A,
        hull.b,
        cameras,
        images,
        [-0.3] * 3,
        [0.3] * 3,
        spacing,
        clearance=0.03,
    )


def test_a_ball_the_hull_leaves_out_is_found_where_it_is(nerf_box):
    found = _check(nerf_box, with_ball=True)
    # every node inside the ball sees red from every view; a node just outside it sees the
    # ball from the views looking through it (about half), so the region is a little wider
    inside = 4.0 / 3.0 * np.pi * RADIUS**3 / 0.01**3
    wider = 4.0 / 3.0 * np.pi * (RADIUS + 0.015) ** 3 / 0.01**3
    assert 0.9 * inside <= found["largest_nodes"] <= wider, found
    assert np.linalg.norm(np.asarray(found["largest_centre"]) - CENTRE) < 0.005
    lower, upper = np.asarray(found["largest_lower"]), np.asarray(found["largest_upper"])
    assert np.all(lower >= CENTRE - RADIUS - 0.03) and np.all(upper <= CENTRE + RADIUS + 0.03)
    assert found["consistent_nodes"] - found["largest_nodes"] <= 5  # little else agrees
    assert found["tested_nodes"] > 0.9 * 60**3


def test_free_space_in_front_of_a_textured_background_is_not_matter(nerf_box):
    found = _check(nerf_box, with_ball=False)
    assert found["largest_nodes"] <= 3, found


def test_nodes_near_the_hull_are_not_tested(nerf_box):
    cameras, images = _scene(nerf_box, with_ball=True)
    around = Polytope.box(CENTRE - RADIUS, CENTRE + RADIUS)  # a hull that holds the ball
    found = unexplained_matter(
        around.A, around.b, cameras, images, [-0.3] * 3, [0.3] * 3, 0.01, clearance=0.03
    )
    assert found["largest_nodes"] <= 3, found
    # the nodes within 0.03 of the ball's box (facet distance) are skipped: 16^3 of 60^3
    assert found["tested_nodes"] == pytest.approx(60**3 - 16**3, rel=0.02)


def test_a_plain_background_agrees_everywhere_and_counts_as_background(nerf_box):
    # every node agrees, the region reaches the box's faces: the background's, no part
    # reported (the check's blind spot: it cannot see the ball in front of a plain wall)
    found = _check(nerf_box, with_ball=True, plain=True)
    assert found["largest_nodes"] == 0 and found["largest_centre"] is None
    assert found["background_nodes"] == found["consistent_nodes"] > 0.9 * found["tested_nodes"]


def test_lines_of_sight_meet_a_polytope_as_brute_force_sampling_says():
    rng = np.random.default_rng(4)
    box = Polytope.box(np.array([-0.1, -0.2, -0.05]), np.array([0.2, 0.1, 0.15]))
    centre = np.array([1.0, 0.6, 0.4])
    points = rng.uniform(-0.6, 0.6, (400, 3))
    got = _sight_meets(centre, points, box.A, box.b)
    # the ray from the camera through each point, sampled (every 0.05 mm) where it is as far
    # from the camera as some point of the box
    corners = box.vertices
    near = np.linalg.norm(np.clip(centre, corners.min(axis=0), corners.max(axis=0)) - centre)
    far = np.linalg.norm(corners - centre, axis=1).max()
    expected = []
    for p in points:
        length = np.linalg.norm(p - centre)
        t = np.linspace(near / length, far / length, 20001)
        expected.append(bool(box.contains(centre + t[:, None] * (p - centre), tol=0.0).any()))
    assert got.tolist() == expected
    assert 0 < got.sum() < len(points)


def test_the_regions_returned_are_the_flagged_nodes(nerf_box):
    cameras, images = _scene(nerf_box, with_ball=True)
    hull = Polytope.box(np.array([-0.06, -0.06, -0.06]), np.array([0.06, 0.06, 0.06]))
    args = (hull.A, hull.b, cameras, images, [-0.3] * 3, [0.3] * 3, 0.01)
    found = unexplained_matter(*args, clearance=0.03, min_nodes=64)
    assert found["regions"].shape == (found["largest_nodes"], 3)
    assert np.linalg.norm(found["regions"] - CENTRE, axis=1).max() < RADIUS + 0.03
    too_big = unexplained_matter(*args, clearance=0.03, min_nodes=found["largest_nodes"] + 1)
    assert too_big["regions"].shape == (0, 3)


def test_a_flagged_region_is_held_by_the_hull(nerf_box, tmp_path):
    from nerfreach.geometry import load_polytope_json
    from nerfreach.nerf.config import ExtractConfig
    from nerfreach.nerf.extraction.hull_outputs import write_hull_outputs
    from nerfreach.nerf.extraction.point_cloud import PointCloud

    cameras, images = _scene(nerf_box, with_ball=True)
    box = np.array([[x, y, z] for x in (-0.06, 0.06) for y in (-0.06, 0.06) for z in (-0.06, 0.06)])
    directions = np.random.default_rng(1).normal(size=(2000, 3))
    sphere = CENTRE + RADIUS * directions / np.linalg.norm(directions, axis=1)[:, None]
    for grow in (True, False):
        photos = (
            cameras,
            images,
            [-0.3] * 3,
            [0.3] * 3,
            0.01,
            ExtractConfig(photo_check_grow=grow),
            None,
        )
        summary = write_hull_outputs(
            PointCloud(box), tmp_path / str(grow), 0.0, None, None, "test", {}, photos=photos
        )
        assert summary["flags"][0].startswith("POSSIBLY MISSING PART")
        assert ("grown_by_nodes" in summary["photo_check"]) is grow
        # independent reference: the analytic ball, which the box's hull leaves out
        hull = load_polytope_json(tmp_path / str(grow) / "hull.json")
        assert bool(np.all(hull.contains(sphere))) is grow
        assert bool(np.all(hull.contains(box)))
