"""A textured room for captures with a background: a box of walls, floor and ceiling.

The room is one OBJ (faces pointing inwards, one material, one texture atlas) with an MTL
and a PNG written beside it. Its texture is procedural and seeded: tiles on the floor,
a busy pattern of blobs, stripes and multi-scale noise on the walls and the ceiling, so that
photos of it have the texture a real room has (and that structure from motion finds
features in).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

from nerfreach.io_utils import atomic_write_text

__all__ = ["ROOM_SIZE_FACTOR", "room_texture", "write_room"]

ROOM_SIZE_FACTOR = (2.0, 1.7, 1.4)
"""The room's half extents along x, y, z, in units of the camera distance."""

_TILE = 512
"""The atlas holds 3 x 2 tiles of this many pixels: floor, ceiling, then the four walls."""


def _noise(generator: np.random.Generator, size: int, scales=(4, 16, 64)) -> np.ndarray:
    """Multi-scale smooth noise in [0, 1] of shape (size, size)."""
    total = np.zeros((size, size))
    for cells in scales:
        coarse = generator.uniform(0.0, 1.0, (cells, cells))
        total += ndimage.zoom(coarse, size / cells, order=3, mode="grid-wrap")[:size, :size] / len(
            scales
        )
    return (total - total.min()) / max(float(np.ptp(total)), 1e-9)


def _tile(generator: np.random.Generator, kind: str) -> np.ndarray:
    """One face's (T, T, 3) float texture."""
    size = _TILE
    rows, cols = np.mgrid[0:size, 0:size] / size
    if kind == "floor":
        checker = ((np.floor(rows * 8) + np.floor(cols * 8)) % 2)[..., None]
        dark, light = np.array([0.45, 0.32, 0.22]), np.array([0.80, 0.68, 0.50])
        image = dark + (light - dark) * checker
        image = image * (0.75 + 0.5 * _noise(generator, size)[..., None])
    else:
        base = generator.uniform(0.35, 0.85, 3)
        image = base * (0.5 + 0.8 * _noise(generator, size, (4, 16, 64, 128))[..., None])
    count = 60 if kind != "floor" else 25
    radii = np.concatenate(
        [generator.uniform(0.02, 0.07, count), generator.uniform(0.004, 0.015, 12 * count)]
    )
    for radius in radii:  # blobs and boxes of random colours, large and small
        centre = generator.uniform(0.02, 0.98, 2)
        colour = generator.uniform(0.0, 1.0, 3)
        round_blob = generator.uniform() < 0.5
        aspect = 1.0 if round_blob else generator.uniform(0.3, 3.0)
        r0, r1 = (int(np.clip((centre[0] + k * radius) * size, 0, size)) for k in (-1, 1))
        c0, c1 = (int(np.clip((centre[1] + k * radius * aspect) * size, 0, size)) for k in (-1, 1))
        window_rows, window_cols = rows[r0 : r1 + 1, c0 : c1 + 1], cols[r0 : r1 + 1, c0 : c1 + 1]
        if round_blob:
            inside = (window_rows - centre[0]) ** 2 + (window_cols - centre[1]) ** 2 < radius**2
        else:
            inside = (np.abs(window_rows - centre[0]) < radius) & (
                np.abs(window_cols - centre[1]) < radius * aspect
            )
        image[r0 : r1 + 1, c0 : c1 + 1][inside] = colour
    image = image + generator.normal(0.0, 0.03, image.shape)
    return np.clip(image, 0.0, 1.0)


def room_texture(seed: int = 0) -> np.ndarray:
    """The (2 T, 3 T, 3) uint8 texture atlas: top row floor, ceiling, wall -x; bottom row
    walls +x, -y, +y."""
    generator = np.random.default_rng(seed)
    kinds = ["floor", "ceiling", "wall", "wall", "wall", "wall"]
    tiles = [_tile(generator, kind) for kind in kinds]
    atlas = np.concatenate(
        [np.concatenate(tiles[:3], axis=1), np.concatenate(tiles[3:], axis=1)], axis=0
    )
    return np.round(atlas * 255.0).astype(np.uint8)


def write_room(
    path: str | os.PathLike,
    centre: np.ndarray,
    half_extents: np.ndarray,
    seed: int = 0,
    subdivisions: int = 16,
) -> Path:
    """Writes the room OBJ at ``path`` (with ``.mtl`` and ``_texture.png`` beside it).

    Args:
        path: the ``.obj`` file to write.
        centre: (3,) the room's centre.
        half_extents: (3,) half sizes along x, y, z (metres).
        seed: seeds the texture.
        subdivisions: each face is a grid of ``subdivisions`` x ``subdivisions`` quads (small
            triangles keep the renderer's texture interpolation and clipping exact enough).

    Returns:
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    centre = np.asarray(centre, float)
    half = np.asarray(half_extents, float)
    texture_name = f"{path.stem}_texture.png"
    Image.fromarray(room_texture(seed)).save(path.parent / texture_name)
    atomic_write_text(
        path.with_suffix(".mtl"),
        f"newmtl room\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {texture_name}\n",
    )
    # Each face: its corner order (counter-clockwise seen from inside) and its atlas tile.
    lo, hi = centre - half, centre + half
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    faces = [  # corners, atlas tile (row, column), inward normal
        ([(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0)], (0, 0), (0, 0, 1)),  # floor
        ([(x0, y0, z1), (x0, y1, z1), (x1, y1, z1), (x1, y0, z1)], (0, 1), (0, 0, -1)),
        ([(x0, y0, z0), (x0, y1, z0), (x0, y1, z1), (x0, y0, z1)], (0, 2), (1, 0, 0)),
        ([(x1, y0, z0), (x1, y0, z1), (x1, y1, z1), (x1, y1, z0)], (1, 0), (-1, 0, 0)),
        ([(x0, y0, z0), (x0, y0, z1), (x1, y0, z1), (x1, y0, z0)], (1, 1), (0, 1, 0)),
        ([(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)], (1, 2), (0, -1, 0)),
    ]
    lines = [f"mtllib {path.with_suffix('.mtl').name}", "usemtl room"]
    vertices, uvs, triangles = [], [], []
    inset = 2.0 / (3 * _TILE)  # keep samples inside the tile
    steps = np.linspace(0.0, 1.0, subdivisions + 1)
    for face, (corners, (row, column), _) in enumerate(faces):
        a, b, _, d = (np.asarray(corner, float) for corner in corners)
        u0, u1 = column / 3 + inset, (column + 1) / 3 - inset
        v1, v0 = 1 - row / 2 - inset, 1 - (row + 1) / 2 + inset  # OBJ v runs bottom-up
        first = len(vertices)
        for t in steps:  # along a -> d
            for s_ in steps:  # along a -> b
                vertices.append(a + s_ * (b - a) + t * (d - a))
                uvs.append((u0 + s_ * (u1 - u0), v0 + t * (v1 - v0)))
        width = subdivisions + 1
        for i in range(subdivisions):
            for j in range(subdivisions):
                p00 = first + i * width + j + 1  # OBJ indices are 1-based
                p01, p10, p11 = p00 + 1, p00 + width, p00 + width + 1
                n = face + 1
                triangles.append(f"f {p00}/{p00}/{n} {p01}/{p01}/{n} {p11}/{p11}/{n}")
                triangles.append(f"f {p00}/{p00}/{n} {p11}/{p11}/{n} {p10}/{p10}/{n}")
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    lines += ["vn {} {} {}".format(*normal) for _, _, normal in faces]
    lines += triangles
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
