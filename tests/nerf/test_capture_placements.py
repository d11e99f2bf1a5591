"""Captures of an object on a support (floor, table, wall, cushion): geometry and images.

The references are independent of the placement code: the ground truth against the mesh
written before the capture, the planes against the mesh's own extremes, the cameras
against the planes and the room read back from the dataset, the object's centre projected
through the written intrinsics, and Moller-Trumbore rays (against the support's triangles
or planes) through pixel centres.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from nerfreach.diagrams.capture import capture_dataset
from nerfreach.diagrams.capture_rig import ROOM_LABEL, CaptureRig
from nerfreach.nerf.capture.objects import load_mesh, write_object
from nerfreach.nerf.capture.placements import (
    CUSHION_SINK,
    PLACEMENTS,
    band_directions,
    plan_placement,
    write_support,
)
from nerfreach.nerf.capture.room import ROOM_SIZE_FACTOR
from nerfreach.nerf.capture.views import bounding_sphere, opengl_to_drake
from nerfreach.nerf.data.dataset import load_dataset

SUPPORTED = [name for name in PLACEMENTS if name != "floating"]
VIEWS, SIZE, SEED = 8, 32, 1


@pytest.fixture(scope="module")
def quadrotor_obj(tmp_path_factory) -> Path:
    return write_object("quadrotor", tmp_path_factory.mktemp("mesh") / "quadrotor.obj")


@pytest.fixture(scope="module", params=SUPPORTED)
def placed(request, quadrotor_obj, tmp_path_factory):
    """(placement name, dataset folder, placement.json, the support mesh or None)."""
    name = request.param
    out = tmp_path_factory.mktemp(name) / "dataset"
    capture_dataset(
        quadrotor_obj, out, views=VIEWS, width=SIZE, height=SIZE, seed=SEED,
        background="room", placement=name, progress=False,
    )  # fmt: skip
    record = json.loads((out / "placement.json").read_text())
    mesh = load_mesh(quadrotor_obj)
    meta = json.loads((out / "transforms.json").read_text())
    distance = meta["capture"]["camera_distance_m"]
    half = np.asarray(ROOM_SIZE_FACTOR) * distance
    plan = plan_placement(name, mesh.vertices, distance, half, VIEWS, SEED)
    support = plan.supports[0] if plan.supports else None
    return name, out, record, support


def _touching(record) -> dict:
    planes = [plane for plane in record["planes"] if plane["touches_object"]]
    assert len(planes) == 1
    return planes[0]


def _signed(points, plane) -> np.ndarray:
    return np.asarray(points) @ np.asarray(plane["normal"]) - plane["offset"]


def test_ground_truth_is_the_object_alone_and_unchanged(placed, quadrotor_obj):
    name, out, record, _ = placed
    original, written = load_mesh(quadrotor_obj), load_mesh(out / "ground_truth.obj")
    assert written.vertices.shape == original.vertices.shape
    np.testing.assert_allclose(written.vertices, original.vertices, atol=1e-6)
    assert len(written.faces) == len(original.faces)
    assert record["placement"] == name
    meta = json.loads((out / "transforms.json").read_text())
    assert meta["capture"]["placement"] == name and len(meta["frames"]) == VIEWS
    assert not list(out.glob("room*")) and not list(out.glob(f"{name}*"))  # no support files


def test_the_support_plane_touches_the_object(placed, quadrotor_obj, first_hits):
    name, out, record, support = placed
    vertices = load_mesh(quadrotor_obj).vertices
    plane = _touching(record)
    extent = np.ptp(vertices, axis=0)
    sink = CUSHION_SINK * extent.max() if name == "cushion" else 0.0
    assert record["sink_m"] == pytest.approx(sink, abs=1e-9)
    assert _signed(vertices, plane).min() == pytest.approx(-sink, abs=1e-6)
    normal = {"wall": [0.0, 1.0, 0.0]}.get(name, [0.0, 0.0, 1.0])
    assert plane["normal"] == normal
    room_low = np.asarray(record["room_centre"]) - record["room_half_extents_m"]
    floor = [p for p in record["planes"] if p["name"] == "floor"][0]
    assert floor["offset"] == pytest.approx(room_low[2])  # the floor plane is the room's
    if name == "wall":
        assert plane["offset"] == pytest.approx(room_low[1])  # the room's -y wall
    if name == "table":
        bounds = np.array(
            [record["supports"][0]["bounds_min"], record["supports"][0]["bounds_max"]]
        )
        assert bounds[1, 2] == pytest.approx(plane["offset"])  # the top face is the plane
        assert bounds[0, 2] == pytest.approx(floor["offset"])  # the legs stand on the floor
        centre, radius = bounding_sphere(vertices)
        assert np.all(bounds[1, :2] - centre[:2] >= 2.9 * radius)  # well beyond the object
        assert np.all(centre[:2] - bounds[0, :2] >= 2.9 * radius)
    if name == "cushion":
        # The cushion's surface, cast down onto, lies over the object's lowest points by at
        # least the sink, and by exactly the sink under the object's centre.
        triangles = support.vertices[support.triangles]
        low = vertices[vertices[:, 2] < vertices[:, 2].min() + 1e-6]
        centre = bounding_sphere(vertices)[0]
        for x, y in np.vstack([low[:, :2], centre[:2]]):
            origin = np.array([x, y, 10.0])
            t = first_hits(origin, np.array([[0.0, 0.0, -1.0]]), triangles)[0]
            assert 10.0 - t >= vertices[:, 2].min() + sink - 1e-6
        assert 10.0 - t == pytest.approx(vertices[:, 2].min() + sink, abs=1e-6)


def _cameras(out: Path):
    meta = json.loads((out / "transforms.json").read_text())
    poses = np.array([frame["transform_matrix"] for frame in meta["frames"]])
    return meta, poses


def test_cameras_are_on_the_free_side_in_the_room_and_see_the_object(
    placed, quadrotor_obj, first_hits
):
    name, out, record, support = placed
    meta, poses = _cameras(out)
    eyes = poses[:, :3, 3]
    vertices = load_mesh(quadrotor_obj).vertices
    centre = bounding_sphere(vertices)[0]
    for plane in record["planes"]:
        assert np.all(_signed(eyes, plane) > 0.0), plane["name"]
    low = np.asarray(record["room_centre"]) - record["room_half_extents_m"]
    high = np.asarray(record["room_centre"]) + record["room_half_extents_m"]
    assert np.all((eyes > low) & (eyes < high))
    offsets = eyes - centre
    angle = np.degrees(np.arcsin(_signed(offsets, {**_touching(record), "offset": 0.0})
                                 / np.linalg.norm(offsets, axis=1)))  # fmt: skip
    lowest, highest = (30.0, 90.0) if name == "wall" else (10.0, 70.0)
    assert np.all((angle >= lowest - 1e-6) & (angle <= highest + 1e-6)), angle
    # The object's centre projects inside every image (OpenGL camera: looks along -z).
    for pose in poses:
        x, y, z = pose[:3, :3].T @ (centre - pose[:3, 3])
        assert z < 0.0
        u = meta["cx"] + meta["fl_x"] * x / -z
        v = meta["cy"] - meta["fl_y"] * y / -z
        assert 0.0 <= u < meta["w"] and 0.0 <= v < meta["h"]
    if support is not None:  # nothing of the support lies between a camera and the centre
        triangles = support.vertices[support.triangles]
        for eye in eyes:
            direction = (centre - eye) / np.linalg.norm(centre - eye)
            hit = first_hits(eye, direction[None], triangles)[0]
            assert hit > np.linalg.norm(centre - eye)


def test_the_support_is_what_the_views_show_beside_the_object(placed, quadrotor_obj, first_hits):
    """Rays through the pixels where the object is not (bottom rows for a floor, a table
    or a cushion; the middle of the image for a wall) first meet the support."""
    name, out, record, support = placed
    dataset = load_dataset(out / "transforms.json")
    object_triangles = load_mesh(quadrotor_obj).triangles
    plane = _touching(record)
    room_low = np.asarray(record["room_centre"]) - record["room_half_extents_m"]
    room_high = np.asarray(record["room_centre"]) + record["room_half_extents_m"]
    bounds = (
        (
            np.array(record["supports"][0]["bounds_min"]),
            np.array(record["supports"][0]["bounds_max"]),
        )
        if record["supports"]
        else (room_low, room_high)
    )
    rows = np.arange(SIZE * SIZE) // SIZE
    cols = np.arange(SIZE * SIZE) % SIZE
    if name == "wall":
        chosen = (np.abs(rows - SIZE / 2) < SIZE / 4) & (np.abs(cols - SIZE / 2) < SIZE / 4)
    else:
        chosen = rows >= SIZE - 3
    for index in range(dataset.num_views):
        origins, directions, _ = dataset.rays(index)
        origin = origins[0]
        directions = directions[chosen]
        free = ~np.isfinite(first_hits(origin, directions, object_triangles))
        assert free.sum() >= 8
        directions = directions[free]
        if support is not None and name == "cushion":
            t = first_hits(origin, directions, support.vertices[support.triangles])
            assert np.all(np.isfinite(t))
            continue
        normal = np.asarray(plane["normal"])
        t = (plane["offset"] - origin @ normal) / (directions @ normal)
        points = origin + t[:, None] * directions
        inside = np.all((points >= bounds[0] - 1e-9) & (points <= bounds[1] + 1e-9), axis=1)
        assert np.all(t > 0) and inside.mean() >= 0.95, (index, inside.mean())
        # The image there has the support's texture, not a flat colour.
        image = dataset.images[index, ..., :3].reshape(-1, 3)[chosen][free]
        assert image.std(axis=0).max() > 0.02


def test_the_captured_images_show_the_support_mesh(placed, quadrotor_obj, tmp_path):
    """The capture's pixels that a render of the object and its support alone labels as
    background are the support's own pixels: the support is in the capture, where it is."""
    name, out, _, support = placed
    if support is None:
        pytest.skip(f"{name}: the support is the room's own face")
    meta, poses = _cameras(out)
    poses = poses[:3]
    path = write_support(support, tmp_path / f"{name}.obj")
    rig = CaptureRig(
        quadrotor_obj, [opengl_to_drake(pose) for pose in poses], SIZE, SIZE, meta["fl_x"],
        meta["fl_y"], meta["cx"], meta["cy"], near=meta["capture"]["near_m"],
        far=meta["capture"]["far_m"], background=(0.0, 0.0, 0.0), background_meshes=[path],
    )  # fmt: skip
    dataset = load_dataset(out / "transforms.json")
    for index in range(len(poses)):
        view = rig.render(index, depth=False)
        alone = view.label == ROOM_LABEL
        inner = alone.copy()  # away from edges (anti-aliased against the room or the object)
        for axis in (0, 1):
            for shift in (-1, 1):
                inner &= np.roll(alone, shift, axis=axis)
        inner[[0, -1], :] = inner[:, [0, -1]] = False
        assert inner.sum() > 0.15 * SIZE * SIZE
        captured = np.round(dataset.images[index, ..., :3] * 255.0)[inner]
        assert np.abs(captured - view.rgba[..., :3][inner].astype(float)).mean() < 2.0


