"""COLMAP model folders: poses, lens models and sparse points against independent projections."""

from pathlib import Path

import numpy as np
import pycolmap
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.dataset import load_dataset

WIDTH, HEIGHT = 16, 12
rng = np.random.default_rng(3)
POINTS = rng.uniform(-0.4, 0.4, (30, 3))
ERRORS = rng.uniform(0.1, 2.0, len(POINTS))

CAMERAS = [  # (COLMAP model, params): one camera per image
    ("SIMPLE_PINHOLE", [14.0, 8.0, 6.0]),
    ("PINHOLE", [14.0, 15.0, 7.5, 6.5]),
    ("SIMPLE_RADIAL", [13.0, 8.2, 5.9, -0.08]),
    ("RADIAL", [13.5, 7.9, 6.1, -0.05, 0.02]),
    ("OPENCV", [14.0, 14.5, 8.0, 6.0, -0.1, 0.03, 0.002, -0.001]),
    ("OPENCV_FISHEYE", [12.0, 12.5, 8.0, 6.0, 0.05, -0.01, 0.003, -0.001]),
    ("FULL_OPENCV", [14.0, 14.0, 8.0, 6.0, -0.1, 0.02, 0.001, 0.001, 0.01, 0.02, 0.003, 0.001]),
    ("PINHOLE", [15.0, 15.0, 8.0, 6.0]),
    ("SIMPLE_RADIAL", [14.0, 8.0, 6.0, 0.04]),
]


