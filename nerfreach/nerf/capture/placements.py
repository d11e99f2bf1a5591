"""Placements: where a captured object rests in the room, what it touches, and the cameras.

Real objects touch their surroundings (DESIGN sec. 5c), so a capture's ground truth for a
scene-level field and its crop needs the object on a support. A placement puts the object

- ``floating``: in the middle of the room, cameras on the whole sphere (the default);
- ``floor``: its lowest point on the room's floor (the room is moved so), cameras above;
- ``table``: on a wooden table (a slab and four legs) whose top face touches the object's
  lowest point and reaches :data:`TABLE_HALF_SIZE` object radii out; the floor below;
- ``wall``: its back (its lowest y) against the room's -y wall, cameras in front;
- ``cushion``: sunk by :data:`CUSHION_SINK` of its size into a low, wide, bumpy cushion
  on the floor (a heightfield over a superellipse, with a flat-bottomed dent under it).

The object never moves: everything is in the mesh's frame (the dataset's frame, z up). A
support plane is ``{x : normal . x = offset}``, its normal pointing to the free side (where
the object and the cameras are). The supports that are not the room (table, cushion) are
:class:`SupportMesh` es with a procedural, seeded texture (wood grain, fabric), written as
textured OBJs by :func:`write_support`; the capture rig renders them as background.

Cameras keep :func:`~nerfreach.nerf.capture.views.sphere_directions`' lattice: its heights, which
are equal-area bands on the sphere, are mapped affinely onto a spherical zone (the band of
elevations between two angles over the support's plane), which keeps the bands equal-area
(Archimedes) and the count exact.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_text
from nerfreach.nerf.capture.support_textures import fabric_texture, wood_texture
from nerfreach.nerf.capture.views import bounding_sphere, sphere_directions

__all__ = [
    "PLACEMENTS",
    "Placement",
    "SupportMesh",
    "SupportPlane",
    "band_directions",
    "plan_placement",
    "write_support",
]

PLACEMENTS = ("floating", "floor", "table", "wall", "cushion")
"""The named placements; ``floating`` is the capture without a support."""

ELEVATIONS_DEG = (10.0, 70.0)
"""Camera elevations over a horizontal support (floor, table, cushion), in degrees."""
WALL_ANGLES_DEG = (30.0, 90.0)
"""Camera angles over the wall's plane, in degrees (90: straight in front); from lower down
the wall would be seen too obliquely to fill the view behind the object."""

TABLE_HALF_SIZE = (4.0, 3.0)
"""The table top's half extents along x and y, in object radii."""
TABLE_THICKNESS = 0.12
"""The table top's thickness, in object radii."""
TABLE_LEG = 0.25
"""The legs' square side, in object radii (set in by as much from the top's corners)."""
TABLE_HEIGHT = 0.9
"""The table top's height over the floor, in camera distances."""

CUSHION_HALF_SIZE = (3.2, 2.6)
"""The cushion's footprint half axes along x and y, in object radii."""
CUSHION_THICKNESS = 0.5
"""The cushion's thickness, in object radii."""
CUSHION_SINK = 0.02
"""How deep the object's lowest point sits below the cushion's surface, as a fraction of the
object's largest bounding-box extent."""
CUSHION_DENT = 0.06
"""The depth of the dent the object presses into the cushion, in object radii (at most a
quarter of the object's height over its lowest point, so the rim hides nothing)."""


