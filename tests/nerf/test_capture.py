"""Capture: camera conventions checked by ray casting against the mesh, dataset layout, errors.

The reference is independent of Drake: rays through nerfstudio pixel centres, cast with a
Moller-Trumbore routine against the ground-truth mesh, must hit exactly where the rendered
label (alpha) image shows the object, at the z-depth the depth image holds.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from nerfreach.diagrams.capture import capture_dataset, capture_dataset_at_poses
from nerfreach.errors import NerfreachError
from nerfreach.nerf.capture import views as capture_module
from nerfreach.nerf.capture.objects import load_mesh, quadrotor_mesh, write_object
from nerfreach.nerf.capture.views import (
    OPENGL_FROM_DRAKE_CAMERA,
    bounding_sphere,
    camera_distance,
    look_at,
    opengl_to_drake,
    sphere_directions,
    sphere_poses,
)
from nerfreach.nerf.data.dataset import load_dataset

WIDTH, HEIGHT = 41, 32  # odd and unequal, so a half-pixel or transposition error shows


@pytest.fixture(scope="module")
def quadrotor_obj(tmp_path_factory) -> Path:
    return write_object("quadrotor", tmp_path_factory.mktemp("mesh") / "quadrotor.obj")


@pytest.fixture(scope="module")
def captured(quadrotor_obj, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("capture") / "dataset"
    capture_dataset(quadrotor_obj, out, views=8, width=WIDTH, height=HEIGHT, seed=3, progress=False)
    return out


def test_rays_through_pixel_centres_hit_where_labels_and_depth_say(captured, first_hits):
    meta = json.loads((captured / "transforms.json").read_text())
    triangles = load_mesh(captured / meta["ground_truth_mesh"]).triangles
    fx, fy, cx, cy = meta["fl_x"], meta["fl_y"], meta["cx"], meta["cy"]
    columns, rows = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    # nerfstudio: pixel centres at +0.5, OpenGL camera axes (y up, looking along -z).
    directions_camera = np.stack(
        [(columns + 0.5 - cx) / fx, -(rows + 0.5 - cy) / fy, -np.ones(columns.shape)], axis=-1
    ).reshape(-1, 3)
    total_object_pixels = 0
    for frame in meta["frames"][:4]:
        camera_to_world = np.array(frame["transform_matrix"])
        directions = directions_camera @ camera_to_world[:3, :3].T
        t = first_hits(camera_to_world[:3, 3], directions, triangles).reshape(HEIGHT, WIDTH)
        hit = np.isfinite(t)
        rgba = np.asarray(Image.open(captured / frame["file_path"]))
        depth_mm = np.asarray(Image.open(captured / frame["depth_file_path"])).astype(float)
        alpha = rgba[..., 3] > 0
        total_object_pixels += alpha.sum()
        # The rasteriser samples pixel centres, as the rays do: silhouettes agree exactly
        # (a pixel or two of numerical ties at most).
        assert np.sum(hit != alpha) <= 2, np.sum(hit != alpha)
        both = hit & alpha
        # The camera-frame direction has z = -1, so t is the z-depth: depth PNG in mm.
        np.testing.assert_allclose(
            depth_mm[both] * meta["depth_unit_scale_factor"], t[both], atol=2e-3
        )
        assert np.all(depth_mm[~alpha] == 0)
        # Background pixels are the white background colour.
        assert np.all(rgba[~alpha][:, :3] == 255)
    assert total_object_pixels > 200


def test_a_half_pixel_shift_would_be_caught(captured, first_hits):
    """The check above is sensitive: rays shifted by half a pixel disagree on many pixels."""
    meta = json.loads((captured / "transforms.json").read_text())
    triangles = load_mesh(captured / meta["ground_truth_mesh"]).triangles
    frame = meta["frames"][0]
    camera_to_world = np.array(frame["transform_matrix"])
    alpha = np.asarray(Image.open(captured / frame["file_path"]))[..., 3] > 0
    columns, rows = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    shifted = np.stack(
        [
            (columns - meta["cx"]) / meta["fl_x"],
            -(rows - meta["cy"]) / meta["fl_y"],
            -np.ones(columns.shape),
        ],
        axis=-1,
    ).reshape(-1, 3)
    t = first_hits(camera_to_world[:3, 3], shifted @ camera_to_world[:3, :3].T, triangles)
    assert np.sum(np.isfinite(t).reshape(HEIGHT, WIDTH) != alpha) > 10


def test_visible_surface_points_project_onto_the_object(tmp_path, first_hits):
    """Points sampled on a crate's faces, seen by a camera, project onto object pixels."""
    mesh_path = write_object("crate", tmp_path / "crate.obj")
    width, height = 96, 80
    transforms = capture_dataset(
        mesh_path, tmp_path / "crate_ds", views=4, width=width, height=height, progress=False
    )
    meta = json.loads(transforms.read_text())
    mesh = load_mesh(mesh_path)
    points, _ = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    checked = 0
    for frame in meta["frames"]:
        camera_to_world = np.array(frame["transform_matrix"])
        world_to_camera = np.linalg.inv(camera_to_world)
        p_camera = points @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
        z = -p_camera[:, 2]
        u = meta["fl_x"] * p_camera[:, 0] / z + meta["cx"]
        v = -meta["fl_y"] * p_camera[:, 1] / z + meta["cy"]
        # Visible: the ray from the camera to the point hits nothing before it.
        origin = camera_to_world[:3, 3]
        offsets = points - origin
        distances = np.linalg.norm(offsets, axis=1)
        first = first_hits(origin, offsets / distances[:, None], mesh.triangles)
        inside = (u > 1) & (u < width - 1) & (v > 1) & (v < height - 1)
        visible = inside & (first > distances - 1e-6)
        alpha = np.asarray(Image.open(transforms.parent / frame["file_path"]))[..., 3] > 0
        depth = np.asarray(Image.open(transforms.parent / frame["depth_file_path"])) * 1e-3
        column, row = np.floor(u[visible]).astype(int), np.floor(v[visible]).astype(int)
        # Every visible point lies in an object pixel or beside one (across the silhouette).
        near_object = np.zeros(len(column), bool)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                near_object |= alpha[row + dr, column + dc]
        assert near_object.all()
        on_object = alpha[row, column]
        # Only points in silhouette pixels whose centre is off the object miss (a few %).
        assert on_object.mean() > 0.93
        # The pixel centre's depth differs from the point's by the face's slope times less
        # than a pixel's footprint (pixel_size at that depth).
        pixel_size = z[visible] / meta["fl_x"]
        slope_bound = 3.0 * pixel_size + 2e-3
        error = np.abs(depth[row, column] - z[visible])
        assert np.mean(error[on_object] < slope_bound[on_object]) > 0.97
        assert np.median(error[on_object]) < 0.01
        checked += int(visible.sum())
    assert checked > 1000


