"""Where a field may hold matter at the start of training: its box and initial occupancy.

- Images with alpha or masks: the silhouettes' visual hull
  (:mod:`nerfreach.nerf.fields.visual_hull`).
- Images without, a scene (:func:`scene_region`): a cube about the look-at point that holds
  every camera, its cells occupied where enough views see them, and empty just in front of
  each camera.
- Images without, an object floating far from everything (:func:`visible_region`, for the
  ``shells`` and ``grid`` backgrounds): the region enough views see.
"""

from __future__ import annotations

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import TrainerConfig
from nerfreach.nerf.data.cameras import in_enough_frusta
from nerfreach.nerf.fields.visual_hull import cell_centres
from nerfreach.nerf.fields.voxel import grid_shape_for
from nerfreach.nerf.rendering.rays import look_at_center


def visible_region(dataset, views: np.ndarray, config: TrainerConfig):
    """Scene box and occupancy for images without alpha: what enough views see."""
    centre = look_at_center(dataset)
    half = float(np.linalg.norm(dataset.camera_to_world[views, :3, 3] - centre, axis=1).min())
    lower, upper = centre - half, centre + half
    shape = (48, 48, 48)
    points = cell_centres(lower, upper, shape)
    fraction = config.sampling.visible_fraction
    kept = points[in_enough_frusta(dataset, points, fraction, views)]
    if len(kept) == 0:
        raise NerfreachError(f"dataset {dataset.source}: the views share no common region")
    cell = 2 * half / shape[0]
    lower, upper = kept.min(axis=0) - cell, kept.max(axis=0) + cell
    mask_shape = grid_shape_for(lower, upper, config.field.num_voxels_final // 8)
    centres = cell_centres(lower, upper, mask_shape)
    occupancy = in_enough_frusta(dataset, centres, fraction, views).reshape(mask_shape)
    return lower, upper, occupancy


def scene_region(dataset, views: np.ndarray, config: TrainerConfig):
    """Scene box and occupancy for the scene model: a cube about the look-at point that holds
    every camera (so the near scene, a wall or a table the object stands on, lies inside the
    field), its cells occupied where at least ``config.scene_min_views`` views see them."""
    centre = look_at_center(dataset)
    reach = np.linalg.norm(dataset.camera_to_world[views, :3, 3] - centre, axis=1).max()
    half = float(config.scene_box_factor * reach)
    lower, upper = centre - half, centre + half
    mask_shape = grid_shape_for(lower, upper, config.field.num_voxels_final // 8)
    centres = cell_centres(lower, upper, mask_shape)
    fraction = min(1.0, config.scene_min_views / max(1, len(views)))
    occupancy = in_enough_frusta(dataset, centres, fraction, views)
    # nothing stands right in front of a camera: matter there would be a floater that only
    # the views beside it constrain, and it hides much of every view that passes near it
    eyes = dataset.camera_to_world[views, :3, 3]
    clearance = config.scene_camera_clearance * np.linalg.norm(eyes - centre, axis=1)
    from scipy.spatial import cKDTree

    tree = cKDTree(centres)
    for eye, radius in zip(eyes, clearance, strict=True):
        occupancy[tree.query_ball_point(eye, radius)] = False
    occupancy = occupancy.reshape(mask_shape)
    if not occupancy.any():
        raise NerfreachError(f"dataset {dataset.source}: the views share no common region")
    return lower, upper, occupancy


def edge_pixels(masks: np.ndarray) -> np.ndarray:
    """Flat indices (view-major, row-major) of the pixels within one pixel (8-neighbours) of
    an outline of the (V, H, W) bool masks: both sides of every silhouette edge."""
    from scipy import ndimage

    structure = np.zeros((3, 3, 3), bool)
    structure[1] = True  # within one view only
    band = ndimage.binary_dilation(masks, structure) & ~ndimage.binary_erosion(
        masks, structure, border_value=1
    )
    return np.flatnonzero(band)


def has_alpha(images: np.ndarray) -> bool:
    """Whether RGBA images carry a silhouette (alpha or a mask): some alpha below 0.5."""
    return bool((images[..., 3] < 0.5).any())