@dataclass(frozen=True)
class SupportPlane:
    """A plane of the scene in the dataset's frame."""

    name: str
    """``floor``, ``table_top``, ``wall`` or ``cushion``."""
    normal: tuple[float, float, float]
    """Unit normal, towards the free side (the object's and cameras' side)."""
    offset: float
    """The plane is ``normal . x = offset`` (metres)."""
    touches_object: bool
    """Whether the object rests on (or against, or in) this plane."""

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distances of (N, 3) points (positive on the free side)."""
        return np.asarray(points, float) @ np.asarray(self.normal) - self.offset


@dataclass(frozen=True)
class SupportMesh:
    """A textured support mesh (outward faces, smooth normals, one texture)."""

    name: str
    """The file stem it is written under (``table``, ``cushion``)."""
    vertices: np.ndarray
    """(V, 3) positions in metres."""
    triangles: np.ndarray
    """(F, 3) vertex indices, counter-clockwise seen from outside."""
    uvs: np.ndarray
    """(V, 2) texture coordinates in [0, 1] (v up, as OBJ)."""
    normals: np.ndarray
    """(V, 3) unit vertex normals."""
    texture: np.ndarray
    """(H, W, 3) uint8 texture image (row 0 at v = 1)."""


@dataclass(frozen=True)
class Placement:
    """The object's placement: the room around it, its supports and the camera directions."""

    name: str
    """One of :data:`PLACEMENTS`."""
    room_centre: np.ndarray
    """(3,) the room's centre."""
    room_half_extents: np.ndarray
    """(3,) the room's half sizes."""
    directions: np.ndarray
    """(N, 3) unit directions from the object's centre to the cameras."""
    planes: tuple[SupportPlane, ...]
    """The planes the object touches, then the room's floor when it does not touch it."""
    supports: tuple[SupportMesh, ...]
    """The support meshes other than the room."""
    sink: float
    """How deep the object sits below its support's surface (metres; cushion only)."""
    camera_axis: tuple[float, float, float]
    """The support's normal the camera angles are measured from."""
    camera_angles_deg: tuple[float, float]
    """The cameras' lowest and highest angle over the support's plane."""

    def clipping_range(self, eyes: np.ndarray, near: float, far: float) -> tuple[float, float]:
        """(near, far) widened so that cameras at ``eyes`` (N, 3) clip nothing of the room
        (its farthest corner) or of the support the object touches (a quarter of the
        cameras' least height over its plane)."""
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
        corners = self.room_centre + signs * self.room_half_extents
        reach = float(np.linalg.norm(eyes[:, None] - corners[None], axis=-1).max())
        for plane in self.planes:
            if plane.touches_object:
                near = min(near, 0.25 * float(plane.signed_distance(eyes).min()))
        return near, max(far, 1.1 * reach)

    def to_json(self) -> dict:
        """The ``placement.json`` record (dataset frame)."""
        return {
            "placement": self.name,
            "frame": "dataset (the mesh's frame)",
            "planes": [
                {
                    "name": plane.name,
                    "normal": list(plane.normal),
                    "offset": float(plane.offset),
                    "touches_object": plane.touches_object,
                }
                for plane in self.planes
            ],
            "sink_m": float(self.sink),
            "supports": [
                {
                    "name": support.name,
                    "bounds_min": support.vertices.min(axis=0).tolist(),
                    "bounds_max": support.vertices.max(axis=0).tolist(),
                }
                for support in self.supports
            ],
            "room_centre": np.asarray(self.room_centre).tolist(),
            "room_half_extents_m": np.asarray(self.room_half_extents).tolist(),
            "camera_axis": list(self.camera_axis),
            "camera_angles_deg": list(self.camera_angles_deg),
        }


def band_directions(count: int, seed: int, axis, low_deg: float, high_deg: float) -> np.ndarray:
    """(count, 3) unit vectors quasi-uniform on the zone ``low <= angle over the plane
    normal to axis <= high`` (degrees): :func:`sphere_directions` with its heights mapped
    affinely from [-1, 1] onto [sin low, sin high], the azimuths kept."""
    lattice = sphere_directions(count, seed)
    low, high = math.sin(math.radians(low_deg)), math.sin(math.radians(high_deg))
    height = low + 0.5 * (np.clip(lattice[:, 2], -1.0, 1.0) + 1.0) * (high - low)
    azimuth = np.arctan2(lattice[:, 1], lattice[:, 0])
    ring = np.sqrt(np.maximum(0.0, 1.0 - height**2))
    local = np.column_stack([ring * np.cos(azimuth), ring * np.sin(azimuth), height])
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = np.cross(axis, helper)
    first /= np.linalg.norm(first)
    second = np.cross(axis, first)
    return local @ np.stack([first, second, axis])