def test_dataset_layout_and_round_trip(captured, quadrotor_obj):
    meta = json.loads((captured / "transforms.json").read_text())
    for key in ("camera_model", "fl_x", "fl_y", "cx", "cy", "w", "h", "frames"):
        assert key in meta
    assert (meta["w"], meta["h"]) == (WIDTH, HEIGHT)
    assert meta["cx"] == WIDTH / 2 and meta["cy"] == HEIGHT / 2
    assert meta["depth_unit_scale_factor"] == 0.001
    frames = [frame["file_path"] for frame in meta["frames"]]
    assert meta["test_filenames"] == meta["val_filenames"] == [frames[0]]
    assert sorted(meta["train_filenames"] + meta["test_filenames"]) == sorted(frames)
    assert not list(captured.parent.glob(".*partial*"))
    dataset = load_dataset(captured)
    assert dataset.images.shape == (8, HEIGHT, WIDTH, 4)
    assert dataset.depths.shape == (8, HEIGHT, WIDTH)
    np.testing.assert_array_equal(dataset.test_indices, [0])
    np.testing.assert_array_equal(dataset.train_indices, np.arange(1, 8))
    np.testing.assert_allclose(dataset.camera_to_world[3], meta["frames"][3]["transform_matrix"])
    png = np.asarray(Image.open(captured / frames[5])).astype(np.float32) / 255
    np.testing.assert_allclose(dataset.images[5], png, atol=1e-7)
    assert set(np.unique(dataset.images[..., 3])) == {0.0, 1.0}
    assert np.all((dataset.depths > 0) == (dataset.images[..., 3] > 0))
    # Ground truth: the same mesh, in the same frame (no normalisation).
    assert dataset.ground_truth_mesh == captured / "ground_truth.obj"
    truth = load_mesh(dataset.ground_truth_mesh)
    np.testing.assert_allclose(truth.bounds, quadrotor_mesh().bounds, atol=1e-7)
    # Cameras look at the bounding-sphere centre from the chosen distance.
    centre, radius = bounding_sphere(quadrotor_mesh().vertices)
    distances = np.linalg.norm(dataset.camera_to_world[:, :3, 3] - centre, axis=1)
    np.testing.assert_allclose(distances, camera_distance(radius, 40.0), rtol=1e-7)
    forward = -dataset.camera_to_world[:, :3, 2]
    to_centre = centre - dataset.camera_to_world[:, :3, 3]
    np.testing.assert_allclose(forward, to_centre / distances[:, None], atol=1e-9)


