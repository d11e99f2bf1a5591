"""Shared fixtures of the nerf tests: the first hit of rays on triangles (an independent
reference for what the capture rig renders), and an analytic box (with a room around it)
ray-cast into camera datasets without a renderer, whose true geometry is known exactly, so
IoU and coverage have an independent reference."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from nerfreach.nerf.data.dataset import CameraDataset


def first_ray_hits(origin: np.ndarray, directions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Ray parameter t of the first hit of origin + t * direction (inf for a miss)."""
    v0, e1, e2 = (
        triangles[:, 0],
        triangles[:, 1] - triangles[:, 0],
        triangles[:, 2] - triangles[:, 0],
    )
    hits = np.full(len(directions), np.inf)
    for start in range(0, len(directions), 128):
        d = directions[start : start + 128, None, :]
        p = np.cross(d, e2[None])
        determinant = np.sum(p * e1[None], axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = 1.0 / determinant
            offset = origin[None, None, :] - v0[None]
            u = np.sum(offset * p, axis=-1) * inverse
            q = np.cross(offset, e1[None])
            v = np.sum(d * q, axis=-1) * inverse
            t = np.sum(e2[None] * q, axis=-1) * inverse
        valid = (np.abs(determinant) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        hits[start : start + 128] = np.where(valid, t, np.inf).min(axis=1)
    return hits


@pytest.fixture
def first_hits():
    """:func:`first_ray_hits`: ray parameter of each ray's first triangle hit (inf: a miss)."""
    return first_ray_hits


BOX_LOWER = np.array([-0.20, -0.12, -0.08])
BOX_UPPER = np.array([0.20, 0.12, 0.08])
FACE_COLOURS = np.array(
    [
        [0.9, 0.2, 0.2],
        [0.2, 0.8, 0.3],
        [0.2, 0.3, 0.9],
        [0.9, 0.8, 0.2],
        [0.7, 0.3, 0.8],
        [0.2, 0.8, 0.8],
    ]
)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world pose (OpenGL axes) of a camera at ``eye`` looking at ``target``."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0])
    if abs(forward @ up) > 0.99:
        up = np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, true_up, -forward, eye
    return pose


def cast_box(origins, directions):
    """Distance to the box (inf where missed) and the hit face index (0..5)."""
    safe = np.where(np.abs(directions) < 1e-12, 1e-12, directions)
    t0 = (BOX_LOWER - origins) / safe
    t1 = (BOX_UPPER - origins) / safe
    near = np.minimum(t0, t1)
    far = np.maximum(t0, t1)
    t_near, t_far = near.max(axis=1), far.min(axis=1)
    hit = (t_far > t_near) & (t_near > 0)
    axis = near.argmax(axis=1)
    side = (directions[np.arange(len(directions)), axis] < 0).astype(int)  # hits the + face
    return np.where(hit, t_near, np.inf), axis * 2 + side


def orbit_rays(k: int, views: int, size: int, radius: float, z_span: float):
    """View ``k`` of ``views`` on a golden-angle orbit at elevations from 0.85 down by
    ``z_span`` (unit sphere, scaled by ``radius``), looking at the origin: its pose, eye, unit
    pixel-centre ray directions and their lengths before normalising (for z-depth)."""
    golden = np.pi * (3.0 - np.sqrt(5.0))
    focal = 1.1 * size
    rows, cols = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    z = 0.85 - z_span * (k + 0.5) / views
    ring = np.sqrt(1 - z * z)
    eye = radius * np.array([ring * np.cos(golden * k), ring * np.sin(golden * k), z])
    pose = look_at(eye, np.zeros(3))
    x = (cols.ravel() + 0.5 - size / 2) / focal
    y = -(rows.ravel() + 0.5 - size / 2) / focal
    directions = np.stack([x, y, -np.ones_like(x)], axis=1) @ pose[:3, :3].T
    lengths = np.linalg.norm(directions, axis=1)
    return pose, eye, directions / lengths[:, None], lengths


def _orbit_dataset(images, depths, poses, size: int, test_every: int, source: str) -> CameraDataset:
    """The orbit's views as a CameraDataset (every ``test_every``-th view held out)."""
    views = len(poses)
    focal = 1.1 * size
    indices = np.arange(views)
    test = indices[::test_every]
    return CameraDataset(
        images=np.stack(images),
        depths=None if depths is None else np.stack(depths),
        camera_to_world=np.stack(poses),
        fx=np.full(views, focal),
        fy=np.full(views, focal),
        cx=np.full(views, size / 2),
        cy=np.full(views, size / 2),
        width=size,
        height=size,
        train_indices=np.setdiff1d(indices, test),
        test_indices=test,
        ground_truth_mesh=None,
        source=Path(source),
    )


def box_dataset(views: int = 16, size: int = 32, radius: float = 0.75, test_every: int = 8):
    """A CameraDataset of the analytic box: RGBA (checker-textured faces), z-depth, poses."""
    poses, images, depths = [], [], []
    for k in range(views):
        # elevations from above to somewhat below
        pose, eye, directions, lengths = orbit_rays(k, views, size, radius, z_span=1.6)
        origins = np.broadcast_to(eye, directions.shape)
        distance, face = cast_box(origins, directions)
        hit = np.isfinite(distance)
        points = origins + directions * np.where(hit, distance, 0)[:, None]
        checker = (np.floor(points * 20).astype(int).sum(axis=1) % 2) * 0.25 + 0.75
        rgb = FACE_COLOURS[face] * checker[:, None]
        rgba = np.zeros((size * size, 4), np.float32)
        rgba[hit, :3] = rgb[hit]
        rgba[hit, 3] = 1.0
        depth = np.where(hit, distance / lengths, 0.0).astype(np.float32)
        poses.append(pose)
        images.append(rgba.reshape(size, size, 4))
        depths.append(depth.reshape(size, size))
    return _orbit_dataset(images, depths, poses, size, test_every, "<analytic box>")


def box_mesh() -> trimesh.Trimesh:
    """The box as a mesh (the ground truth)."""
    return trimesh.creation.box(
        extents=BOX_UPPER - BOX_LOWER,
        transform=trimesh.transformations.translation_matrix((BOX_LOWER + BOX_UPPER) / 2),
    )


ROOM_LOWER = np.array([-1.5, -1.3, BOX_LOWER[2]])
"""The analytic room: the box rests on its floor; walls and ceiling around it."""
ROOM_UPPER = np.array([1.5, 1.3, 1.6])
ROOM_COLOURS = np.array(
    [
        [0.8, 0.7, 0.5],
        [0.5, 0.6, 0.8],
        [0.6, 0.8, 0.6],
        [0.8, 0.6, 0.7],
        [0.6, 0.5, 0.4],
        [0.9, 0.9, 0.9],
    ]
)


def _exit_room(origins, directions):
    """Distance to the room's inner faces (the rays start inside) and the face index."""
    safe = np.where(np.abs(directions) < 1e-12, 1e-12, directions)
    t0 = (ROOM_LOWER - origins) / safe
    t1 = (ROOM_UPPER - origins) / safe
    far = np.maximum(t0, t1)
    axis = far.argmin(axis=1)
    side = (directions[np.arange(len(directions)), axis] > 0).astype(int)
    return far.min(axis=1), axis * 2 + side


def room_dataset(views: int = 16, size: int = 32, radius: float = 0.75, test_every: int = 8):
    """The box on the floor of a textured room, RGB without alpha or depth (a real capture's
    kind of images), cameras above the floor looking at the box."""
    poses, images = [], []
    for k in range(views):
        pose, eye, directions, _ = orbit_rays(k, views, size, radius, z_span=0.6)
        origins = np.broadcast_to(eye, directions.shape)
        box_distance, face = cast_box(origins, directions)
        room_distance, wall = _exit_room(origins, directions)
        on_box = box_distance < room_distance
        points = origins + directions * np.where(on_box, box_distance, room_distance)[:, None]
        checker = (np.floor(points * 8).astype(int).sum(axis=1) % 2) * 0.35 + 0.65
        fine = (np.floor(points * 20).astype(int).sum(axis=1) % 2) * 0.25 + 0.75
        rgb = np.where(
            on_box[:, None],
            FACE_COLOURS[face] * fine[:, None],
            ROOM_COLOURS[wall] * checker[:, None],
        )
        rgba = np.ones((size * size, 4), np.float32)
        rgba[:, :3] = rgb
        poses.append(pose)
        images.append(rgba.reshape(size, size, 4))
    return _orbit_dataset(images, None, poses, size, test_every, "<analytic room>")


@pytest.fixture(scope="session")
def nerf_box():
    """The analytic box: ``lower``/``upper`` corners, ``mesh()`` (the ground truth),
    ``dataset(...)`` (RGBA and z-depth views of the box alone), ``room_dataset(...)`` (RGB
    views of the box on the floor of a textured room) and ``orbit_rays(...)`` (the views'
    poses and pixel rays)."""
    lower, upper = BOX_LOWER.copy(), BOX_UPPER.copy()
    lower.setflags(write=False)
    upper.setflags(write=False)
    return SimpleNamespace(
        lower=lower,
        upper=upper,
        mesh=box_mesh,
        dataset=box_dataset,
        room_dataset=room_dataset,
        orbit_rays=orbit_rays,
    )