def test_band_directions_cover_the_zone_evenly():
    """Exact count, unit length, the angles within the band; equal-area: the zone's two
    halves of equal area (split at the mean of the sines) hold half the directions each."""
    count, low, high = 400, 10.0, 70.0
    for axis in ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]):
        directions = band_directions(count, 3, axis, low, high)
        assert directions.shape == (count, 3)
        np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
        heights = directions @ np.asarray(axis)
        angles = np.degrees(np.arcsin(heights))
        assert angles.min() >= low - 1e-9 and angles.max() <= high + 1e-9
        middle = 0.5 * (math.sin(math.radians(low)) + math.sin(math.radians(high)))
        assert abs(np.mean(heights < middle) - 0.5) < 0.02
        across = directions - heights[:, None] * np.asarray(axis)
        assert np.linalg.norm(across.mean(axis=0)) < 0.05  # no azimuth preferred


def test_cli_capture_placement_and_its_error_without_the_room(tmp_path, quadrotor_obj, capsys):
    from nerfreach.cli import main

    out = tmp_path / "cli"
    arguments = ["capture", str(quadrotor_obj), "--out", str(out), "--views", "2"]
    arguments += ["--width", "16", "--height", "16"]
    assert main([*arguments, "--background", "room", "--placement", "floor"]) == 0
    assert json.loads((out / "placement.json").read_text())["placement"] == "floor"
    assert main([*arguments, "--placement", "table"]) == 2  # the white background
    error = capsys.readouterr().err.strip()
    assert "placement" in error and "room" in error and "\n" not in error
    with pytest.raises(SystemExit):
        main(["capture", "--help"])
    help_text = capsys.readouterr().out
    assert all(name in help_text for name in PLACEMENTS)