def _world_to_camera(index: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV-axes world-to-camera (R, t) of a camera on a ring, looking at the origin."""
    angle = 0.7 * index
    eye = np.array([3.0 * np.cos(angle), 3.0 * np.sin(angle), 0.3 * (index % 3) - 0.3])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    return rotation, -rotation @ eye


def _name(index: int) -> str:
    return f"view_{(7 * index) % len(CAMERAS):02d}.png"  # file names not in id order


def _write_text_model(folder: Path, cameras=CAMERAS, images_dir: Path | None = None) -> Path:
    """A COLMAP text model and its photos; returns the model folder."""
    model = folder / "sparse" / "0"
    model.mkdir(parents=True)
    images_dir = folder / "images" if images_dir is None else images_dir
    images_dir.mkdir(parents=True, exist_ok=True)
    camera_lines, image_lines = ["# cameras"], ["# images"]
    for index, (name, params) in enumerate(cameras):
        camera_lines.append(f"{index + 1} {name} {WIDTH} {HEIGHT} {' '.join(map(str, params))}")
        rotation, translation = _world_to_camera(index)
        qx, qy, qz, qw = Rotation.from_matrix(rotation).as_quat()
        image_lines += [
            f"{index + 1} {qw} {qx} {qy} {qz} {' '.join(map(str, translation))} {index + 1} "
            f"{_name(index)}",
            "",
        ]
        pixels = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
        Image.fromarray(pixels).save(images_dir / _name(index))
    point_lines = ["# points"] + [
        f"{i + 1} {x} {y} {z} 128 128 128 {error}"
        for i, ((x, y, z), error) in enumerate(zip(POINTS, ERRORS, strict=True))
    ]
    (model / "cameras.txt").write_text("\n".join(camera_lines) + "\n")
    (model / "images.txt").write_text("\n".join(image_lines) + "\n")
    (model / "points3D.txt").write_text("\n".join(point_lines) + "\n")
    return model


def _reference_pixels(index: int, cameras=CAMERAS) -> tuple[np.ndarray, np.ndarray]:
    """The points' pixels and depths in camera ``index``: the pinhole formula, or COLMAP's
    own projection (pycolmap) for the distorted models."""
    rotation, translation = _world_to_camera(index)
    in_camera = POINTS @ rotation.T + translation
    name, params = cameras[index]
    if name == "PINHOLE":
        fx, fy, cx, cy = params
        pixels = np.stack(
            [
                fx * in_camera[:, 0] / in_camera[:, 2] + cx,
                fy * in_camera[:, 1] / in_camera[:, 2] + cy,
            ],
            axis=-1,
        )
    else:
        camera = pycolmap.Camera(model=name, width=WIDTH, height=HEIGHT, params=params)
        pixels = camera.img_from_cam(in_camera)
    return pixels, in_camera[:, 2]


def _order() -> list[int]:
    """Camera indices in the order of their images' sorted names."""
    return sorted(range(len(CAMERAS)), key=_name)


def test_text_model_projects_like_colmap_for_every_lens_model(tmp_path):
    _write_text_model(tmp_path)
    dataset = load_dataset(tmp_path)
    assert dataset.num_views == len(CAMERAS) and (dataset.width, dataset.height) == (16, 12)
    for view, index in enumerate(_order()):
        pixels, depth = _reference_pixels(index)
        projected, projected_depth = dataset.project(view, POINTS)
        np.testing.assert_allclose(projected, pixels, atol=1e-7)
        np.testing.assert_allclose(projected_depth, depth, atol=1e-9)
        stored = np.asarray(Image.open(tmp_path / "images" / _name(index)), np.float32) / 255
        np.testing.assert_allclose(dataset.images[view, ..., :3], stored, atol=1e-6)
    assert set(dataset.camera_model) == {"PINHOLE", "OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV"}
    np.testing.assert_array_equal(dataset.test_indices, [0, 8])
    assert not dataset.has_alpha and dataset.depths is None
    np.testing.assert_allclose(dataset.sparse_points, POINTS, atol=1e-12)
    np.testing.assert_allclose(dataset.sparse_errors, ERRORS, atol=1e-12)
    # The camera centre (OpenGL pose) is COLMAP's -R^T t; the camera looks along its -z.
    rotation, translation = _world_to_camera(_order()[0])
    np.testing.assert_allclose(
        dataset.camera_to_world[0, :3, 3], -rotation.T @ translation, atol=1e-12
    )
    np.testing.assert_allclose(-dataset.camera_to_world[0, :3, 2], rotation[2], atol=1e-12)


def test_binary_model_nerfstudio_layout_model_path_and_downscale(tmp_path):
    text = _write_text_model(tmp_path / "text")
    binary = tmp_path / "capture" / "colmap" / "sparse" / "0"
    binary.mkdir(parents=True)
    pycolmap.Reconstruction(text).write_binary(binary)
    (tmp_path / "capture" / "images").symlink_to(tmp_path / "text" / "images")
    reference = load_dataset(text)  # the model folder itself
    for path in (tmp_path / "capture", binary, binary / "images.bin"):
        dataset = load_dataset(path)
        np.testing.assert_allclose(dataset.camera_to_world, reference.camera_to_world, atol=1e-12)
        np.testing.assert_allclose(dataset.distortion, reference.distortion)
        np.testing.assert_allclose(dataset.sparse_points, POINTS, atol=1e-12)
    halved = load_dataset(binary, downscale=2)
    assert (halved.width, halved.height, halved.downscale) == (8, 6, 2)
    np.testing.assert_allclose(halved.fx, reference.fx / 2)
    np.testing.assert_allclose(halved.cy, reference.cy / 2)
    capped = load_dataset(binary, downscale=None, max_image_side=5)
    assert capped.downscale == 4 and (capped.full_width, capped.full_height) == (16, 12)


def _cli_error(path: Path, tmp_path: Path, capsys) -> str:
    from nerfreach.cli import main

    assert main(["train", str(path), "--out", str(tmp_path / "model")]) == 2
    error = capsys.readouterr().err.strip()
    assert "\n" not in error and "Traceback" not in error, error
    return error


def test_bad_models_are_one_line_errors_and_exit_2(tmp_path, capsys):
    model = _write_text_model(tmp_path / "a")
    (model / "images.txt").unlink()
    error = _cli_error(tmp_path / "a", tmp_path, capsys)
    assert str(model) in error and "images.bin (or images.txt) is missing" in error

    cameras = [("FOV", [14.0, 14.0, 8.0, 6.0, 0.9])] + CAMERAS[1:]
    model = _write_text_model(tmp_path / "b", cameras)
    error = _cli_error(tmp_path / "b", tmp_path, capsys)
    assert str(model / "cameras.txt") in error and "FOV is not supported" in error

    _write_text_model(tmp_path / "c")
    (tmp_path / "c" / "images" / _name(4)).unlink()
    error = _cli_error(tmp_path / "c", tmp_path, capsys)
    assert str(tmp_path / "c" / "images" / _name(4)) in error and "does not exist" in error

    model = _write_text_model(tmp_path / "d")
    lines = (model / "cameras.txt").read_text().splitlines()
    lines[2] = lines[2].replace(f"{WIDTH} {HEIGHT}", f"{WIDTH + 2} {HEIGHT}")
    (model / "cameras.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(NerfreachError, match=r"different image sizes \(16x12, 18x12\)"):
        load_dataset(model)

    (tmp_path / "e" / "sparse" / "0").mkdir(parents=True)
    (tmp_path / "e" / "sparse" / "0" / "cameras.txt").write_text("# none\n")
    error = _cli_error(tmp_path / "e", tmp_path, capsys)
    assert "images.bin (or images.txt) is missing" in error
    with pytest.raises(NerfreachError, match="poses_bounds.npy"):
        load_dataset(tmp_path / "a" / "images")  # a folder of no known format
