"""The object in a scene: the default crop of a scene model, found without ground truth.

A scene model (:func:`nerfreach.nerf.training.checkpoint.is_scene_model`) holds the whole
room near the object: the wall it hangs on, the table or floor it stands on. Its opaque grid
nodes are no guide to the object, since everything behind a visible surface stays opaque (no
ray ever empties it). The surfaces the training views see are: the expected-depth points of the
field's point cloud. So the crop works on those:

1. Supports. Up to :data:`MAX_SUPPORTS` planes, each found with open3d's ``segment_plane``
   among the surface points, count as supports (a floor, a table top, a wall) when they hold
   at least ``ExtractConfig.plane_min_fraction`` of the points and every camera lies in
   front of them: a capture looks at its object from the free side of whatever holds it. A
   support's inlier band and everything behind it are removed.
2. The object. What is left is clustered (open3d DBSCAN, ``eps`` a few voxels). The object
   is the cluster nearest the look-at point of the cameras (where a capture points), grown
   by the clusters that come within a gap of what is kept (an object's separate parts, a
   quadrotor's rotor rings); the rest of the room goes.
3. The box. The kept points' bounding box, padded, with the supports' planes: extraction
   keeps the cloud's points inside it and in front of the planes, and completes the object
   down to its supports (:func:`nerfreach.nerf.extraction.crop.complete_to_supports`).
"""

from __future__ import annotations

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import ExtractConfig
from nerfreach.nerf.extraction.crop import CropBox

MIN_VIEW_FRACTION = 0.35
"""A surface point counts when the points of at least this fraction of the training views
fall in its cell (two voxels): surfaces the views agree on, not one view's floater nor the
depths blended across an outline."""

NEAR_VOXELS = 3.0
"""The cloud's points within this many voxels of the object's agreed surface are the
object's; the rest of the crop box is the room."""

PLANE_DISTANCE_VOXELS = 3.0
"""A support's inlier band: points within this many voxels of its plane (a scene field's
wall or floor is a few voxels thick)."""

MAX_SUPPORTS = 2
"""At most this many support planes are removed (a table against a wall, a corner)."""

CLUSTER_EPS_VOXELS = 2.5
"""DBSCAN's neighbourhood radius, in final density voxels."""

CLUSTER_GAP_VOXELS = 5.0
"""A cluster joins the object when it comes within this many voxels of what is kept (an
object's parts apart from its body: a quadrotor's rotor rings)."""

SUPPORT_MIN_ANGLE_DEG = 30.0
"""A second support makes at least this angle with the first (a table by a wall, a corner);
a plane parallel to the first is a slice of the same slab or of the object."""


def _support(points: np.ndarray, cameras: np.ndarray, distance: float, config: ExtractConfig):
    """A support plane ``(n, offset, inliers)`` with every camera in front (``n @ c > offset``),
    or None."""
    import open3d

    if len(points) < 50:
        return None
    cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    open3d.utility.random.seed(0)
    (a, b, c, d), inliers = cloud.segment_plane(
        distance_threshold=distance, ransac_n=3, num_iterations=1000
    )
    normal = np.array([a, b, c], float)
    scale = float(np.linalg.norm(normal))
    normal, offset = normal / scale, -d / scale
    if len(inliers) < config.plane_min_fraction * len(points):
        return None
    heights = cameras @ normal - offset
    if np.all(heights < 0):
        normal, offset, heights = -normal, -offset, -heights
    if not np.all(heights > distance):  # cameras on both sides: a plane through the scene
        return None
    return normal, float(offset), np.asarray(inliers, int)


def _multi_view(points: np.ndarray, views: np.ndarray, cell: float, count: int) -> np.ndarray:
    """(K,) bool: the points whose ``cell``-sized grid cell holds points of at least
    ``count`` distinct views."""
    cells = np.floor(points / cell).astype(np.int64)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    key = (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]
    pairs = np.unique(np.stack([key, views], axis=1), axis=0)
    keys, counts = np.unique(pairs[:, 0], return_counts=True)
    return counts[np.searchsorted(keys, key)] >= min(count, len(np.unique(views)))


