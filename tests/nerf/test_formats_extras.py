"""transforms.json extras: instant-ngp's scene keys, nerfstudio's sparse_pc.ply, poses' model."""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.nerf.capture.views import look_at
from nerfreach.nerf.data.dataset import load_dataset
from nerfreach.nerf.data.formats.extras import ngp_scene_box

rng = np.random.default_rng(7)
POINTS = rng.uniform(-1.0, 1.0, (12, 3))


def _transforms(folder: Path, **top) -> Path:
    """A two-frame transforms.json with ``top``'s keys at the top level."""
    (folder / "images").mkdir(parents=True)
    frames = []
    for index in range(2):
        pixels = rng.integers(0, 256, (4, 6, 3), dtype=np.uint8)
        Image.fromarray(pixels).save(folder / "images" / f"{index}.png")
        pose = look_at(np.array([2.0, 0.5 * index, 0.4]), np.zeros(3))
        frames.append({"file_path": f"images/{index}.png", "transform_matrix": pose.tolist()})
    meta = {"fl_x": 5.0, "fl_y": 5.0, "cx": 3.0, "cy": 2.0, "w": 6, "h": 4, **top}
    (folder / "transforms.json").write_text(json.dumps({**meta, "frames": frames}))
    return folder / "transforms.json"


def _ngp_position(point: np.ndarray, scale: float, offset) -> np.ndarray:
    """instant-ngp's nerf_matrix_to_ngp on a position: scale, offset, then rows x, y, z <-
    y, z, x."""
    shifted = np.asarray(point) * scale + np.asarray(offset)
    return shifted[..., [1, 2, 0]]


def test_instant_ngp_keys_are_recorded_and_the_poses_kept(tmp_path):
    path = _transforms(tmp_path, aabb_scale=16, scale=0.5, offset=[0.3, 0.6, 0.5])
    dataset = load_dataset(path)
    file_poses = [frame["transform_matrix"] for frame in json.loads(path.read_text())["frames"]]
    np.testing.assert_array_equal(dataset.camera_to_world, file_poses)
    assert dataset.metadata == {"aabb_scale": 16.0, "scale": 0.5, "offset": [0.3, 0.6, 0.5]}
    assert dataset.sparse_points is None
    # The box's corners land on instant-ngp's cube of side aabb_scale around (0.5, 0.5, 0.5).
    for metadata, scale, offset in (
        (dataset.metadata, 0.5, [0.3, 0.6, 0.5]),
        ({"aabb_scale": 4.0}, 0.33, [0.5, 0.5, 0.5]),
    ):
        centre, half = ngp_scene_box(metadata)
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
        corners = _ngp_position(centre + half * signs, scale, offset)
        side = metadata["aabb_scale"]
        np.testing.assert_allclose(np.abs(corners - 0.5), side / 2, atol=1e-12)
    assert ngp_scene_box({}) is None
    for bad, match in (
        ({"offset": [0.5, 0.5]}, "offset must be a list of 3 numbers"),
        ({"aabb_scale": 0}, "aabb_scale must be positive"),
    ):
        with pytest.raises(NerfreachError, match=match):
            load_dataset(_transforms(tmp_path / str(len(match)), **bad))


def test_ply_file_path_gives_the_sparse_points(tmp_path):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(POINTS)}"]
    lines += [f"property float {axis}" for axis in "xyz"]
    lines += [f"property uchar {colour}" for colour in ("red", "green", "blue")]
    lines += ["end_header"] + [f"{x} {y} {z} 10 20 30" for x, y, z in POINTS]
    (tmp_path / "sparse_pc.ply").write_text("\n".join(lines) + "\n")
    dataset = load_dataset(_transforms(tmp_path, ply_file_path="sparse_pc.ply"))
    np.testing.assert_allclose(dataset.sparse_points, POINTS, atol=1e-6)  # stored as float32
    assert dataset.sparse_errors is None
    with pytest.raises(NerfreachError, match=r"ply_file_path names .*missing.ply, which does not"):
        load_dataset(_transforms(tmp_path / "b", ply_file_path="missing.ply"))


def test_a_dataset_written_by_poses_reads_its_colmap_points(tmp_path):
    path = _transforms(tmp_path, colmap={"registered": 2})
    model = tmp_path / "colmap" / "sparse" / "0"
    model.mkdir(parents=True)
    (model / "cameras.txt").write_text("1 PINHOLE 6 4 5 5 3 2\n")
    (model / "images.txt").write_text("1 1 0 0 0 0 0 2 1 0.png\n\n")
    points = [f"{i + 1} {x} {y} {z} 0 0 0 {0.1 * i}" for i, (x, y, z) in enumerate(POINTS)]
    (model / "points3D.txt").write_text("\n".join(points) + "\n")
    dataset = load_dataset(path)
    np.testing.assert_allclose(dataset.sparse_points, POINTS, atol=1e-12)
    np.testing.assert_allclose(dataset.sparse_errors, 0.1 * np.arange(len(POINTS)), atol=1e-12)
    path.write_text(path.read_text().replace('"colmap"', '"other"'))
    assert load_dataset(path).sparse_points is None  # a model of unknown frame is not read
