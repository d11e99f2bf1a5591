"""Crop boxes (ns-export convention), the automatic crop of a room, units and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from nerfreach.cli import main
from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import ExtractConfig, FieldConfig
from nerfreach.nerf.extraction.crop import CropBox, automatic_crop, parse_crop, rotation_from_rpy
from nerfreach.nerf.extraction.extract import hull_from_point_cloud, load_object_folder
from nerfreach.nerf.extraction.point_cloud import write_ply
from nerfreach.nerf.fields.voxel import VoxelRadianceField
from nerfreach.nerf.training.checkpoint import TrainedModel


def test_rotation_matches_rotations_about_the_axes():
    # independent reference: rotate e_x by yaw about z, then check each elementary rotation
    yaw = 0.7
    assert np.allclose(rotation_from_rpy((0, 0, yaw)) @ [1, 0, 0], [np.cos(yaw), np.sin(yaw), 0])
    pitch = 0.3
    assert np.allclose(
        rotation_from_rpy((0, pitch, 0)) @ [0, 0, 1], [np.sin(pitch), 0, np.cos(pitch)]
    )
    roll = -0.4
    assert np.allclose(rotation_from_rpy((roll, 0, 0)) @ [0, 1, 0], [0, np.cos(roll), np.sin(roll)])
    r = rotation_from_rpy((roll, pitch, yaw))
    assert np.allclose(
        r,
        rotation_from_rpy((0, 0, yaw))
        @ rotation_from_rpy((0, pitch, 0))
        @ rotation_from_rpy((roll, 0, 0)),
    )
    assert np.allclose(r.T @ r, np.eye(3))


def test_oriented_box_contains_exactly_its_rotated_points():
    rng = np.random.default_rng(0)
    box = CropBox(center=(0.1, -0.2, 0.3), rotation=(0.2, -0.5, 1.1), scale=(0.4, 0.2, 0.1))
    local = rng.uniform(-1, 1, size=(4000, 3)) * 0.3
    world = local @ box.matrix.T + box.center
    expected = (np.abs(local) <= box.scale / 2).all(axis=1)
    assert np.array_equal(box.contains(world), expected) and expected.any() and not expected.all()
    # the corners are the extreme points of the box, on its faces
    assert np.allclose(np.abs(box.local(box.corners())), box.scale / 2)


def test_parse_crop_forms_and_bad_scale(tmp_path):
    assert parse_crop("auto") == "auto" and parse_crop("none") == "none"
    box = parse_crop("0,0,0,0,0,0.5,1,2,3")
    assert np.allclose(box.scale, [1, 2, 3]) and np.allclose(box.rotation, [0, 0, 0.5])
    (tmp_path / "crop.json").write_text(json.dumps({"crop": box.to_dict()}))
    again = parse_crop(str(tmp_path / "crop.json"))
    assert np.allclose(again.center, box.center) and np.allclose(again.scale, box.scale)
    with pytest.raises(NerfreachError, match="crop scale") as error:
        parse_crop("0,0,0,0,0,0,1,0,1")
    assert "\n" not in str(error.value)
    with pytest.raises(NerfreachError, match="cx,cy,cz"):
        parse_crop("1,2,3")


def test_cli_crop_with_non_positive_scale_exits_2(tmp_path, capsys):
    write_ply(tmp_path / "cloud.ply", np.random.default_rng(0).normal(size=(50, 3)))
    status = main(
        [
            "hull",
            str(tmp_path / "cloud.ply"),
            "--out",
            str(tmp_path / "o"),
            "--crop",
            "0,0,0,0,0,0,1,-1,1",
        ]
    )
    error = capsys.readouterr().err.strip()
    assert status == 2 and len(error.splitlines()) == 1 and "crop scale" in error


def test_units_scale_the_hull_to_metres(tmp_path):
    rng = np.random.default_rng(1)
    points = rng.uniform(-1, 1, size=(500, 3)) * [2.0, 1.0, 0.5]
    plain = hull_from_point_cloud(points, tmp_path / "plain", clean=False)
    scaled = hull_from_point_cloud(points, tmp_path / "scaled", clean=False, metres_per_unit=0.1)
    assert scaled["hull_volume_m3"] == pytest.approx(plain["hull_volume_m3"] * 1e-3, rel=1e-9)
    hull = json.loads((tmp_path / "scaled" / "hull.json").read_text())
    assert hull["metres_per_unit"] == 0.1 and hull["units"] == "m"
    known = hull_from_point_cloud(points, tmp_path / "known", clean=False, known_size=0.5)
    extent = np.ptp(load_object_folder(tmp_path / "known").points, axis=0).max()
    assert extent == pytest.approx(0.5, rel=1e-6)
    assert known["metres_per_unit"] == pytest.approx(0.5 / np.ptp(points, axis=0).max())
    with pytest.raises(NerfreachError, match="metres_per_unit"):
        hull_from_point_cloud(points, tmp_path / "bad", metres_per_unit=0.0)


def test_crop_keeps_only_points_inside_and_is_recorded(tmp_path):
    rng = np.random.default_rng(2)
    inside = rng.uniform(-0.1, 0.1, size=(300, 3))
    outside = rng.uniform(0.5, 1.0, size=(100, 3))
    box = CropBox(center=(0, 0, 0), rotation=(0, 0, 0.3), scale=(0.5, 0.5, 0.5))
    summary = hull_from_point_cloud(
        np.vstack([inside, outside]), tmp_path / "o", clean=False, crop=box
    )
    assert summary["points"] == 300
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert np.allclose(metrics["crop"]["rotation"], [0, 0, 0.3]) and metrics["failed"] is False


def _room_model(nerf_box) -> TrainedModel:
    """A field holding a box-shaped object on a floor slab that spans the whole scene box,
    seen by cameras without alpha (so the automatic crop must find the object)."""
    dataset = nerf_box.dataset(views=12, size=32)
    lower, upper = np.array([-0.5, -0.5, -0.3]), np.array([0.5, 0.5, 0.5])
    field = VoxelRadianceField(lower, upper, FieldConfig(), num_voxels=50**3)
    axes = [np.linspace(lower[i], upper[i], field.grid_shape[i]) for i in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    obj = (np.abs(x) <= 0.12) & (np.abs(y) <= 0.08) & (z >= -0.05) & (z <= 0.1)
    floor = (z >= -0.1) & (z < -0.05)
    raw = np.where(obj | floor, 20.0, -20.0)
    field.density = torch.nn.Parameter(torch.tensor(raw, dtype=torch.float32)[None, None])
    return TrainedModel(
        field=field,
        config=None,
        cameras=dataset,
        ground_truth_mesh=None,
        step=0,
        model_dir=None,
        masks=None,
    )


def test_automatic_crop_finds_the_object_and_removes_its_support(nerf_box):
    model = _room_model(nerf_box)
    crop = automatic_crop(model, ExtractConfig())
    assert len(crop.planes) >= 1
    normal = np.asarray(crop.planes[0][:3])
    assert abs(abs(normal[2]) - 1.0) < 1e-3  # the floor, not a face of the object
    voxel = model.field.voxel_size
    rng = np.random.default_rng(3)
    object_points = rng.uniform([-0.12, -0.08, -0.03], [0.12, 0.08, 0.1], size=(2000, 3))
    floor_points = np.column_stack(
        [rng.uniform(-0.45, 0.45, (2000, 2)), rng.uniform(-0.1, -0.07, 2000)]
    )
    assert crop.contains(object_points).all()
    assert not crop.contains(floor_points).any()
    # the box hugs the object (within the padding and one node), not the room
    lower = crop.center - crop.scale / 2
    upper = crop.center + crop.scale / 2
    pad = ExtractConfig().crop_padding_voxels * voxel + 2 * voxel
    assert np.all(upper[:2] <= np.array([0.12, 0.08]) + pad)
    assert np.all(lower[:2] >= -np.array([0.12, 0.08]) - pad)


def _floating_rotor_model(nerf_box) -> TrainedModel:
    """A quadrotor-like object floating in the scene box (no support): four rotor rings and
    two arms in the plane z = 0.05 (flat, spread wider than the rest, but sparse) above a
    small body."""
    dataset = nerf_box.dataset(views=12, size=32)
    lower, upper = np.array([-0.5, -0.5, -0.3]), np.array([0.5, 0.5, 0.5])
    field = VoxelRadianceField(lower, upper, FieldConfig(), num_voxels=50**3)
    axes = [np.linspace(lower[i], upper[i], field.grid_shape[i]) for i in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    in_plane = np.abs(z - 0.05) <= 0.012
    rings = np.zeros_like(in_plane)
    for cx, cy in ((0.2, 0.2), (-0.2, 0.2), (0.2, -0.2), (-0.2, -0.2)):
        radius = np.hypot(x - cx, y - cy)
        rings |= (radius >= 0.07) & (radius <= 0.09)
    arms = (np.abs(np.abs(x) - np.abs(y)) <= 0.02) & (np.abs(x) <= 0.2)
    body = (np.abs(x) <= 0.06) & (np.abs(y) <= 0.06) & (z >= -0.06) & (z < 0.04)
    raw = np.where((in_plane & (rings | arms)) | body, 20.0, -20.0)
    field.density = torch.nn.Parameter(torch.tensor(raw, dtype=torch.float32)[None, None])
    return TrainedModel(
        field=field, config=None, cameras=dataset, ground_truth_mesh=None, step=0,
        model_dir=None, masks=None,
    )  # fmt: skip


def test_automatic_crop_keeps_the_sparse_rotor_plane_of_a_floating_object(nerf_box):
    model = _floating_rotor_model(nerf_box)
    crop = automatic_crop(model, ExtractConfig())
    assert crop.planes == ()  # the rotor plane is flat and wide but no support
    nodes, opacity = model.field.density_nodes()
    matter = nodes.numpy()[opacity.numpy() > 0.5]
    seen = matter[np.abs(matter).max(axis=1) <= 0.25]  # well inside every view
    assert crop.contains(seen).all()


def test_automatic_crop_keeps_detached_parts_and_drops_specks(nerf_box):
    model = _floating_rotor_model(nerf_box)
    nodes, _ = model.field.density_nodes()
    x, y, z = (nodes[:, i].numpy().reshape(model.field.grid_shape) for i in range(3))
    raw = model.field.density.data[0, 0].numpy().copy()
    raw[np.abs(np.abs(x) - np.abs(y)) <= 0.02] = -20.0  # no arms: rings apart from the body
    raw[(np.abs(z - 0.05) <= 0.012) & (np.abs(x) <= 0.12) & (np.abs(y) <= 0.12)] = -20.0
    speck = (np.abs(x + 0.15) <= 0.01) & (np.abs(y) <= 0.01) & (np.abs(z - 0.2) <= 0.01)
    raw[speck] = 20.0
    model.field.density = torch.nn.Parameter(torch.tensor(raw)[None, None])
    crop = automatic_crop(model, ExtractConfig())
    # the body, the pieces of the four rings (the arms' removal cuts them) and the speck
    assert crop.details["components"] >= 6
    assert crop.details["components_kept"] == crop.details["components"] - 1
    nodes, opacity = model.field.density_nodes()
    matter = nodes.numpy()[opacity.numpy() > 0.5]
    rings_and_body = matter[matter[:, 2] < 0.15]
    assert crop.contains(rings_and_body).all()  # every ring and the body
    assert not crop.contains(np.array([[-0.15, 0.0, 0.2]])).any()  # not the speck


def test_automatic_crop_keeps_a_part_of_a_twentieth_of_the_body_and_drops_single_nodes(nerf_box):
    """A quadrotor's rotor ring, apart from its body, holds about 8 % of the body's nodes;
    the specks of a trained room field are single nodes."""
    model = _floating_rotor_model(nerf_box)
    nodes, _ = model.field.density_nodes()
    x, y, z = (nodes[:, i].numpy().reshape(model.field.grid_shape) for i in range(3))
    body = (np.abs(x) <= 0.15) & (np.abs(y) <= 0.15) & (np.abs(z) <= 0.1)
    part = (np.abs(x - 0.3) <= 0.04) & (np.abs(y) <= 0.04) & (np.abs(z) <= 0.04)
    speck = np.zeros_like(body)
    speck[np.unravel_index(np.argmin(np.abs(x + 0.3) + np.abs(y + 0.3) + np.abs(z)), x.shape)] = 1
    raw = np.where(body | part | speck, 20.0, -20.0)
    model.field.density = torch.nn.Parameter(torch.tensor(raw, dtype=torch.float32)[None, None])
    assert 0.02 < part.sum() / body.sum() < 0.1
    crop = automatic_crop(model, ExtractConfig())
    assert crop.details["components"] == 3 and crop.details["components_kept"] == 2
    assert crop.contains(np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])).all()
    assert not crop.contains(np.array([[-0.3, -0.3, 0.0]])).any()


def test_cli_extract_rejects_a_flat_crop_box_before_loading(tmp_path, capsys):
    status = main(
        ["extract", str(tmp_path), "--out", str(tmp_path / "o"), "--crop", "0,0,0,0,0,0,1,1,0"]
    )
    error = capsys.readouterr().err.strip()
    assert status == 2 and len(error.splitlines()) == 1 and "crop scale" in error


@pytest.mark.slow
def test_room_capture_trains_and_the_default_crop_holds_the_object(nerf_box, tmp_path):
    """A small room capture (no alpha, no depth) with a reduced budget: the background grid
    carries the room, the automatic crop keeps the object and drops most of the scene box.
    At this budget the field stays below the PSNR threshold (32 px, 240 steps), so the hull
    covers most but not all of the box, and the run must say that it failed."""
    from nerfreach.nerf.config import TrainerConfig
    from nerfreach.nerf.extraction.extract import extract_object
    from nerfreach.nerf.training.loop import train_model

    torch.set_num_threads(1)
    config = TrainerConfig(
        iterations=240,
        rays_per_batch=1024,
        growth_iterations=(80,),
        occupancy_update_iterations=(80, 160),
        checkpoint_every=10_000,
        background_model="grid",  # 32 px: too few pixels for the default shells' texels
        background_resolution=32,
        background_samples=24,
        # at 240 steps the grid at the default rate (0.1, set for the shells) takes part of
        # the box: coverage 0.87, against 0.997 at 0.05
        learning_rate_background=0.05,
        field=FieldConfig(num_voxels_initial=24**3, num_voxels_final=40**3, feature_channels=6),
    )
    trained = train_model(
        nerf_box.room_dataset(views=14, size=32), tmp_path / "m", config=config, progress=False
    )
    assert trained["background_model"] == "grid" and trained["has_alpha"] is False
    nerf_box.mesh().export(tmp_path / "box.obj")
    summary = extract_object(tmp_path / "m", tmp_path / "o", ground_truth=tmp_path / "box.obj")
    crop = parse_crop(str(tmp_path / "o" / "metrics.json"))
    assert summary["crop"]["method"].startswith("automatic")
    corners = np.array(
        np.meshgrid(*zip(nerf_box.lower, nerf_box.upper, strict=True), indexing="ij")
    )
    voxel = summary["voxel_m"]  # the reduced field's resolution
    assert crop.in_box(corners.reshape(3, -1).T, tol=voxel).all()
    scene = np.prod(np.subtract(trained["scene_upper"], trained["scene_lower"]))
    assert np.prod(crop.scale) < 0.8 * scene
    assert summary["coverage"] >= 0.9
    # the photo-consistency check: the floor agrees, but it reaches the box's faces
    assert summary["photo_check"]["background_nodes"] > 0
    assert not any("POSSIBLY MISSING PART" in flag for flag in summary["flags"])
    assert trained["failed"] == (trained["held_out_psnr"] < config.min_held_out_psnr)
    if trained["failed"]:
        assert summary["failed"] and any("FAILED MODEL" in flag for flag in summary["flags"])
