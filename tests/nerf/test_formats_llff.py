"""LLFF's poses_bounds.npy: poses from a known camera set, hwf scaled to the images read."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.dataset import load_dataset

STATED_W, STATED_H, FOCAL = 40, 30, 36.0  # hwf: the resolution the poses were computed at
WIDTH, HEIGHT = 20, 15  # the files in images/
COUNT = 10
rng = np.random.default_rng(5)
POINTS = rng.uniform(-0.3, 0.3, (25, 3))


def _camera_to_world_opencv(index: int) -> np.ndarray:
    """A known camera: OpenCV axes (x right, y down, z forward), looking at the origin."""
    angle = 0.5 * index
    eye = np.array([2.5 * np.cos(angle), 2.5 * np.sin(angle), 0.2 * (index % 4)])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, np.cross(forward, right), forward], axis=-1)
    pose[:3, 3] = eye
    return pose


def _name(index: int) -> str:
    return f"IMG_{index * 37 % 101:03d}.JPG"  # sorted by name: not the index order


def _order() -> list[int]:
    return sorted(range(COUNT), key=_name)


def _write(folder: Path, count=COUNT) -> Path:
    """An LLFF dataset as imgs2poses writes it: [down, right, back | centre | hwf], near, far."""
    (folder / "images").mkdir(parents=True)
    rows = []
    for index in _order()[:count]:
        pose = _camera_to_world_opencv(index)
        right, down, forward = pose[:3, 0], pose[:3, 1], pose[:3, 2]
        matrix = np.stack([down, right, -forward, pose[:3, 3], [STATED_H, STATED_W, FOCAL]], -1)
        rows.append(np.concatenate([matrix.ravel(), [0.5 + index, 4.0 + index]]))
    for index in range(COUNT):
        pixels = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
        Image.fromarray(pixels).save(folder / "images" / _name(index), format="PNG")
    np.save(folder / "poses_bounds.npy", np.asarray(rows))
    return folder / "poses_bounds.npy"


def _pixels(index: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The points' pixels through K [R | t] at images ``scale`` times hwf's size."""
    world_to_camera = np.linalg.inv(_camera_to_world_opencv(index))
    p = POINTS @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
    focal, cx, cy = FOCAL * scale, STATED_W * scale / 2, STATED_H * scale / 2
    return np.stack([focal * p[:, 0] / p[:, 2] + cx, focal * p[:, 1] / p[:, 2] + cy], -1), p[:, 2]


def test_poses_and_intrinsics_match_the_known_cameras(tmp_path):
    source = _write(tmp_path)
    for path in (tmp_path, source):
        dataset = load_dataset(path)
        assert (dataset.width, dataset.height, dataset.num_views) == (WIDTH, HEIGHT, COUNT)
        for view, index in enumerate(_order()):
            # The OpenGL pose is the OpenCV one with its y and z axes flipped.
            expected = _camera_to_world_opencv(index) @ np.diag([1.0, -1.0, -1.0, 1.0])
            np.testing.assert_allclose(dataset.camera_to_world[view], expected, atol=1e-12)
            pixels, depth = _pixels(index, WIDTH / STATED_W)
            projected, projected_depth = dataset.project(view, POINTS)
            np.testing.assert_allclose(projected, pixels, atol=1e-9)
            np.testing.assert_allclose(projected_depth, depth, atol=1e-12)
            stored = np.asarray(Image.open(tmp_path / "images" / _name(index)), np.float32) / 255
            np.testing.assert_allclose(dataset.images[view, ..., :3], stored, atol=1e-6)
        near_far = [[0.5 + i, 4.0 + i] for i in _order()]
        np.testing.assert_allclose(dataset.metadata["near_far"], near_far)
        np.testing.assert_array_equal(dataset.test_indices, [0, 8])
        assert set(dataset.camera_model) == {"PINHOLE"} and dataset.sparse_points is None


def test_downscale_box_filters_or_reads_images_n(tmp_path):
    _write(tmp_path)
    halved = load_dataset(tmp_path, downscale=2)  # 20x15 -> 10x7, the last row cut
    assert (halved.width, halved.height, halved.downscale) == (10, 7, 2)
    for view, index in enumerate(_order()):
        pixels, _ = _pixels(index, WIDTH / STATED_W / 2)
        np.testing.assert_allclose(halved.project(view, POINTS)[0], pixels, atol=1e-9)
    (tmp_path / "images_2").mkdir()
    for index in range(COUNT):  # LLFF's copies: other names, another size (rounded up)
        grey = np.full((8, 10, 3), 10 * index, np.uint8)
        Image.fromarray(grey).save(tmp_path / "images_2" / f"image{index:03d}.png")
    copies = load_dataset(tmp_path, downscale=2)
    assert (copies.width, copies.height) == (10, 8)
    np.testing.assert_allclose(copies.images[3, 0, 0, 0], 30 / 255, atol=1e-6)
    np.testing.assert_allclose(copies.fx, FOCAL * 10 / STATED_W)
    np.testing.assert_allclose(copies.cy, 4.0)


def test_bad_poses_files_are_one_line_errors_and_exit_2(tmp_path, capsys):
    from nerfreach.cli import main

    source = _write(tmp_path / "a", count=COUNT - 1)
    assert main(["train", str(tmp_path / "a"), "--out", str(tmp_path / "model")]) == 2
    error = capsys.readouterr().err.strip()
    assert "\n" not in error and str(source) in error, error
    assert f"{COUNT - 1} pose rows but {COUNT} images" in error

    source = _write(tmp_path / "b")
    np.save(source, np.zeros((COUNT, 15)))
    with pytest.raises(NerfreachError, match=r"shape \(10, 15\), expected \(N, 17\)"):
        load_dataset(source)
    source = _write(tmp_path / "c")
    rows = np.load(source)
    rows[:, 9] = 20.0  # hwf's width (row-major [1, 4]): 20x30 stated, 20x15 on disk
    np.save(source, rows)
    with pytest.raises(NerfreachError, match="another aspect ratio"):
        load_dataset(source)
    source = _write(tmp_path / "d")
    rows = np.load(source)
    rows[2, :3] *= 2.0  # a stretched rotation
    np.save(source, rows)
    with pytest.raises(NerfreachError, match="row 2 is not a rigid pose"):
        load_dataset(source)
