"""Poses from photos: COLMAP structure from motion scored against the rig's known cameras."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.dataset import load_dataset
from nerfreach.nerf.data.poses import (
    colmap_camera_to_nerfstudio,
    estimate_poses,
    similarity_alignment,
)


def test_similarity_alignment_recovers_a_known_similarity():
    generator = np.random.default_rng(0)
    source = generator.normal(size=(20, 3))
    rotation = Rotation.random(random_state=1).as_matrix()
    target = 2.5 * source @ rotation.T + np.array([1.0, -2.0, 0.5])
    scale, fitted, shift = similarity_alignment(source, target)
    assert scale == pytest.approx(2.5)
    np.testing.assert_allclose(fitted, rotation, atol=1e-12)
    np.testing.assert_allclose(shift, [1.0, -2.0, 0.5], atol=1e-12)
    # A reflection is never returned: mirrored points get the best proper rotation.
    _, proper, _ = similarity_alignment(source, source * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(proper) == pytest.approx(1.0)
    with pytest.raises(NerfreachError, match="N >= 3"):
        similarity_alignment(source[:2], target[:2])


def test_colmap_cameras_become_nerfstudio_intrinsics():
    simple = colmap_camera_to_nerfstudio("SIMPLE_RADIAL", [300.0, 160.0, 120.0, -0.05])
    assert simple["camera_model"] == "OPENCV"
    assert (simple["fl_x"], simple["fl_y"], simple["cx"], simple["cy"]) == (300, 300, 160, 120)
    np.testing.assert_array_equal(simple["distortion"], [-0.05, 0, 0, 0, 0, 0, 0, 0])
    opencv = colmap_camera_to_nerfstudio("OPENCV", [300, 310, 160, 120, -0.1, 0.02, 1e-3, 2e-3])
    np.testing.assert_array_equal(opencv["distortion"], [-0.1, 0.02, 0, 0, 0, 0, 1e-3, 2e-3])
    full = colmap_camera_to_nerfstudio("FULL_OPENCV", [3, 3, 1, 1] + list(range(1, 9)))
    # COLMAP's order k1 k2 p1 p2 k3 k4 k5 k6 -> k1 k2 k3 k4 k5 k6 p1 p2.
    np.testing.assert_array_equal(full["distortion"], [1, 2, 5, 6, 7, 8, 3, 4])
    fisheye = colmap_camera_to_nerfstudio("OPENCV_FISHEYE", [3, 3, 1, 1, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(fisheye["distortion"][:4], [0.1, 0.2, 0.3, 0.4])
    with pytest.raises(NerfreachError, match="FOV is not supported"):
        colmap_camera_to_nerfstudio("FOV", [1, 1, 1, 1, 1])


def test_bad_photo_folders_are_one_line_errors(tmp_path, capsys):
    from nerfreach.cli import main

    with pytest.raises(NerfreachError, match="does not exist"):
        estimate_poses(tmp_path / "nowhere", tmp_path / "out")
    (tmp_path / "two").mkdir()
    for name in ("a.jpg", "b.png", "notes.txt"):
        (tmp_path / "two" / name).write_bytes(b"")
    with pytest.raises(NerfreachError, match="has 2 photos"):
        estimate_poses(tmp_path / "two", tmp_path / "out")
    with pytest.raises(NerfreachError, match="max error: expected a positive number"):
        estimate_poses(tmp_path / "two", tmp_path / "out", max_error=0.0)
    with pytest.raises(NerfreachError, match="camera model 'KB' is not supported"):
        estimate_poses(tmp_path / "two", tmp_path / "out", camera_model="KB")
    assert main(["poses", str(tmp_path / "two"), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip()
    assert "has 2 photos" in error and "\n" not in error


PHOTOS = 24
"""Photos of the orbit. 24 match as well as 30 did (0.4 % of the radius, 0.1 deg) in 40 % less
time; 16-20 put the worst camera at 0.7-0.9 %, too near the 1 % bound. Seeded, a run repeats;
over seeds 0-19 the worst camera is 0.28-0.40 % out (with COLMAP's 4 px thresholds, 2 of 20
seeds put one 1.2 % out)."""


@pytest.fixture(scope="module")
def room_photos(tmp_path_factory):
    """Photos the rig renders of the quadrotor in the textured room, walking around it."""
    from nerfreach.diagrams.capture import capture_dataset_at_poses
    from nerfreach.nerf.capture.objects import load_mesh, write_object
    from nerfreach.nerf.capture.room import ROOM_SIZE_FACTOR
    from nerfreach.nerf.capture.views import (
        bounding_sphere,
        camera_distance,
        focal_length_for,
        orbit_poses,
    )

    folder = tmp_path_factory.mktemp("photos")
    mesh = write_object("quadrotor", folder / "quadrotor.obj")
    centre, radius = bounding_sphere(load_mesh(mesh).vertices)
    field_of_view, width, height = 90.0, 320, 240  # a wide lens: SfM is better conditioned
    distance = camera_distance(radius, field_of_view)
    focal = focal_length_for(width, height, field_of_view)
    transforms = capture_dataset_at_poses(
        mesh,
        folder / "capture",
        orbit_poses(PHOTOS, centre, distance, (10.0, 50.0)),
        width,
        height,
        focal,
        focal,
        near=0.02,
        far=10.0 * distance,
        background="room",
        room=(centre, np.asarray(ROOM_SIZE_FACTOR) * distance), progress=False,
    )  # fmt: skip
    return transforms, distance


@pytest.mark.slow
def test_structure_from_motion_recovers_the_rig_poses(room_photos, tmp_path):
    transforms, camera_radius = room_photos
    truth = json.loads(transforms.read_text())
    summary = estimate_poses(transforms.parent / "images", tmp_path / "posed", seed=0)
    assert summary["registered"] == summary["photos"] == PHOTOS
    meta = json.loads((tmp_path / "posed" / "transforms.json").read_text())
    assert meta["camera_model"] == "OPENCV"
    assert {"k1", "k2", "p1", "p2", "fl_x", "cx"} <= set(meta)
    assert (tmp_path / "posed" / "colmap" / "sparse" / "0").is_dir()
    true_poses = {f["file_path"]: np.array(f["transform_matrix"]) for f in truth["frames"]}
    estimated = {f["file_path"]: np.array(f["transform_matrix"]) for f in meta["frames"]}
    names = sorted(true_poses)
    true_centres = np.stack([true_poses[n][:3, 3] for n in names])
    estimated_centres = np.stack([estimated[n][:3, 3] for n in names])
    scale, rotation, shift = similarity_alignment(estimated_centres, true_centres)
    aligned = scale * estimated_centres @ rotation.T + shift
    position_error = np.linalg.norm(aligned - true_centres, axis=1) / camera_radius
    assert position_error.max() <= 0.01, position_error.max()
    angles = []
    for name in names:
        relative = (rotation @ estimated[name][:3, :3]).T @ true_poses[name][:3, :3]
        angles.append(np.degrees(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1, 1))))
    assert max(angles) <= 1.0, max(angles)
    # The focal length is recovered too (the rig's is known); OPENCV's k1 trades against it.
    assert meta["fl_x"] == pytest.approx(truth["fl_x"], rel=0.03)
    # The COLMAP model written beside it reads as the same cameras, with its points.
    written = load_dataset(tmp_path / "posed")
    model = load_dataset(tmp_path / "posed" / "colmap" / "sparse" / "0")
    np.testing.assert_allclose(model.camera_to_world, written.camera_to_world, atol=1e-9)
    np.testing.assert_allclose(model.distortion, written.distortion, atol=1e-12)
    np.testing.assert_allclose(model.fx, written.fx, atol=1e-9)
    assert len(model.sparse_points) == summary["points"]
    np.testing.assert_array_equal(written.sparse_points, model.sparse_points)
    print(
        f"SfM vs rig: position error max {100 * position_error.max():.2f} % of the radius, "
        f"rotation error max {max(angles):.3f} deg, focal {meta['fl_x']:.1f} vs {truth['fl_x']:.1f}"
    )