def test_views_cover_the_sphere_and_are_seeded():
    directions = sphere_directions(48, seed=0)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    np.testing.assert_array_equal(directions, sphere_directions(48, seed=0))
    assert not np.allclose(directions, sphere_directions(48, seed=1))
    # Quasi-uniform: nearly zero mean; every direction on the sphere is near a view.
    assert np.linalg.norm(directions.mean(axis=0)) < 0.1
    probes = sphere_directions(2000, seed=7)
    nearest = np.max(probes @ directions.T, axis=1)
    assert np.degrees(np.arccos(nearest.min())) < 25.0
    # No two views coincide.
    cosines = directions @ directions.T - 2 * np.eye(48)
    assert np.degrees(np.arccos(cosines.max())) > 8.0
    assert directions[:, 2].max() > 0.9 and directions[:, 2].min() < -0.9


def test_look_at_and_axis_conversion():
    for eye in ([1.0, 2.0, 3.0], [0.0, 0.0, 2.0], [0.0, 0.0, -2.0]):
        pose = look_at(np.array(eye), np.zeros(3))
        rotation = pose[:3, :3]
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        np.testing.assert_allclose(-rotation[:, 2], -np.array(eye) / np.linalg.norm(eye))
        # Drake camera axes: z forward (towards the target), y down.
        drake = opengl_to_drake(pose)
        np.testing.assert_allclose(drake[:3, 2], -np.array(eye) / np.linalg.norm(eye))
        np.testing.assert_allclose(drake[:3, 1], -pose[:3, 1])
        np.testing.assert_allclose(opengl_to_drake(drake), pose)
    assert np.all(np.diag(OPENGL_FROM_DRAKE_CAMERA) == [1, -1, -1, 1])
    # Image up is world +z where possible.
    assert look_at(np.array([2.0, 0.0, 0.0]), np.zeros(3))[2, 1] == pytest.approx(1.0)
    poses = sphere_poses(5, np.array([0.1, 0.2, 0.3]), 2.0)
    np.testing.assert_allclose(np.linalg.norm(poses[:, :3, 3] - [0.1, 0.2, 0.3], axis=1), 2.0)


def test_other_mesh_formats_capture(tmp_path):
    path = tmp_path / "quadrotor.ply"
    quadrotor_mesh().export(path)
    transforms = capture_dataset(
        path, tmp_path / "ds", views=2, width=16, height=16, progress=False
    )
    dataset = load_dataset(transforms)
    assert dataset.images[..., 3].sum() > 10
    # Colours survive the conversion: more than two distinct object colours are seen.
    rgb = dataset.images[..., :3][dataset.images[..., 3] > 0]
    assert len(np.unique(np.round(rgb, 1), axis=0)) > 2