def plan_placement(
    name: str,
    vertices: np.ndarray,
    distance: float,
    room_half_extents: np.ndarray,
    views: int,
    seed: int = 0,
) -> Placement:
    """Places the object (``vertices``, its mesh's) in the room of ``room_half_extents``.

    Args:
        name: one of :data:`PLACEMENTS`.
        vertices: (V, 3) the object's vertices (it stays where it is).
        distance: the cameras' distance from the object's bounding-sphere centre.
        room_half_extents: (3,) the room's half sizes (metres).
        views: the number of camera directions.
        seed: seeds the camera jitter and the supports' shapes and textures.

    Returns:
        The :class:`Placement`.

    Raises:
        NerfreachError: an unknown placement name.
    """
    if name not in PLACEMENTS:
        raise NerfreachError(
            f"capture: placement must be one of {', '.join(PLACEMENTS)}, got {name!r}"
        )
    vertices = np.asarray(vertices, float)
    centre, radius = bounding_sphere(vertices)
    low = vertices.min(axis=0)
    half = np.asarray(room_half_extents, float)
    up = (0.0, 0.0, 1.0)
    room_centre = centre.copy()
    floor = SupportPlane("floor", up, float(centre[2] - half[2]), False)
    axis, angles, supports, sink = up, ELEVATIONS_DEG, (), 0.0
    if name == "floating":
        planes: tuple[SupportPlane, ...] = (floor,)
        angles = (-90.0, 90.0)
    elif name == "wall":
        axis, angles = (0.0, 1.0, 0.0), WALL_ANGLES_DEG
        room_centre[1] = low[1] + half[1]
        planes = (SupportPlane("wall", axis, float(low[1]), True), floor)
    elif name == "floor":
        room_centre[2] = low[2] + half[2]
        planes = (SupportPlane("floor", up, float(low[2]), True),)
    elif name == "table":
        height = low[2] - TABLE_HEIGHT * distance
        room_centre[2] = height + half[2]
        planes = (
            SupportPlane("table_top", up, float(low[2]), True),
            SupportPlane("floor", up, float(height), False),
        )
        supports = (_table(centre, radius, low[2], height, seed),)
    else:  # cushion
        cushion, sink, height = _cushion(vertices, centre, radius, seed)
        room_centre[2] = height + half[2]
        planes = (
            SupportPlane("cushion", up, float(low[2] + sink), True),
            SupportPlane("floor", up, float(height), False),
        )
        supports = (cushion,)
    directions = (
        sphere_directions(views, seed)
        if name == "floating"
        else band_directions(views, seed, axis, *angles)
    )
    return Placement(name, room_centre, half, directions, planes, supports, sink, axis, angles)


# ------------------------------------------------------------------------------ meshes


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals."""
    corners = vertices[triangles]
    face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)


def _box_faces(lo, hi, uv_of, subdivisions: int = 6):
    """The six outward faces of the box ``lo``..``hi`` as separate subdivided grids:
    (vertices, triangles, uvs, normals); ``uv_of(points, axis)`` gives their texture
    coordinates on a face normal to ``axis``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    steps = np.linspace(0.0, 1.0, subdivisions + 1)
    s, t = (grid.reshape(-1) for grid in np.meshgrid(steps, steps))
    width = subdivisions + 1
    quads = np.array([(i * width + j) for i in range(subdivisions) for j in range(subdivisions)])
    base = np.concatenate(
        [
            np.column_stack([quads, quads + 1, quads + width + 1]),
            np.column_stack([quads, quads + width + 1, quads + width]),
        ]
    )
    vertices, triangles, uvs, normals = [], [], [], []
    for axis in range(3):
        i, j = (axis + 1) % 3, (axis + 2) % 3
        for sign in (1.0, -1.0):
            first, second = (i, j) if sign > 0 else (j, i)
            corner = lo.copy()
            corner[axis] = hi[axis] if sign > 0 else lo[axis]
            points = np.repeat(corner[None], len(s), axis=0)
            points[:, first] += s * (hi[first] - lo[first])
            points[:, second] += t * (hi[second] - lo[second])
            triangles.append(base + sum(len(v) for v in vertices))
            vertices.append(points)
            uvs.append(uv_of(points, axis))
            normal = np.zeros(3)
            normal[axis] = sign
            normals.append(np.repeat(normal[None], len(points), axis=0))
    return (np.concatenate(part) for part in (vertices, triangles, uvs, normals))


