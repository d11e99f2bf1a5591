"""The scene model (a field over the near room, a contracted grid beyond its box) and the
scene crop that finds the object on its support, against analytic scenes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nerfreach.geometry.polytope import Polytope
from nerfreach.nerf.config import FieldConfig, TrainerConfig
from nerfreach.nerf.data.cameras import Cameras
from nerfreach.nerf.extraction.crop import complete_to_supports
from nerfreach.nerf.extraction.point_cloud import field_point_cloud
from nerfreach.nerf.extraction.scene_crop import scene_crop
from nerfreach.nerf.fields.background import BackgroundField, contract
from nerfreach.nerf.fields.regions import scene_region
from nerfreach.nerf.fields.voxel import VoxelRadianceField
from nerfreach.nerf.rendering.compositing import RenderOutput
from nerfreach.nerf.rendering.samplers import RaySamples
from nerfreach.nerf.training.checkpoint import TrainedModel
from nerfreach.nerf.training.losses import distortion


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    forward = (target - eye) / np.linalg.norm(target - eye)
    up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = (
        right,
        np.cross(right, forward),
        -forward,
        eye,
    )
    return pose


def _cameras(directions: np.ndarray, target: np.ndarray, radius: float, size: int = 48):
    poses = np.stack([_look_at(target + radius * d, target) for d in directions])
    count = len(poses)
    return Cameras(
        camera_to_world=poses,
        fx=np.full(count, 1.2 * size),
        fy=np.full(count, 1.2 * size),
        cx=np.full(count, size / 2),
        cy=np.full(count, size / 2),
        width=size,
        height=size,
    )


def _ring(count: int, elevations, azimuths) -> np.ndarray:
    """Unit directions at ``count`` (elevation, azimuth) pairs spread over the given ranges."""
    k = np.arange(count)
    elevation = np.radians(elevations[0] + (elevations[1] - elevations[0]) * ((k * 0.618) % 1))
    azimuth = np.radians(azimuths[0] + (azimuths[1] - azimuths[0]) * (k + 0.5) / count)
    return np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ],
        axis=1,
    )


OBJECT = (np.array([-0.12, -0.08, 0.0]), np.array([0.12, 0.08, 0.16]))
"""The object: a box standing on the support."""


def _scene_model(support: str) -> TrainedModel:
    """A scene field holding the object and a support that spans the whole scene box: a
    floor under it (cameras above) or a wall behind it (cameras in front)."""
    lower, upper = np.array([-0.7, -0.7, -0.5]), np.array([0.7, 0.7, 0.9])
    field = VoxelRadianceField(lower, upper, FieldConfig(), num_voxels=48**3)
    axes = [np.linspace(lower[i], upper[i], field.grid_shape[i]) for i in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    low, high = OBJECT
    obj = (x >= low[0]) & (x <= high[0]) & (y >= low[1]) & (y <= high[1])
    obj &= (z >= low[2]) & (z <= high[2])
    if support == "floor":
        slab = (z < 0.0) & (z > -0.08)
        directions = _ring(16, (25, 65), (0, 360))
    else:  # a wall behind the object, which stands against it at y = -0.08
        slab = (y < -0.08) & (y > -0.16)
        obj &= z >= 0.0
        directions = _ring(16, (-30, 45), (30, 150))
    raw = np.where(obj | slab, 20.0, -20.0)
    field.density = torch.nn.Parameter(torch.tensor(raw, dtype=torch.float32)[None, None])
    target = (low + high) / 2
    return TrainedModel(
        field=field,
        config=TrainerConfig(),
        cameras=_cameras(directions, target, 0.6, size=32),
        ground_truth_mesh=None,
        step=0,
        model_dir=None,
    )


@pytest.mark.parametrize("support, normal", [("floor", (0, 0, 1)), ("wall", (0, 1, 0))])
def test_scene_crop_removes_the_support_and_keeps_the_object(support, normal):
    model = _scene_model(support)
    raw = field_point_cloud(model)
    crop = scene_crop(model, raw.points[raw.surface], raw.views[raw.surface])
    voxel = model.field.voxel_size
    assert len(crop.planes) >= 1
    assert abs(float(np.dot(crop.planes[0][:3], normal))) > 0.99  # the support, not a face
    rng = np.random.default_rng(0)
    low, high = OBJECT
    faces = rng.uniform(low, high, (3000, 3))
    axis = rng.integers(0, 3, 3000)
    faces[np.arange(3000), axis] = np.where(rng.random(3000) < 0.5, low[axis], high[axis])
    # above the support's band (which extraction completes down to the support's plane)
    *plane_normal, offset = crop.planes[0]
    above = faces[faces @ np.asarray(plane_normal) >= offset + 1e-6]
    assert len(above) > 1000
    # the hull of what the crop keeps, completed to the support, as extraction makes it
    kept = complete_to_supports(raw.points[crop.contains(raw.points)], crop, 2 * voxel)
    hull = Polytope.from_points(kept)
    assert np.all(hull.A @ faces.T <= hull.b[:, None] + voxel)
    far_support = {
        "floor": np.column_stack([rng.uniform(0.35, 0.6, (500, 2)), np.full(500, -0.01)]),
        "wall": np.column_stack(
            [rng.uniform(0.35, 0.6, 500), np.full(500, -0.09), rng.uniform(0.4, 0.6, 500)]
        ),
    }[support]
    assert not crop.contains(far_support).any()
    assert np.all(crop.scale <= (high - low) + 16 * voxel)  # the object's box, not the room


def test_scene_background_starts_where_the_ray_leaves_the_box():
    """Matter just beyond a face of the box, inside the ball around it, is the scene
    background's; the background that starts at the ball passes it by."""
    lower, upper = torch.tensor([-1.0, -1.0, -1.0]), torch.tensor([1.0, 1.0, 1.0])
    origins = torch.zeros(1, 3)
    directions = torch.tensor([[1.0, 0.0, 0.0]])
    # world x in [1.1, 1.5] on the ray: u = x / sqrt(3) inside the unit ball, where the
    # contraction is the identity (grid axes x, y, z over [-2, 2])
    nodes = torch.linspace(-2, 2, 65)
    u_low, u_high = 1.1 / np.sqrt(3), 1.5 / np.sqrt(3)
    slab = (nodes >= u_low) & (nodes <= u_high)
    assert torch.allclose(contract(torch.tensor([[u_high, 0, 0]])), torch.tensor([[u_high, 0, 0]]))
    colours = {}
    for start_at_box in (True, False):
        background = BackgroundField(
            lower, upper, resolution=65, samples=64, far_factor=4.0, start_at_box=start_at_box
        )
        with torch.no_grad():
            background.grid[0, 0] = -30.0
            background.grid[0, 0, slab] = 30.0
            background.grid[0, 1:] = torch.tensor([-9.0, -9.0, 9.0]).view(3, 1, 1, 1)
            background.far_colour[:] = torch.tensor([-9.0, 9.0, -9.0])
        colours[start_at_box] = background.render(origins, directions)[0]
    assert colours[True][2] > 0.9 and colours[True][1] < 0.1  # the blue slab
    assert colours[False][1] > 0.9  # the green far colour