def test_bad_meshes_and_settings_give_one_line_errors(tmp_path, quadrotor_obj):
    out = tmp_path / "ds"
    with pytest.raises(NerfreachError, match="does not exist") as error:
        capture_dataset(tmp_path / "nothing.obj", out, views=2, width=8, height=8, progress=False)
    assert "\n" not in str(error.value)
    unreadable = tmp_path / "broken.stl"
    unreadable.write_bytes(b"solid\x00\xff garbage")
    with pytest.raises(NerfreachError, match="broken.stl") as error:
        capture_dataset(unreadable, out, views=2, width=8, height=8, progress=False)
    assert "\n" not in str(error.value)
    with pytest.raises(NerfreachError, match="views"):
        capture_dataset(quadrotor_obj, out, views=0, progress=False)
    with pytest.raises(NerfreachError, match="width"):
        capture_dataset(quadrotor_obj, out, views=2, width=0, progress=False)
    with pytest.raises(NerfreachError, match="radius"):
        capture_dataset(quadrotor_obj, out, views=2, width=8, height=8, radius=0.1, progress=False)
    assert not out.exists()
    assert not list(tmp_path.glob(".ds.partial*"))


def test_empty_scene_is_an_error_and_leaves_nothing(tmp_path, quadrotor_obj):
    # Cameras looking away from the object: nothing rendered.
    poses = np.stack(
        [look_at(np.array([2.0, 0.0, z]), np.array([4.0, 0.0, z])) for z in (0.0, 0.5)]
    )
    out = tmp_path / "away"
    with pytest.raises(NerfreachError, match="nothing rendered") as error:
        capture_dataset_at_poses(
            quadrotor_obj,
            out,
            poses,
            width=16,
            height=16,
            focal_x=20.0,
            focal_y=20.0,
            near=0.01,
            far=10.0,
            progress=False,
        )
    assert "\n" not in str(error.value)
    assert not out.exists()
    assert not list(tmp_path.glob(".*"))


def test_a_crash_mid_capture_leaves_no_dataset(tmp_path, quadrotor_obj, monkeypatch):
    from nerfreach.diagrams import capture_rig as rig_module

    calls = {"count": 0}
    original = rig_module.CaptureRig.render

    def failing_render(self, index, **options):
        calls["count"] += 1
        if calls["count"] == 3:
            raise KeyboardInterrupt
        return original(self, index, **options)

    monkeypatch.setattr(rig_module.CaptureRig, "render", failing_render)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        capture_dataset(quadrotor_obj, out, views=5, width=8, height=8, progress=False)
    assert not out.exists()
    assert not list(tmp_path.glob(".*"))


def test_existing_outputs_are_replaced_only_when_they_are_datasets(tmp_path, quadrotor_obj):
    out = tmp_path / "ds"
    capture_dataset(quadrotor_obj, out, views=2, width=8, height=8, progress=False)
    (out / "stale.txt").write_text("old")
    capture_dataset(quadrotor_obj, out, views=3, width=8, height=8, progress=False)
    assert not (out / "stale.txt").exists()
    assert len(json.loads((out / "transforms.json").read_text())["frames"]) == 3
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(NerfreachError, match="refusing"):
        capture_dataset(quadrotor_obj, other, views=2, width=8, height=8, progress=False)
    assert (other / "keep.txt").read_text() == "mine"


def test_capture_diagram_is_written(captured):
    text = (captured / "capture_diagram.dot").read_text()
    assert "scene_graph" in text and "camera_7" in text
    assert capture_module.DEFAULT_FIELD_OF_VIEW_DEG == 40.0


def test_cli_capture(tmp_path, quadrotor_obj, capsys):
    from nerfreach.cli import main

    out = tmp_path / "cli_ds"
    status = main(
        [
            "capture",
            str(quadrotor_obj),
            "--out",
            str(out),
            "--views",
            "2",
            "--width",
            "8",
            "--height",
            "8",
        ]
    )
    assert status == 0 and (out / "transforms.json").is_file()
    assert main(["capture", str(tmp_path / "missing.obj"), "--out", str(tmp_path / "x")]) == 2
    assert "error:" in capsys.readouterr().err


DISTORTION = {"k1": -0.15, "k2": 0.03, "p1": 0.002, "p2": -0.001}


