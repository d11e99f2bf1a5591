"""Dataset reading (nerfstudio and Blender formats), writing, and every bad input."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.nerf.capture.views import look_at
from nerfreach.nerf.data.dataset import (
    CameraDataset,
    encode_depth_millimetres,
    load_dataset,
    write_nerfstudio_dataset,
)

rng = np.random.default_rng(0)


def _pose(index: int) -> list:
    angle = 0.7 * index
    return look_at(np.array([2 * math.cos(angle), 2 * math.sin(angle), 0.5]), np.zeros(3)).tolist()


def _save(path: Path, array: np.ndarray) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)
    return path.name


def _rgba(width=6, height=4) -> np.ndarray:
    return rng.integers(0, 256, (height, width, 4), dtype=np.uint8)


def _nerfstudio(folder: Path, count=3, width=6, height=4, **top) -> dict:
    frames = []
    for index in range(count):
        _save(folder / "images" / f"f{index}.png", _rgba(width, height))
        frames.append({"file_path": f"images/f{index}.png", "transform_matrix": _pose(index)})
    meta = {"fl_x": 5.0, "fl_y": 6.0, "cx": 3.0, "cy": 2.0, "w": width, "h": height, **top}
    meta["frames"] = frames
    return meta


def _write(folder: Path, meta: dict, name="transforms.json") -> Path:
    path = folder / name
    path.write_text(json.dumps(meta))
    return path


def _error(path, match) -> str:
    with pytest.raises(NerfreachError, match=match) as error:
        load_dataset(path)
    assert "\n" not in str(error.value)
    return str(error.value)


def test_nerfstudio_top_level_intrinsics_rgba_and_default_split(tmp_path):
    meta = _nerfstudio(tmp_path, count=10)
    _write(tmp_path, meta)
    dataset = load_dataset(tmp_path)
    assert isinstance(dataset, CameraDataset)
    assert dataset.images.shape == (10, 4, 6, 4) and dataset.images.dtype == np.float32
    stored = np.asarray(Image.open(tmp_path / "images/f2.png")).astype(np.float32) / 255
    np.testing.assert_allclose(dataset.images[2], stored, atol=1e-7)
    np.testing.assert_array_equal(dataset.fx, 5.0)
    np.testing.assert_array_equal(dataset.fy, 6.0)
    np.testing.assert_array_equal(dataset.cx, 3.0)
    np.testing.assert_array_equal(dataset.cy, 2.0)
    assert (dataset.width, dataset.height) == (6, 4)
    np.testing.assert_allclose(dataset.camera_to_world[4], meta["frames"][4]["transform_matrix"])
    assert dataset.camera_to_world.dtype == np.float64
    assert dataset.depths is None
    np.testing.assert_array_equal(dataset.test_indices, [0, 8])
    np.testing.assert_array_equal(dataset.train_indices, [1, 2, 3, 4, 5, 6, 7, 9])
    assert dataset.source == tmp_path / "transforms.json"
    # The file path works as well as the folder.
    assert load_dataset(tmp_path / "transforms.json").num_views == 10


def test_nerfstudio_per_frame_intrinsics_rgb_masks_depth_and_splits(tmp_path):
    meta = _nerfstudio(tmp_path, count=3, depth_unit_scale_factor=0.01)
    for key in ("fl_x", "fl_y", "cx", "cy"):
        del meta[key]
    for index, frame in enumerate(meta["frames"]):
        frame.update(fl_x=4.0 + index, fl_y=4.5 + index, cx=2.5, cy=1.5 + index)
    # Frame 0: an RGB image (alpha 1), a mask; frame 1: a 16-bit PNG depth; frame 2: .npy.
    _save(tmp_path / "images/f0.png", _rgba()[..., :3].copy())
    mask = np.zeros((4, 6), np.uint8)
    mask[:, :3] = 255
    _save(tmp_path / "masks/m0.png", mask)
    meta["frames"][0]["mask_path"] = "masks/m0.png"
    depth_png = rng.integers(0, 5000, (4, 6)).astype(np.uint16)
    _save(tmp_path / "depth/d1.png", depth_png)
    meta["frames"][1]["depth_file_path"] = "depth/d1.png"
    depth_npy = rng.uniform(0, 300, (4, 6))
    np.save(tmp_path / "depth/d2.npy", depth_npy)
    meta["frames"][2]["depth_file_path"] = "depth/d2.npy"
    # 3x4 matrices are accepted (the last row implied).
    meta["frames"][2]["transform_matrix"] = meta["frames"][2]["transform_matrix"][:3]
    meta["train_filenames"] = ["images/f0.png", "./images/f2.png"]
    meta["val_filenames"] = ["images/f1.png"]
    _write(tmp_path, meta)
    dataset = load_dataset(tmp_path)
    np.testing.assert_array_equal(dataset.fx, [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(dataset.fy, [4.5, 5.5, 6.5])
    np.testing.assert_array_equal(dataset.cy, [1.5, 2.5, 3.5])
    np.testing.assert_array_equal(dataset.images[0, :, :3, 3], 1.0)
    np.testing.assert_array_equal(dataset.images[0, :, 3:, 3], 0.0)
    np.testing.assert_allclose(dataset.depths[1], depth_png * 0.01, rtol=1e-6)
    np.testing.assert_allclose(dataset.depths[2], depth_npy * 0.01, rtol=1e-6)
    np.testing.assert_array_equal(dataset.depths[0], 0.0)  # no depth for this frame: unknown
    np.testing.assert_array_equal(dataset.train_indices, [0, 2])
    np.testing.assert_array_equal(dataset.test_indices, [1])  # val stands in for test
    np.testing.assert_allclose(dataset.camera_to_world[2, 3], [0, 0, 0, 1])


def test_instant_ngp_style_field_of_view_and_default_principal_point(tmp_path):
    meta = _nerfstudio(tmp_path, count=2, camera_angle_x=1.0)
    for key in ("fl_x", "fl_y", "cx", "cy", "w", "h"):
        del meta[key]
    _write(tmp_path, meta)
    dataset = load_dataset(tmp_path)
    np.testing.assert_allclose(dataset.fx, 3.0 / math.tan(0.5))
    np.testing.assert_allclose(dataset.fy, dataset.fx)
    np.testing.assert_array_equal(dataset.cx, 3.0)
    np.testing.assert_array_equal(dataset.cy, 2.0)


def _blender(folder: Path, width=8, height=6, angle=0.8) -> None:
    for split, count in (("train", 3), ("val", 1), ("test", 2)):
        frames = []
        for index in range(count):
            _save(folder / split / f"r_{index}.png", _rgba(width, height))
            frames.append(
                {
                    "file_path": f"./{split}/r_{index}",
                    "rotation": 0.01,
                    "transform_matrix": _pose(index),
                }
            )
        _write(folder, {"camera_angle_x": angle, "frames": frames}, f"transforms_{split}.json")


def test_blender_synthetic_dataset(tmp_path):
    _blender(tmp_path)
    dataset = load_dataset(tmp_path)
    assert dataset.num_views == 5  # train + test (val only on request)
    np.testing.assert_array_equal(dataset.train_indices, [0, 1, 2])
    np.testing.assert_array_equal(dataset.test_indices, [3, 4])
    np.testing.assert_allclose(dataset.fx, 4.0 / math.tan(0.4))
    np.testing.assert_allclose(dataset.fy, dataset.fx)
    np.testing.assert_array_equal(dataset.cx, 4.0)
    np.testing.assert_array_equal(dataset.cy, 3.0)
    stored = np.asarray(Image.open(tmp_path / "test/r_1.png")).astype(np.float32) / 255
    np.testing.assert_allclose(dataset.images[4], stored, atol=1e-7)  # alpha kept
    assert dataset.depths is None and dataset.ground_truth_mesh is None
    assert load_dataset(tmp_path / "transforms_test.json").num_views == 5
    assert load_dataset(tmp_path, include_val=True).num_views == 6


def test_downscale_halves_intrinsics_and_averages_pixels(tmp_path):
    _blender(tmp_path)
    full = load_dataset(tmp_path)
    half = load_dataset(tmp_path, downscale=2)
    assert (half.width, half.height) == (4, 3)
    np.testing.assert_allclose(half.fx, full.fx / 2)
    np.testing.assert_allclose(half.cx, full.cx / 2)
    np.testing.assert_allclose(
        half.images[..., 3], full.images[..., 3].reshape(5, 3, 2, 4, 2).mean(axis=(2, 4)), rtol=1e-6
    )
    premultiplied = (full.images[..., :3] * full.images[..., 3:]).reshape(5, 3, 2, 4, 2, 3)
    np.testing.assert_allclose(
        half.images[..., :3] * half.images[..., 3:], premultiplied.mean(axis=(2, 4)), atol=1e-6
    )


def test_write_then_read_round_trip(tmp_path):
    count, height, width = 4, 5, 7
    images = rng.integers(0, 256, (count, height, width, 4)).astype(np.float32) / 255
    depths = np.round(rng.uniform(0.5, 3.0, (count, height, width)), 3).astype(np.float32)
    depths[:, 0, 0] = 0.0
    mesh = tmp_path / "mesh.obj"
    mesh.write_text("mtllib mesh.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "mesh.mtl").write_text("newmtl a\nKd 1 0 0\n")
    dataset = CameraDataset(
        images=images,
        depths=depths,
        camera_to_world=np.stack([np.array(_pose(i)) for i in range(count)]),
        fx=np.full(count, 9.0),
        fy=np.full(count, 9.5),
        cx=np.array([3.5, 3.5, 3.6, 3.5]),
        cy=np.full(count, 2.5),
        width=width,
        height=height,
        train_indices=np.array([0, 2, 3]),
        test_indices=np.array([1]),
        ground_truth_mesh=mesh,
        source=tmp_path,
    )
    transforms = write_nerfstudio_dataset(dataset, tmp_path / "out")
    meta = json.loads(transforms.read_text())
    assert "cx" in meta["frames"][0]  # intrinsics differ between frames: written per frame
    assert meta["test_filenames"] == ["images/frame_00001.png"]
    again = load_dataset(transforms)
    np.testing.assert_allclose(again.images, images, atol=1e-7)
    np.testing.assert_allclose(again.depths, depths, atol=6e-4)
    np.testing.assert_allclose(again.camera_to_world, dataset.camera_to_world)
    np.testing.assert_allclose(again.cx, dataset.cx)
    np.testing.assert_array_equal(again.train_indices, [0, 2, 3])
    np.testing.assert_array_equal(again.test_indices, [1])
    assert again.ground_truth_mesh.read_text().startswith("mtllib ground_truth.mtl")
    assert (again.ground_truth_mesh.parent / "ground_truth.mtl").is_file()


def test_depth_encoding():
    encoded = encode_depth_millimetres(np.array([[0.0, 1.2344, np.inf], [-1.0, 70.0, np.nan]]))
    np.testing.assert_array_equal(encoded, [[0, 1234, 0], [0, 0, 0]])
    assert encoded.dtype == np.uint16


def test_missing_transforms_and_bad_json(tmp_path):
    _error(tmp_path, "no transforms.json")
    _error(tmp_path / "nowhere", "does not exist")
    (tmp_path / "transforms.json").write_text("{not json")
    _error(tmp_path, "not readable JSON")
    _write(tmp_path, {"frames": []})
    _error(tmp_path, "'frames' is missing or empty")
    _write(tmp_path, {"frames": [{"transform_matrix": _pose(0)}]})
    _error(tmp_path, r"frames\[0\].file_path is missing")


def test_missing_and_unreadable_images(tmp_path):
    meta = _nerfstudio(tmp_path)
    (tmp_path / "images/f1.png").unlink()
    _write(tmp_path, meta)
    message = _error(tmp_path, r"frames\[1\].file_path")
    assert "f1.png" in message and "transforms.json" in message
    (tmp_path / "images/f1.png").write_bytes(b"not a png")
    _error(tmp_path, "unreadable")
    _blender(tmp_path / "blender")
    (tmp_path / "blender/test/r_1.png").unlink()
    message = _error(tmp_path / "blender", r"transforms_test.json: frames\[1\].file_path")
    assert "r_1.png" in message


def test_mismatched_sizes(tmp_path):
    meta = _nerfstudio(tmp_path)
    _save(tmp_path / "images/f2.png", _rgba(5, 4))
    _write(tmp_path, meta)
    message = _error(tmp_path, "mismatched")
    assert "frames[2]" in message
    meta = _nerfstudio(tmp_path, w=8)
    _write(tmp_path, meta)
    _error(tmp_path, "mismatched")
    meta = _nerfstudio(tmp_path)
    _save(tmp_path / "depth/d.png", np.zeros((3, 6), np.uint16))
    meta["frames"][0]["depth_file_path"] = "depth/d.png"
    _write(tmp_path, meta)
    _error(tmp_path, r"frames\[0\] depth")
    meta = _nerfstudio(tmp_path)
    _save(tmp_path / "m.png", np.zeros((4, 7), np.uint8))
    meta["frames"][1]["mask_path"] = "m.png"
    _write(tmp_path, meta)
    _error(tmp_path, r"frames\[1\] mask")


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda m: m.__setitem__(0, [math.nan, 0, 0, 0]), "non-finite"),
        (lambda m: m.__setitem__(1, [0, math.inf, 0, 0]), "non-finite"),
        (lambda m: m.__setitem__(0, [2 * v for v in m[0]]), "not a rigid pose"),  # scaled
        (lambda m: m.__setitem__(0, [-v for v in m[0]]), "not a rigid pose"),  # reflection
        (lambda m: m.__setitem__(3, [0, 0, 1, 1]), "last row"),
        (lambda m: m.pop(), None),  # 3x4 is fine
        (lambda m: m.append([0, 0, 0, 1]), "shape"),
    ],
)
def test_bad_poses(tmp_path, change, match):
    meta = _nerfstudio(tmp_path)
    change(meta["frames"][1]["transform_matrix"])
    _write(tmp_path, meta)
    if match is None:
        assert load_dataset(tmp_path).num_views == 3
    else:
        message = _error(tmp_path, match)
        assert "frames[1].transform_matrix" in message


def test_missing_intrinsics_and_bad_values(tmp_path):
    meta = _nerfstudio(tmp_path)
    del meta["fl_x"], meta["fl_y"]
    _write(tmp_path, meta)
    _error(tmp_path, "no intrinsics")
    meta = _nerfstudio(tmp_path, fl_x="five")
    _write(tmp_path, meta)
    _error(tmp_path, "fl_x must be a finite number")
    meta = _nerfstudio(tmp_path, camera_model="EQUIRECTANGULAR")
    _write(tmp_path, meta)
    message = _error(tmp_path, "camera_model 'EQUIRECTANGULAR' is not supported")
    assert "transforms.json" in message and "OPENCV_FISHEYE" in message
    meta = _nerfstudio(tmp_path)
    meta["frames"][2]["camera_model"] = "KANNALA"
    _write(tmp_path, meta)
    _error(tmp_path, r"frames\[2\].camera_model 'KANNALA'")
    _blender(tmp_path / "blender")
    blender_meta = json.loads((tmp_path / "blender/transforms_train.json").read_text())
    del blender_meta["camera_angle_x"]
    _write(tmp_path / "blender", blender_meta, "transforms_train.json")
    _error(tmp_path / "blender", "camera_angle_x")


def test_bad_split_keys(tmp_path):
    meta = _nerfstudio(tmp_path, train_filenames=["images/f0.png", "images/zzz.png"])
    _write(tmp_path, meta)
    _error(tmp_path, "train_filenames names 'images/zzz.png'")
    meta = _nerfstudio(tmp_path, test_filenames="images/f0.png")
    _write(tmp_path, meta)
    _error(tmp_path, "test_filenames must be a list")


def test_lens_models_top_level_and_per_frame(tmp_path):
    meta = _nerfstudio(tmp_path, k1=0.1, k2=-0.02, p1=0.001, p2=0.002)  # OPENCV by default
    meta["frames"][1].update(camera_model="OPENCV_FISHEYE", k1=0.05, k3=0.01, p1=0.0, p2=0.0)
    meta["frames"][2].update(camera_model="PINHOLE", k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    _write(tmp_path, meta)
    dataset = load_dataset(tmp_path)
    assert list(dataset.camera_model) == ["OPENCV", "OPENCV_FISHEYE", "PINHOLE"]
    # Columns k1 k2 k3 k4 k5 k6 p1 p2; the fisheye frame inherits k2 from the top level.
    np.testing.assert_allclose(dataset.distortion[0], [0.1, -0.02, 0, 0, 0, 0, 0.001, 0.002])
    np.testing.assert_allclose(dataset.distortion[1], [0.05, -0.02, 0.01, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(dataset.distortion[2], 0.0)
    assert list(dataset.is_distorted) == [True, True, False]
    # nerfstudio's distortion_params list (k1 k2 k3 k4 p1 p2).
    meta = _nerfstudio(tmp_path, distortion_params=[0.1, 0.0, 0.0, 0.0, 0.003, 0.0])
    _write(tmp_path, meta)
    np.testing.assert_allclose(load_dataset(tmp_path).distortion[0, [0, 6]], [0.1, 0.003])


def test_misplaced_or_wrong_length_distortion_is_an_error(tmp_path):
    meta = _nerfstudio(tmp_path, camera_model="OPENCV_FISHEYE", p1=0.01)
    _write(tmp_path, meta)
    message = _error(tmp_path, "p1 = 0.01 is not a coefficient of camera_model OPENCV_FISHEYE")
    assert "transforms.json" in message
    meta = _nerfstudio(tmp_path, k5=0.2)
    _write(tmp_path, meta)
    _error(tmp_path, "k5 = 0.2 is not a coefficient of camera_model OPENCV")
    meta = _nerfstudio(tmp_path, distortion_params=[0.1, 0.0, 0.0, 0.0])
    _write(tmp_path, meta)
    _error(tmp_path, "distortion_params must be a list of 6 numbers")
    meta = _nerfstudio(tmp_path)
    meta["frames"][1]["k2"] = "big"
    _write(tmp_path, meta)
    _error(tmp_path, r"frames\[1\].k2 must be a finite number")


def test_bad_downscale(tmp_path):
    meta = _nerfstudio(tmp_path)
    _write(tmp_path, meta)
    for bad in (0, -2, 1.5, True):
        with pytest.raises(NerfreachError, match="downscale must be a positive integer"):
            load_dataset(tmp_path, downscale=bad)
    with pytest.raises(NerfreachError, match="downscale 8 leaves no pixels of 6x4"):
        load_dataset(tmp_path, downscale=8)
    with pytest.raises(NerfreachError, match="images_2") as caught:
        load_dataset(tmp_path, downscale=2, prescaled=True)
    assert "does not exist" in str(caught.value) and "\n" not in str(caught.value)


def test_downscale_reads_images_n_folders_and_resamples_otherwise(tmp_path):
    meta = _nerfstudio(tmp_path, count=3, width=8, height=6)
    _write(tmp_path, meta)
    full = load_dataset(tmp_path)
    # No images_2 folder: a box filter of the full images; intrinsics follow.
    half = load_dataset(tmp_path, downscale=2)
    assert (half.width, half.height, half.downscale) == (4, 3, 2)
    assert (half.full_width, half.full_height) == (8, 6)
    np.testing.assert_allclose(half.fx, full.fx / 2)
    np.testing.assert_allclose(half.cy, full.cy / 2)
    np.testing.assert_allclose(
        half.images[..., 3], full.images[..., 3].reshape(3, 3, 2, 4, 2).mean(axis=(2, 4)), atol=1e-6
    )
    # nerfstudio's images_2 folder is read where it exists (here: a plain grey image).
    grey = np.full((3, 4, 3), 77, np.uint8)
    for index in range(3):
        _save(tmp_path / "images_2" / f"f{index}.png", grey)
    prescaled = load_dataset(tmp_path, downscale=2)
    np.testing.assert_allclose(prescaled.images[..., :3], 77 / 255, atol=1e-7)
    np.testing.assert_allclose(prescaled.fx, full.fx / 2)
    assert load_dataset(tmp_path, downscale=2, prescaled=True).width == 4
    # ... and ignored when resampling is asked for.
    resampled = load_dataset(tmp_path, downscale=2, prescaled=False)
    np.testing.assert_allclose(resampled.images, half.images)
    # A copy of the wrong size is an error naming it.
    _save(tmp_path / "images_2" / "f1.png", np.zeros((2, 2, 3), np.uint8))
    message = _error_of(lambda: load_dataset(tmp_path, downscale=2), "images_2/f1.png")
    assert "expected about 4x3" in message


def _error_of(call, match) -> str:
    with pytest.raises(NerfreachError, match=match) as error:
        call()
    assert "\n" not in str(error.value)
    return str(error.value)


def test_a_cap_on_the_longest_side_picks_the_factor(tmp_path):
    meta = _nerfstudio(tmp_path, count=2, width=40, height=30)
    _write(tmp_path, meta)
    capped = load_dataset(tmp_path, downscale=None, max_image_side=16)
    assert capped.downscale == 3 and (capped.width, capped.height) == (13, 10)
    assert capped.resolution_note == "resolution 13x10 (downscale 3 of 40x30)"
    assert load_dataset(tmp_path, downscale=None, max_image_side=40).downscale == 1
    assert load_dataset(tmp_path, downscale=None).downscale == 1  # no cap
    _blender(tmp_path / "blender", width=8, height=6)
    assert load_dataset(tmp_path / "blender", downscale=None, max_image_side=4).downscale == 2


def test_cli_train_resolution_line_and_bad_downscale(tmp_path, monkeypatch, capsys):
    from nerfreach import cli
    from nerfreach.nerf.training import loop as trainer

    seen = {}
    monkeypatch.setattr(
        trainer, "train_model", lambda data, out, **kw: seen.update(data=data) or {}
    )
    meta = _nerfstudio(tmp_path, count=2, width=40, height=30)
    _write(tmp_path, meta)
    base = ["train", str(tmp_path), "--out", str(tmp_path / "model")]
    assert cli.main([*base, "--max-image-side", "16"]) == 0
    assert seen["data"].downscale == 3
    out = capsys.readouterr().out
    assert "training resolution: resolution 13x10 (downscale 3 of 40x30)" in out
    assert "capped at 16 px" in out
    assert cli.main([*base, "--downscale", "2"]) == 0
    assert seen["data"].width == 20 and "--downscale 2" in capsys.readouterr().out
    for bad, match in (
        (["--downscale", "0"], "--downscale must be a positive integer, got 0"),
        (["--downscale", "4", "--prescaled"], "images_4"),
        (["--downscale", "64"], "downscale 64 leaves no pixels"),
    ):
        assert cli.main([*base, *bad]) == 2
        error = capsys.readouterr().err.strip()
        assert match in error and "\n" not in error, error
    (tmp_path / "images" / "f1.png").unlink()  # a listed frame is missing
    assert cli.main(base) == 2
    assert "frames[1].file_path" in capsys.readouterr().err
