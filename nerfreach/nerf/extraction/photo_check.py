"""The photo-consistency check: matter that the training views agree on but the hull leaves
out (needs only cameras and images, never ground truth).

Images without alpha carry no silhouette to check a hull against, and the background model
can paint a thin part of the object instead of the field forming it (a purple rotor ring
over a purple floor, with no other sign).
A point on a surface looks the same colour from the views that see it; a point of free space
is a window onto the background, a different part of the room from each view. So grid nodes
well outside the hull on whose colour most of the views agree are matter the field left out
(voxel colouring, Seitz and Dyer, IJCV 1999, run as a test of the hull rather than as a
reconstruction). Occlusion is ignored: a view that sees the node hidden behind something
else merely disagrees, so the test asks for a fraction of the views, not all of them.

Agreement that reaches the faces of the box searched is the background's: a plain floor or
wall agrees wherever one looks through at it, and the object lies inside the box.

What it cannot see: a missing part closer to the hull than ``clearance``, one smaller than
the flag's ``min_nodes``, and anything in front of a plain background (every node there
agrees, joined to the box's faces): the check catches some unsafe hulls, it proves none
safe.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def unexplained_matter(
    A: np.ndarray,
    b: np.ndarray,
    cameras,
    images: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    spacing: float,
    clearance: float,
    tolerance: float = 0.08,
    agreement: float = 0.6,
    min_view_fraction: float = 0.375,
    matter=None,
    min_nodes: int | None = None,
    chunk: int = 65536,
) -> dict:
    """The largest region of photo-consistent grid nodes outside ``{x : A x <= b}`` that does
    not reach the faces of the box searched.

    Args:
        A, b: the hull's facets (unit rows) in the cameras' units, or an outer polytope's
            (fewer facets, faster). A view whose line of sight through a node meets it sees
            the object behind or in front of the node, not the node, and does not count for
            it (above a cup's opening the views from above see its inside, which agrees).
        cameras: the training views' :class:`~nerfreach.nerf.data.cameras.Cameras` (or a
            camera-like object with their fields).
        images: (V, H, W, 3) their images, uint8 or floats in [0, 1].
        lower, upper: (3,) corners of the box searched (the field's box).
        spacing: grid node spacing.
        clearance: only nodes farther than this outside the hull are tested.
        tolerance: two colours agree when no channel differs by more than this (in [0, 1]).
        agreement: a node is consistent when at least this fraction of the views that see
            it agree with the median of their colours.
        min_view_fraction: nodes seen by fewer than this fraction of the views (and at least 4)
            are not tested (the box's corners, seen by few).
        matter: a function of points (K, 3) -> (K,) bool, where the model already holds
            matter (the field's density, including what the crop removed: a floor); nodes
            within ``clearance`` of it are not tested (a surface's neighbours agree too).
        min_nodes: the regions of at least this many nodes are returned whole (None: none).
        chunk: nodes per batch (memory: ``chunk * V * 3`` floats).

    Returns:
        ``{"tested_nodes", "consistent_nodes", "background_nodes", "largest_nodes",
        "largest_centre", "largest_lower", "largest_upper", "spacing", "regions"}``: the
        consistent regions that reach the box's faces are the background's
        (``background_nodes``), the largest of the others is reported (its centre and corners
        None where there is none); ``regions`` is the (K, 3) array of the nodes of every
        region of at least ``min_nodes`` nodes (not JSON: pop it before writing).
    """
    import torch

    from nerfreach.nerf.data.cameras import cameras_of

    cameras = cameras_of(cameras)
    images = np.asarray(images)
    scale = 255.0 if images.dtype == np.uint8 else 1.0
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    axes = [np.arange(lower[i] + spacing / 2, upper[i], spacing) for i in range(3)]
    shape = tuple(len(axis) for axis in axes)
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    A, b = np.asarray(A, float), np.asarray(b, float)
    outside = np.concatenate(  # in chunks: nodes x facets would not fit in memory
        [
            (nodes[start : start + chunk] @ A.T - b).max(axis=1) > clearance
            for start in range(0, len(nodes), chunk)
        ]
    )
    if matter is not None:
        held = np.concatenate(
            [matter(nodes[start : start + chunk]) for start in range(0, len(nodes), chunk)]
        )
        reach = int(np.ceil(clearance / spacing))
        near = ndimage.binary_dilation(
            held.reshape(shape), ndimage.generate_binary_structure(3, 3), iterations=reach
        )
        outside &= ~near.reshape(-1)
    candidates = np.flatnonzero(outside)
    views, height, width = images.shape[:3]
    least_views = max(4, int(np.ceil(min_view_fraction * views)))
    consistent = np.zeros(len(nodes), bool)
    tested = 0
    centres = np.asarray(cameras.camera_to_world)[:, :3, 3]
    sees_hull = []  # per view, the pixels whose ray meets the hull
    for view in range(views):
        origins, directions, _ = cameras.rays(view)
        sees_hull.append(_sight_meets(centres[view], origins + directions, A, b))
    for start in range(0, len(candidates), chunk):
        index = candidates[start : start + chunk]
        points = nodes[index]
        colours = np.full((len(index), views, 3), np.nan, np.float32)
        for view in range(views):
            uv, depth = cameras.project(view, points)
            seen = (
                (depth > 1e-9)
                & (uv[:, 0] >= 0)
                & (uv[:, 0] < width)
                & (uv[:, 1] >= 0)
                & (uv[:, 1] < height)
            )
            rows = np.clip(uv[:, 1], 0, height - 1).astype(int)
            columns = np.clip(uv[:, 0], 0, width - 1).astype(int)
            seen &= ~sees_hull[view][rows * width + columns]
            rows, columns = rows[seen], columns[seen]
            colours[seen, view] = images[view, rows, columns, :3] / scale
        sample = torch.from_numpy(colours)
        median = sample.nanmedian(dim=1).values
        agree = ((sample - median[:, None]).abs().amax(dim=-1) <= tolerance).sum(dim=1)
        seen_by = (~torch.isnan(sample[..., 0])).sum(dim=1)
        enough = seen_by >= least_views
        tested += int(enough.sum())
        fraction = agree.double() / seen_by.clamp_min(1).double()
        consistent[index] = (enough & (fraction >= agreement)).numpy()
    labels, count = ndimage.label(consistent.reshape(shape))
    # agreement that reaches the box's faces is the background's (a plain floor or wall
    # agrees wherever one looks through at it); a part of the object lies inside the box
    faces = np.concatenate(
        [labels.take(end, axis=axis).ravel() for axis in range(3) for end in (0, -1)]
    )
    touching = np.isin(labels, np.unique(faces[faces > 0]))
    labels[touching] = 0
    result = {
        "tested_nodes": tested,
        "consistent_nodes": int(consistent.sum()),
        "background_nodes": int(touching.sum()),
        "largest_nodes": 0,
        "largest_centre": None,
        "largest_lower": None,
        "largest_upper": None,
        "spacing": float(spacing),
    }
    sizes = np.bincount(labels.ravel(), minlength=count + 1)[1:]
    result["regions"] = np.zeros((0, 3))
    if min_nodes is not None:
        large = np.flatnonzero(sizes >= max(1, int(min_nodes))) + 1
        result["regions"] = nodes[np.isin(labels.ravel(), large)]
    if sizes.size and sizes.max() > 0:
        members = nodes[labels.ravel() == int(np.argmax(sizes)) + 1]
        result.update(
            largest_nodes=int(sizes.max()),
            largest_centre=members.mean(axis=0).tolist(),
            largest_lower=members.min(axis=0).tolist(),
            largest_upper=members.max(axis=0).tolist(),
        )
    return result


def _sight_meets(centre: np.ndarray, points: np.ndarray, A: np.ndarray, b: np.ndarray):
    """(K,) bool: does the ray from ``centre`` through each of ``points`` (K, 3) meet
    ``{x : A x <= b}``? Along ``centre + t (p - centre)``, ``t > 0``, facet ``i`` bounds t
    above where ``a_i . (p - centre) > 0`` and below where it is negative."""
    slack = b - A @ centre  # (F,): >= 0 on the facets the camera is inside of
    rate = (points - centre) @ A.T  # (K, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = slack / rate
    upper = np.where(rate > 0, bound, np.inf).min(axis=1)
    lower = np.maximum(np.where(rate < 0, bound, -np.inf).max(axis=1), 0.0)
    parallel_out = ((rate == 0) & (slack < 0)).any(axis=1)
    return (lower <= upper) & ~parallel_out
