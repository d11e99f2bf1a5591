"""Capture: render a mesh from cameras on a sphere into a nerfstudio dataset.

The math of the rig lives here (view directions on the sphere, look-at poses, the camera
distance that fits the object in the view, OpenGL <-> Drake camera axes); the Drake
wiring (SceneGraph, RenderEngineVtk, RgbdSensors) and the capture itself
(``capture_dataset``, ``capture_dataset_at_poses``) live in :mod:`nerfreach.diagrams.capture`.

Camera axes. Drake cameras: x right, y down, z forward (the viewing direction). OpenGL
(nerfstudio, Blender): x right, y up, the camera looks along -z. So
``X_WC_opengl = X_WC_drake @ diag(1, -1, -1, 1)`` (and back: the same matrix).

Pixels. nerfstudio puts the centre of the top-left pixel at (0.5, 0.5): the ray of pixel
(row r, column c) has direction ((c + 0.5 - cx) / fx, -(r + 0.5 - cy) / fy, -1) in OpenGL
camera axes, and a centred camera has ``cx = w / 2``. Drake's ``CameraInfo`` documentation
puts that pixel centre at (0, 0), which would make ``cx = center_x + 0.5``; but Drake 1.51's
``RenderEngineVtk`` renders pixel (r, c) along ((c + 0.5 - center_x) / fx, ...), measured
by ray casting against the mesh (``tests/nerf/test_capture.py``: zero silhouette
mismatches with ``center_x = cx``, about a third of the silhouette off by one pixel with
``center_x = cx - 0.5``). So the rig is given ``center_x = cx``, ``center_y = cy``.
"""

from __future__ import annotations

import math

import numpy as np

from nerfreach.errors import NerfreachError

__all__ = [
    "BACKGROUNDS",
    "DEFAULT_FIELD_OF_VIEW_DEG",
    "DEFAULT_HEIGHT",
    "DEFAULT_VIEWS",
    "DEFAULT_WIDTH",
    "OPENGL_FROM_DRAKE_CAMERA",
    "bounding_sphere",
    "camera_distance",
    "focal_length_for",
    "look_at",
    "orbit_poses",
    "opengl_to_drake",
    "sphere_directions",
    "sphere_poses",
]

BACKGROUNDS = ("white", "room")
"""Named backgrounds: a plain white one (RGBA images with alpha and depth), or a textured
room around the object (RGB only: no alpha, no depth, as a real capture)."""

DEFAULT_VIEWS = 48
"""Number of views a capture renders unless told otherwise."""

DEFAULT_WIDTH = 128
"""Image width of a capture, pixels."""

DEFAULT_HEIGHT = 128
"""Image height of a capture, pixels."""

DEFAULT_FIELD_OF_VIEW_DEG = 40.0
"""Field of view across the smaller image dimension."""

DEFAULT_FILL = 0.9
"""The object's bounding sphere spans at most this fraction of the field of view."""

OPENGL_FROM_DRAKE_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])
"""Flips camera y and z: right-multiplying a Drake camera pose gives the OpenGL pose."""


def opengl_to_drake(camera_to_world: np.ndarray) -> np.ndarray:
    """Camera-to-world in OpenGL axes -> Drake camera axes (works both ways; batched)."""
    return np.asarray(camera_to_world, dtype=float) @ OPENGL_FROM_DRAKE_CAMERA


def bounding_sphere(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere holding every vertex: centre = bounding-box centre, radius = farthest vertex."""
    vertices = np.asarray(vertices, dtype=float)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return centre, float(np.max(np.linalg.norm(vertices - centre, axis=1)))


def focal_length_for(width: int, height: int, field_of_view_deg: float) -> float:
    """The focal length (pixels) giving ``field_of_view_deg`` across the smaller dimension."""
    return 0.5 * min(width, height) / math.tan(math.radians(field_of_view_deg) / 2.0)


def camera_distance(object_radius: float, field_of_view_deg: float, fill: float = DEFAULT_FILL):
    """Distance from the object's centre at which its bounding sphere fills ``fill`` of the view.

    A sphere of radius r seen from distance D subtends a half angle asin(r / D); it spans
    ``fill`` of the field of view when asin(r / D) = fill * fov / 2.
    """
    half_angle = fill * math.radians(field_of_view_deg) / 2.0
    return object_radius / math.sin(half_angle)


def sphere_directions(count: int, seed: int = 0, jitter: float = 0.25) -> np.ndarray:
    """(count, 3) unit vectors quasi-uniform on the sphere (the paper's (theta, phi) views).

    A Fibonacci lattice (equal-area bands in z, golden-angle steps in azimuth), each point
    moved by a seeded random fraction ``jitter`` of the lattice spacing, the whole set then
    turned by a seeded random azimuth. Seed 0 and the same count always give the same set.
    """
    if count < 1:
        raise NerfreachError(f"capture: views must be at least 1, got {count}")
    generator = np.random.default_rng(seed)
    index = np.arange(count) + 0.5
    z = 1.0 - 2.0 * index / count
    azimuth = math.pi * (3.0 - math.sqrt(5.0)) * index
    spacing = math.sqrt(4.0 * math.pi / count)  # typical neighbour distance (radians)
    polar = np.arccos(np.clip(z, -1.0, 1.0))
    polar = polar + jitter * spacing * generator.uniform(-0.5, 0.5, count)
    azimuth = azimuth + jitter * spacing * generator.uniform(-0.5, 0.5, count) / np.maximum(
        np.sin(polar), 0.2
    )
    azimuth = azimuth + generator.uniform(0.0, 2.0 * math.pi)
    polar = np.clip(polar, 0.0, math.pi)
    return np.column_stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
    )


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The OpenGL camera-to-world pose at ``eye`` looking at ``target`` (image up ~ ``up``)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    if abs(float(np.dot(forward, up))) > 0.999 * np.linalg.norm(up):
        up = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    camera_up = np.cross(right, forward)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, camera_up, -forward, eye
    return pose


def sphere_poses(count: int, centre: np.ndarray, distance: float, seed: int = 0) -> np.ndarray:
    """(count, 4, 4) OpenGL camera-to-world poses on a sphere, all looking at ``centre``."""
    centre = np.asarray(centre, dtype=float)
    return np.stack(
        [look_at(centre + distance * d, centre) for d in sphere_directions(count, seed)]
    )


def orbit_poses(
    count: int, centre: np.ndarray, distance: float, elevations_deg=(15.0, 45.0)
) -> np.ndarray:
    """(count, 4, 4) OpenGL poses on rings around ``centre``, looking at it (a walk-around).

    Consecutive views step ``360 / count`` degrees in azimuth and alternate between the
    elevations (degrees above the horizontal plane through ``centre``), as a hand-held
    capture circling an object does.
    """
    if count < 1:
        raise NerfreachError(f"capture: views must be at least 1, got {count}")
    centre = np.asarray(centre, dtype=float)
    poses = []
    for index in range(count):
        azimuth = 2.0 * math.pi * index / count
        elevation = math.radians(elevations_deg[index % len(elevations_deg)])
        direction = np.array(
            [
                math.cos(elevation) * math.cos(azimuth),
                math.cos(elevation) * math.sin(azimuth),
                math.sin(elevation),
            ]
        )
        poses.append(look_at(centre + distance * direction, centre))
    return np.stack(poses)