def _table(centre, radius: float, top: float, floor: float, seed: int) -> SupportMesh:
    """A wooden table: a slab whose top face is at ``top`` and four legs to ``floor``."""
    half = np.asarray(TABLE_HALF_SIZE) * radius
    x0, y0 = centre[0] - half[0], centre[1] - half[1]
    span = 2.0 * half[0]
    top_share = half[1] / half[0]  # the top's share of the texture's height
    bottom = top - TABLE_THICKNESS * radius

    def uv_of(points: np.ndarray, axis: int) -> np.ndarray:
        u = (points[:, 1] - y0) / span if axis == 0 else (points[:, 0] - x0) / span
        if axis == 2:  # the top and the underside: the planks
            return np.column_stack([u, (points[:, 1] - y0) / span])
        rise = (points[:, 2] - floor) / (top - floor)  # sides and legs: the strip above
        return np.column_stack([u, top_share + 0.01 + (0.98 - top_share) * rise])

    boxes = [((x0, y0, bottom), (x0 + 2 * half[0], y0 + 2 * half[1], top))]
    leg = TABLE_LEG * radius
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            cx = centre[0] + sx * (half[0] - 1.5 * leg)
            cy = centre[1] + sy * (half[1] - 1.5 * leg)
            boxes.append(
                ((cx - leg / 2, cy - leg / 2, floor), (cx + leg / 2, cy + leg / 2, bottom))
            )
    parts = [list(_box_faces(lo, hi, uv_of)) for lo, hi in boxes]
    offsets = np.cumsum([0] + [len(part[0]) for part in parts[:-1]])
    vertices = np.concatenate([part[0] for part in parts])
    triangles = np.concatenate(
        [part[1] + offset for part, offset in zip(parts, offsets, strict=True)]
    )
    uvs = np.clip(np.concatenate([part[2] for part in parts]), 0.0, 1.0)
    normals = np.concatenate([part[3] for part in parts])
    texture = wood_texture(np.random.default_rng([seed, 1]), top_share)
    return SupportMesh("table", vertices, triangles.astype(np.int64), uvs, normals, texture)


_CUSHION_RINGS, _CUSHION_SEGMENTS = 32, 96