def test_scene_region_holds_every_camera():
    directions = _ring(12, (10, 60), (0, 360))
    cameras = _cameras(directions, np.array([0.2, -0.1, 0.3]), 2.0, size=16)
    dataset = type("Capture", (), {})()
    for name in ("camera_to_world", "fx", "fy", "cx", "cy", "width", "height", "camera_model"):
        setattr(dataset, name, getattr(cameras, name))
    dataset.distortion, dataset.source = cameras.distortion, "<analytic>"
    config = TrainerConfig(field=FieldConfig(num_voxels_final=24**3))
    lower, upper, occupancy = scene_region(dataset, np.arange(12), config)
    eyes = cameras.camera_to_world[:, :3, 3]
    assert np.all(eyes > lower) and np.all(eyes < upper)
    assert occupancy.any() and not occupancy.all()  # behind the cameras no view looks


def test_distortion_matches_the_pairwise_sum():
    generator = torch.Generator().manual_seed(0)
    counts = [3, 1, 5]
    ray_index = torch.repeat_interleave(torch.arange(3), torch.tensor(counts))
    distances = torch.cat(
        [torch.sort(torch.rand(c, generator=generator) * 4).values for c in counts]
    )
    weights = torch.rand(len(distances), generator=generator) * 0.3
    output = RenderOutput(
        rgb=torch.zeros(3, 3), opacity=torch.ones(3), distance=torch.zeros(3), weights=weights
    )
    step, voxel = 0.5, 0.25
    got = distortion(
        output, RaySamples(torch.zeros(len(distances), 3), ray_index, distances, step), voxel
    )
    expected = 0.0
    for ray in range(3):
        w, s = weights[ray_index == ray], distances[ray_index == ray] / voxel
        expected += float((w[:, None] * w[None] * (s[:, None] - s[None]).abs()).sum())
        expected += float((w.square() * step / voxel).sum()) / 3
    assert float(got) == pytest.approx(expected / 3, rel=1e-5)


def test_completion_reaches_the_legs_the_support_band_took():
    """A body on four thin legs, standing on a floor: the legs lie inside the support's band
    and went with it, and the body's lowest points are more than the reach above the band,
    so only points near the lowest kept ones are projected onto the floor. The hull of the
    completed points holds the legs; an object floating higher gets nothing added."""
    from nerfreach.nerf.extraction.crop import CropBox

    rng = np.random.default_rng(1)
    gap, reach = 0.03, 0.02
    cut = gap  # the floor is z = 0, its band (0, gap] was removed
    body = rng.uniform([-0.2, -0.2, 0.06], [0.2, 0.2, 0.15], (4000, 3))
    legs = np.array([[x, y, z] for x in (-0.18, 0.18) for y in (-0.18, 0.18) for z in (0, 0.06)])
    crop = CropBox(
        center=(0, 0, 0.1),
        rotation=(0, 0, 0),
        scale=(1, 1, 1),
        planes=((0.0, 0.0, 1.0, cut),),
        details={"support_gap": gap},
    )
    completed = complete_to_supports(body, crop, reach)
    added = completed[len(body) :]
    assert len(added) > 0 and np.allclose(added[:, 2], 0.0)
    hull = Polytope.from_points(completed)
    assert np.all(hull.A @ legs.T <= hull.b[:, None] + 1e-9)
    assert not np.all(
        Polytope.from_points(body).A @ legs.T <= Polytope.from_points(body).b[:, None]
    )
    floating = body + [0.0, 0.0, 0.2]
    assert len(complete_to_supports(floating, crop, reach)) == len(floating)