def central_hits(model) -> np.ndarray:
    """Where each training view's central ray stops (M, 3), for the views whose central ray
    is opaque: what the captures point at."""
    import torch

    from nerfreach.nerf.rendering.compositing import render_rays

    cameras = model.cameras
    origins, directions = [], []
    for index in range(len(cameras.fx)):
        o, d, _ = cameras.rays(
            index, np.array([cameras.height // 2]), np.array([cameras.width // 2])
        )
        origins.append(o[0])
        directions.append(d[0])
    origins = torch.as_tensor(np.array(origins), dtype=torch.float32)
    directions = torch.as_tensor(np.array(directions), dtype=torch.float32)
    with torch.no_grad():
        background = torch.zeros(3)
        output, _ = render_rays(model.field, origins, directions, model.config.sampling, background)
    hits = origins + directions * output.distance[:, None]
    return hits[output.opacity > 0.5].numpy().astype(float)


def _clusters(points: np.ndarray, eps: float) -> np.ndarray:
    """DBSCAN labels (-1: noise) of ``points``."""
    import open3d

    cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    return np.asarray(cloud.cluster_dbscan(eps=eps, min_points=4, print_progress=False))


def _grow_object(points: np.ndarray, labels: np.ndarray, seeds: np.ndarray, eps: float):
    """The labels kept: the cluster that most ``seeds`` (M, 3) fall on (within ``eps``; the
    one nearest the first seed when none does), then every cluster within the gap of what
    is kept, until none joins."""
    from scipy.spatial import cKDTree

    valid = labels >= 0
    if not valid.any():
        return np.zeros(0, int)
    distances, nearest = cKDTree(points[valid]).query(seeds)
    on = np.flatnonzero(valid)[nearest[distances <= eps]]
    if len(on):
        kept = {int(np.bincount(labels[on]).argmax())}
    else:
        kept = {int(labels[np.flatnonzero(valid)[nearest[np.argmin(distances)]]])}
    gap = CLUSTER_GAP_VOXELS / CLUSTER_EPS_VOXELS * eps
    while True:
        inside = np.isin(labels, list(kept))
        tree = cKDTree(points[inside])
        others = valid & ~inside
        if not others.any():
            break
        distances, _ = tree.query(points[others], distance_upper_bound=gap)
        joining = set(np.unique(labels[others][np.isfinite(distances)]).tolist())
        if not joining:
            break
        kept |= {int(label) for label in joining}
    return np.array(sorted(kept), int)


def scene_crop(
    model, surface_points: np.ndarray, views: np.ndarray, config: ExtractConfig | None = None
) -> CropBox:
    """The default crop of a scene model from its cloud's surface points (model units) and
    the view each came from."""
    import open3d

    from nerfreach.nerf.rendering.rays import look_at_center

    config = config or ExtractConfig()
    voxel = model.field.voxel_size
    points = np.asarray(surface_points, float)
    count = max(3, int(round(MIN_VIEW_FRACTION * len(model.cameras.fx))))
    agreed = _multi_view(points, np.asarray(views), 2.0 * voxel, count)
    details: dict = {"surface_points": int(len(points)), "multi_view_points": int(agreed.sum())}
    points = points[agreed]
    if len(points) < 4:
        raise NerfreachError(
            f"model directory {model.model_dir}: the views agree on fewer than 4 surface points "
            "(train longer, or give --crop)"
        )
    thinned = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    points = np.asarray(thinned.voxel_down_sample(voxel).points)
    cameras = np.asarray(model.cameras.camera_to_world)[:, :3, 3]
    seeds = np.vstack([central_hits(model), look_at_center(model.cameras)[None]])
    details["central_hits"] = int(len(seeds) - 1)
    planes = []
    distance = PLANE_DISTANCE_VOXELS * voxel
    for _ in range(MAX_SUPPORTS):
        support = _support(points, cameras, distance, config)
        if support is None:
            break
        normal, offset, inliers = support
        cosine = np.cos(np.radians(SUPPORT_MIN_ANGLE_DEG))
        if any(abs(float(np.dot(normal, plane[:3]))) > cosine for plane in planes):
            break
        planes.append((*normal.tolist(), offset + distance))
        details[f"plane_{len(planes)}_inliers"] = int(len(inliers))
        points = points[points @ normal >= offset + distance]
    eps = CLUSTER_EPS_VOXELS * voxel
    labels = _clusters(points, eps)
    kept = _grow_object(points, labels, seeds, eps)
    if kept.size == 0:
        raise NerfreachError(
            f"model directory {model.model_dir}: nothing stands out of the supports near where "
            "the cameras look (give --crop)"
        )
    inside = np.isin(labels, kept)
    details.update(
        {
            "clusters": int(labels.max() + 1),
            "clusters_kept": int(kept.size),
            "object_points": int(inside.sum()),
        }
    )
    if planes:
        details["support_gap"] = distance
    pad = (NEAR_VOXELS + config.crop_padding_voxels) * voxel  # the near points fit inside
    bounded = [points[inside]]
    for *normal, cut in planes:  # the object reaches down to its supports: so does the box
        normal = np.asarray(normal)
        bounded.append(
            points[inside] - np.outer(points[inside] @ normal - (cut - distance), normal)
        )
    bounded = np.vstack(bounded)
    lower, upper = bounded.min(axis=0) - pad, bounded.max(axis=0) + pad
    return CropBox(
        center=(lower + upper) / 2,
        rotation=(0.0, 0.0, 0.0),
        scale=upper - lower,
        planes=tuple(planes),
        near=points[inside],
        near_distance=NEAR_VOXELS * voxel,
        method="automatic scene crop (supports facing the cameras removed, the surfaces "
        "around the look-at point)",
        details=details,
    )