def _cushion(vertices, centre, radius: float, seed: int) -> tuple[SupportMesh, float, float]:
    """The cushion under the object: (mesh, sink, floor height).

    Its top is a heightfield over a superellipse footprint centred under the object: a
    flat-bottomed dent (a super-Gaussian wider than the object's contact footprint) whose
    bottom is ``sink`` above the object's lowest point, a raised rim around it, smooth bumps
    away from it (never below the dent's bottom), and edges rounded down to the floor. A
    polar grid puts one vertex under the object's centre.
    """
    generator = np.random.default_rng([seed, 2])
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    sink = CUSHION_SINK * float(np.max(high - low))
    dent_bottom = low[2] + sink
    relief = min(CUSHION_DENT * radius, 0.25 * (centre[2] - low[2]))
    contact = vertices[vertices[:, 2] <= low[2] + 0.1 * (high[2] - low[2])]
    footprint = max(float(np.max(np.hypot(*(contact[:, :2] - centre[:2]).T))), 0.3 * radius)
    width = 1.8 * footprint
    floor = dent_bottom + relief - CUSHION_THICKNESS * radius
    waves = generator.normal(size=(6, 2))
    waves *= (2.0 * math.pi / (radius * generator.uniform(1.0, 2.5, 6)))[:, None] / np.linalg.norm(
        waves, axis=1, keepdims=True
    )
    phases = generator.uniform(0.0, 2.0 * math.pi, 6)

    def surface(x: np.ndarray, y: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The top's height: the dent's floor, its raised rim, bumps in [0, relief] away."""
        squeeze = (np.hypot(x - centre[0], y - centre[1]) / width) ** 4
        away = 1.0 - np.exp(-squeeze)
        rim = 0.5 * relief * math.e * squeeze * np.exp(-squeeze)  # peaks at the dent's edge
        bumps = 0.5 + 0.5 * np.cos(np.column_stack([x, y]) @ waves.T + phases).mean(axis=1)
        level = dent_bottom + relief * (1.0 + bumps) * away + rim
        return floor + (level - floor) * (1.0 - s**6) ** (1.0 / 6.0)

    half = np.asarray(CUSHION_HALF_SIZE) * radius
    angle = np.linspace(0.0, 2.0 * math.pi, _CUSHION_SEGMENTS, endpoint=False)
    rim = (np.abs(np.cos(angle) / half[0]) ** 4 + np.abs(np.sin(angle) / half[1]) ** 4) ** -0.25
    t = np.arange(1, _CUSHION_RINGS + 1) / _CUSHION_RINGS
    s = np.repeat(1.0 - (1.0 - t) ** 1.6, _CUSHION_SEGMENTS)  # rings denser at the edge
    x = centre[0] + s * np.tile(rim * np.cos(angle), _CUSHION_RINGS)
    y = centre[1] + s * np.tile(rim * np.sin(angle), _CUSHION_RINGS)
    x, y, s = np.r_[centre[0], x], np.r_[centre[1], y], np.r_[0.0, s]
    top = np.column_stack([x, y, surface(x, y, s)])
    outer = top[-_CUSHION_SEGMENTS:] * [1.0, 1.0, 0.0] + [0.0, 0.0, floor]
    points = np.concatenate([top, outer, [[centre[0], centre[1], floor]]])
    j = np.arange(_CUSHION_SEGMENTS)
    k = (j + 1) % _CUSHION_SEGMENTS
    faces = [np.column_stack([np.zeros_like(j), 1 + j, 1 + k])]
    for ring in range(_CUSHION_RINGS - 1):
        inner, out = 1 + ring * _CUSHION_SEGMENTS, 1 + (ring + 1) * _CUSHION_SEGMENTS
        faces.append(np.column_stack([inner + j, out + j, out + k]))
        faces.append(np.column_stack([inner + j, out + k, inner + k]))
    first = len(top)
    faces.append(np.column_stack([np.full_like(j, len(points) - 1), first + k, first + j]))
    triangles = np.concatenate(faces).astype(np.int64)
    uvs = np.column_stack(
        [(points[:, 0] - centre[0] + half[0]), (points[:, 1] - centre[1] + half[1])]
    ) / (2.0 * half[0])
    texture = fabric_texture(generator)
    mesh = SupportMesh(
        "cushion", points, triangles, uvs, _vertex_normals(points, triangles), texture
    )
    return mesh, sink, floor


def write_support(support: SupportMesh, path: str | os.PathLike) -> Path:
    """Writes ``support`` as a textured OBJ at ``path`` (``.mtl`` and ``_texture.png``
    beside it), which Drake's ``RenderEngineVtk`` renders with its texture."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    texture_name = f"{path.stem}_texture.png"
    Image.fromarray(support.texture).save(path.parent / texture_name)
    atomic_write_text(
        path.with_suffix(".mtl"),
        f"newmtl {support.name}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {texture_name}\n",
    )
    lines = [f"mtllib {path.with_suffix('.mtl').name}", f"usemtl {support.name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in support.vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in support.uvs]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in support.normals]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in support.triangles + 1]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