def _silhouette_mismatch(dataset, triangles, index, cameras, first_hits) -> tuple[int, int]:
    """Pixels where the ray cast through ``cameras``' pixel centres disagrees with alpha."""
    origins, directions, _ = cameras.rays(index)
    hits = np.isfinite(first_hits(origins[0], directions, triangles))
    alpha = dataset.images[index, ..., 3].reshape(-1) > 0.5
    return int(np.sum(hits != alpha)), int(alpha.sum())


def test_distorted_capture_matches_rays_through_undistorted_pixels(tmp_path, first_hits):
    """The OpenCV-warped silhouettes agree with rays undistorted per pixel; pinhole rays don't."""
    crate = write_object("crate", tmp_path / "crate.obj")
    # A wide field of view, so that the object sits where the lens moves pixels by several px.
    transforms = capture_dataset(
        crate, tmp_path / "ds", views=3, width=96, height=72, distortion=DISTORTION,
        field_of_view_deg=90.0, progress=False,
    )  # fmt: skip
    meta = json.loads(transforms.read_text())
    assert meta["camera_model"] == "OPENCV"
    assert {key: meta[key] for key in DISTORTION} == DISTORTION
    dataset = load_dataset(transforms)
    assert dataset.is_distorted.all()
    pinhole = dataset.select(np.arange(dataset.num_views))
    pinhole.distortion = np.zeros_like(pinhole.distortion)
    triangles = load_mesh(dataset.ground_truth_mesh).triangles
    for index in range(dataset.num_views):
        wrong, silhouette = _silhouette_mismatch(dataset, triangles, index, dataset, first_hits)
        ignored, _ = _silhouette_mismatch(dataset, triangles, index, pinhole, first_hits)
        assert silhouette > 1000
        # Resampling the (twice finer) pinhole label moves an edge by up to a quarter pixel.
        assert wrong <= 0.02 * silhouette, (wrong, silhouette)
        assert ignored > 5 * wrong, (ignored, wrong)


def test_room_capture_is_rgb_jpeg_without_alpha_or_depth(tmp_path, quadrotor_obj):
    transforms = capture_dataset(
        quadrotor_obj, tmp_path / "room", views=3, width=48, height=40, background="room",
        distortion=DISTORTION, jpeg_quality=90, progress=False,
    )  # fmt: skip
    meta = json.loads(transforms.read_text())
    assert meta["capture"]["background"] == "room"
    assert not meta["capture"]["alpha"] and not meta["capture"]["depth"]
    assert all(frame["file_path"].endswith(".jpg") for frame in meta["frames"])
    assert all("depth_file_path" not in frame for frame in meta["frames"])
    with Image.open(transforms.parent / meta["frames"][0]["file_path"]) as image:
        assert image.format == "JPEG" and image.mode == "RGB"
    assert not list((transforms.parent).glob("room*"))  # the room is not part of the dataset
    dataset = load_dataset(transforms)
    assert dataset.depths is None and not dataset.has_alpha
    assert np.all(dataset.images[..., 3] == 1.0)
    assert dataset.ground_truth_mesh == transforms.parent / "ground_truth.obj"
    # The room fills the background with texture (a white background would be flat).
    corners = dataset.images[:, :6, :6, :3].reshape(-1, 3)
    assert corners.mean() < 0.9 and corners.std() > 0.02


def test_cli_capture_room_and_bad_distortion(tmp_path, quadrotor_obj, capsys):
    from nerfreach.cli import main

    out = tmp_path / "cli_room"
    arguments = ["capture", str(quadrotor_obj), "--out", str(out), "--views", "2"]
    arguments += ["--width", "16", "--height", "16", "--background", "room", "--jpeg", "80"]
    assert main([*arguments, "--distort=-0.1,0.01,0.001,0.0"]) == 0
    meta = json.loads((out / "transforms.json").read_text())
    assert meta["k1"] == -0.1 and meta["p1"] == 0.001
    assert main([*arguments, "--distort=-0.1,0.01,0.001"]) == 2
    error = capsys.readouterr().err.strip()
    assert "--distort" in error and "\n" not in error
    assert main([*arguments, "--camera-model", "OPENCV_FISHEYE", "--distort", "1,2"]) == 2
