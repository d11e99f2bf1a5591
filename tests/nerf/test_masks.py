"""Datasets with masks (nerfstudio's ``mask_path``): they train as the object alone, and the
hull projected into every photo, held-out ones too, covers every masked full-resolution
pixel whole."""

from __future__ import annotations

import json

import numpy as np
import torch
from PIL import Image
from scipy.spatial import ConvexHull

from nerfreach.geometry import Polytope
from nerfreach.nerf.config import FieldConfig, TrainerConfig
from nerfreach.nerf.data.dataset import load_dataset
from nerfreach.nerf.extraction.extract import extract_object
from nerfreach.nerf.extraction.silhouette import pixel_corners, silhouette_margin
from nerfreach.nerf.training.checkpoint import load_model
from nerfreach.nerf.training.loop import train_model

torch.set_num_threads(1)

SIZE, VIEWS = 32, 12


def _hits_box(eye: np.ndarray, directions: np.ndarray, lower, upper) -> tuple:
    """Which rays from ``eye`` hit the box [lower, upper], and where (slab test)."""
    safe = np.where(np.abs(directions) < 1e-12, 1e-12, directions)
    t0, t1 = (lower - eye) / safe, (upper - eye) / safe
    near, far = np.minimum(t0, t1).max(axis=1), np.maximum(t0, t1).min(axis=1)
    hit = (far > near) & (near > 0)
    return hit, eye + directions * np.where(hit, near, 0.0)[:, None]


def _masked_capture(folder, nerf_box) -> list[np.ndarray]:
    """A nerfstudio dataset of the analytic box before a noisy room-coloured backdrop (no
    alpha), with a mask per frame; returns the full-resolution masks."""
    rng = np.random.default_rng(5)
    frames, masks = [], []
    (folder / "images").mkdir(parents=True)
    (folder / "masks").mkdir()
    for k in range(VIEWS):
        pose, eye, directions, _ = nerf_box.orbit_rays(k, VIEWS, SIZE, 0.75, z_span=1.6)
        hit, points = _hits_box(eye, directions, nerf_box.lower, nerf_box.upper)
        checker = (np.floor(points * 20).astype(int).sum(axis=1) % 2) * 0.3
        colours = np.array([0.9, 0.3, 0.2]) - checker[:, None] * [0.0, 0.0, -0.5]
        hit = hit.reshape(SIZE, SIZE)
        rgb = rng.uniform(0.3, 0.7, (SIZE, SIZE, 3))  # the backdrop
        rgb[hit] = colours.reshape(SIZE, SIZE, 3)[hit]
        Image.fromarray(np.uint8(np.round(rgb * 255))).save(folder / "images" / f"{k}.png")
        Image.fromarray(np.uint8(hit) * 255).save(folder / "masks" / f"{k}.png")
        masks.append(hit)
        frames.append(
            {
                "file_path": f"images/{k}.png",
                "mask_path": f"masks/{k}.png",
                "transform_matrix": pose.tolist(),
            }
        )
    focal = 1.1 * SIZE
    meta = {"fl_x": focal, "fl_y": focal, "cx": SIZE / 2, "cy": SIZE / 2, "w": SIZE, "h": SIZE}
    (folder / "transforms.json").write_text(json.dumps({**meta, "frames": frames}))
    return masks


def _block_any(mask: np.ndarray, factor: int) -> np.ndarray:
    height, width = mask.shape[0] // factor, mask.shape[1] // factor
    return mask.reshape(height, factor, width, factor).any(axis=(1, 3))


def test_masks_train_the_object_alone_and_the_hull_covers_every_mask(nerf_box, tmp_path):
    masks = _masked_capture(tmp_path / "data", nerf_box)
    dataset = load_dataset(tmp_path / "data", downscale=2)
    assert dataset.has_alpha and dataset.coverage_masks.shape == (VIEWS, SIZE // 2, SIZE // 2)
    for view in range(VIEWS):  # a pixel counts when any of its full-resolution pixels does
        np.testing.assert_array_equal(dataset.coverage_masks[view], _block_any(masks[view], 2))
    config = TrainerConfig(
        iterations=120,
        rays_per_batch=512,
        growth_iterations=(60,),
        occupancy_update_iterations=(60,),
        field=FieldConfig(num_voxels_initial=16**3, num_voxels_final=24**3, feature_channels=4),
    )
    train_model(dataset, tmp_path / "model", config=config, progress=False)
    model = load_model(tmp_path / "model")
    assert model.background is None  # the object alone, before the known colour
    assert len(model.coverage_masks) == VIEWS  # held-out views too
    extract_object(model, tmp_path / "object")
    hull = json.loads((tmp_path / "object" / "hull.json").read_text())
    vertices = np.asarray(hull["vertices"], float) / hull["metres_per_unit"]
    focal = 1.1 * SIZE
    for view, frame in enumerate(
        json.loads((tmp_path / "data/transforms.json").read_text())["frames"]
    ):
        # independent reference: a pinhole projection at full resolution
        world_to_camera = np.linalg.inv(np.asarray(frame["transform_matrix"]))
        camera = vertices @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
        assert np.all(camera[:, 2] < 0)
        uv = (
            np.stack(
                [focal * camera[:, 0] / -camera[:, 2], -focal * camera[:, 1] / -camera[:, 2]],
                axis=1,
            )
            + SIZE / 2
        )
        outline = ConvexHull(uv).equations
        rows, cols = np.nonzero(masks[view])
        for du in (0.0, 1.0):
            for dv in (0.0, 1.0):  # every corner of every masked pixel
                points = np.stack([cols + du, rows + dv], axis=1)
                assert (points @ outline[:, :2].T + outline[:, 2]).max() <= 1e-6, view


def test_pixel_corners_are_each_corner_of_the_set_pixels_once():
    rng = np.random.default_rng(2)
    mask = rng.random((7, 9)) < 0.3
    rows, cols = pixel_corners(mask)
    found = {(float(r + 0.5), float(c + 0.5)) for r, c in zip(rows, cols, strict=True)}
    assert len(found) == len(rows)
    brute = set()
    for r, c in zip(*np.nonzero(mask), strict=True):
        brute |= {(float(r + dr), float(c + dc)) for dr in (0, 1) for dc in (0, 1)}
    assert found == brute


def test_corner_check_asks_more_than_the_centre_check(nerf_box):
    """A box whose outline passes between the centres and the outer corners of its edge
    pixels covers the centres but not the pixels whole; the inflation the corner check asks
    for does."""
    dataset = nerf_box.dataset(views=6, size=32)
    masks = dataset.images[..., 3] > 0.5
    truth = Polytope.box(nerf_box.lower, nerf_box.upper)
    assert silhouette_margin(truth, dataset, masks)["uncovered_pixels"] == 0
    check = silhouette_margin(truth, dataset, masks, corners=True)
    assert check["uncovered_pixels"] > 0 and check["margin_m"] > 0
    grown = truth.inflate(check["margin_m"] + 1e-9)
    assert silhouette_margin(grown, dataset, masks, corners=True)["uncovered_pixels"] == 0
