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
        image = base * (0.6 + 0.6 * _noise(generator, size)[..., None])
        angle = generator.uniform(0, np.pi)
        stripes = np.sin(40.0 * (rows * np.cos(angle) + cols * np.sin(angle)))
        image = image * (0.9 + 0.1 * stripes[..., None])
    for _ in range(60 if kind != "floor" else 25):  # blobs and boxes of random colours
        centre = generator.uniform(0.05, 0.95, 2)
        radius = generator.uniform(0.01, 0.07)
        colour = generator.uniform(0.0, 1.0, 3)
        if generator.uniform() < 0.5:
            inside = (rows - centre[0]) ** 2 + (cols - centre[1]) ** 2 < radius**2
        else:
            inside = (np.abs(rows - centre[0]) < radius) & (
                np.abs(cols - centre[1]) < radius * generator.uniform(0.3, 3.0)
            )
        image[inside] = colour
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
) -> Path:
    """Writes the room OBJ at ``path`` (with ``.mtl`` and ``_texture.png`` beside it).

    Args:
        path: the ``.obj`` file to write.
        centre: (3,) the room's centre.
        half_extents: (3,) half sizes along x, y, z (metres).
        seed: seeds the texture.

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
    for corners, _, _ in faces:
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in corners]
    for _, _, normal in faces:
        lines.append("vn {} {} {}".format(*normal))
    inset = 2.0 / (3 * _TILE)  # keep samples inside the tile
    for _, (row, column), _ in faces:
        u0, u1 = column / 3 + inset, (column + 1) / 3 - inset
        v1, v0 = 1 - row / 2 - inset, 1 - (row + 1) / 2 + inset  # OBJ v runs bottom-up
        lines += [f"vt {u0:.6f} {v0:.6f}", f"vt {u1:.6f} {v0:.6f}"]
        lines += [f"vt {u1:.6f} {v1:.6f}", f"vt {u0:.6f} {v1:.6f}"]
    for face in range(len(faces)):
        a, b, c, d = (4 * face + k + 1 for k in range(4))
        n = face + 1
        lines.append(f"f {a}/{a}/{n} {b}/{b}/{n} {c}/{c}/{n}")
        lines.append(f"f {a}/{a}/{n} {c}/{c}/{n} {d}/{d}/{n}")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
