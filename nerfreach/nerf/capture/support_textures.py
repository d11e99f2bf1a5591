"""Procedural, seeded textures for the supports a captured object rests on: wood, fabric.

Each is a (H, W, 3) uint8 image whose row 0 is the top of the texture (OBJ's v = 1). Both
carry texture at several scales (grain or weave, knots or printed dots, marks and smooth
noise), as the real surfaces do, so that photos of them have features for structure from
motion; the grain and the weave alone would repeat.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

__all__ = ["fabric_texture", "smooth_noise", "wood_texture"]

TEXTURE_SIZE = 1024
"""The textures' width in pixels."""


def smooth_noise(
    generator: np.random.Generator, height: int, width: int, cells: tuple[int, int]
) -> np.ndarray:
    """(height, width) smooth noise in [0, 1]: a (rows, columns) = ``cells`` grid of uniform
    values resized bicubically."""
    coarse = generator.uniform(0.0, 1.0, cells).astype(np.float32)
    image = np.asarray(Image.fromarray(coarse, mode="F").resize((width, height), Image.BICUBIC))
    return (image - image.min()) / max(float(np.ptp(image)), 1e-9)


def _octaves(generator, height: int, width: int, scales) -> np.ndarray:
    """The mean of :func:`smooth_noise` at several (rows, columns) grid sizes."""
    return sum(smooth_noise(generator, height, width, cells) for cells in scales) / len(scales)


def _stamp(image, generator, count: int, radii, colour_of, opacity: float, aspect=1.0) -> None:
    """Paints ``count`` round (or, with ``aspect`` != 1, stretched) blobs into ``image``."""
    height, width = image.shape[:2]
    for _ in range(count):
        radius = generator.uniform(*radii) * width
        stretch = generator.uniform(*aspect) if isinstance(aspect, tuple) else aspect
        row, col = generator.uniform(0, height), generator.uniform(0, width)
        r0, r1 = int(max(row - radius, 0)), int(min(row + radius + 1, height))
        c0, c1 = int(max(col - radius * stretch, 0)), int(min(col + radius * stretch + 1, width))
        rows, cols = np.mgrid[r0:r1, c0:c1]
        inside = ((rows - row) / radius) ** 2 + ((cols - col) / (radius * stretch)) ** 2 < 1.0
        window = image[r0:r1, c0:c1]
        window[inside] = (1.0 - opacity) * window[inside] + opacity * colour_of(generator)


def wood_texture(generator: np.random.Generator, top_share: float = 0.75) -> np.ndarray:
    """A table's wood: planks along u with waving grain, knots, stains and scratches.

    Args:
        generator: the random source.
        top_share: the share of the texture's height the table top uses (its planks are
            spread over that share; the rest, the sides and legs, continues the grain).
    """
    size = TEXTURE_SIZE
    rows, cols = np.mgrid[0:size, 0:size] / size
    planks = 6
    across = (1.0 - rows) / max(top_share, 1e-3) * planks  # plank coordinate (v up)
    plank = np.clip(np.floor(across), 0, 2 * planks).astype(int)
    local = across - np.floor(across)
    warp = _octaves(generator, size, size, ((6, 2), (24, 6)))
    phase = generator.uniform(0.0, 1.0, 2 * planks + 1)[plank]
    rings = 0.5 + 0.5 * np.sin(2.0 * np.pi * (14.0 * local + 3.0 * warp + phase))
    streaks = _octaves(generator, size, size, ((96, 6), (256, 16)))
    tone = generator.uniform(0.82, 1.12, 2 * planks + 1)[plank]
    value = tone * (0.62 + 0.35 * streaks - 0.32 * rings**3)
    value = np.where((local < 0.006) | (local > 0.994), 0.35, value)  # the seams
    dark, light = np.array([0.36, 0.21, 0.11]), np.array([0.80, 0.58, 0.36])
    image = dark + (light - dark) * np.clip(value, 0.0, 1.2)[..., None]
    for _ in range(7):  # knots: dark ellipses with rings
        centre = generator.uniform(0.05, 0.95, 2)
        axes = generator.uniform(0.008, 0.025) * np.array([1.0, generator.uniform(1.6, 3.0)])
        r0, r1 = (int(np.clip((centre[0] + k * 3 * axes[0]) * size, 0, size)) for k in (-1, 1))
        c0, c1 = (int(np.clip((centre[1] + k * 3 * axes[1]) * size, 0, size)) for k in (-1, 1))
        d = np.hypot(
            (rows[r0:r1, c0:c1] - centre[0]) / axes[0], (cols[r0:r1, c0:c1] - centre[1]) / axes[1]
        )
        shade = np.where(d < 1, 0.45, 1.0 - 0.25 * np.exp(-(d - 1)) * (0.5 + 0.5 * np.cos(6 * d)))
        image[r0:r1, c0:c1] *= shade[..., None]
    _stamp(image, generator, 40, (0.004, 0.015), lambda g: g.uniform(0.15, 0.5, 3), 0.25)
    _stamp(image, generator, 120, (0.001, 0.004), lambda g: g.uniform(0.0, 1.0, 3), 0.8)
    _stamp(image, generator, 60, (0.0008, 0.0015), lambda g: 0.85, 0.5, aspect=(8.0, 30.0))
    image = image + generator.normal(0.0, 0.02, image.shape)
    return np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)


def fabric_texture(generator: np.random.Generator) -> np.ndarray:
    """A cushion's fabric: a woven plaid with a printed pattern of small round motifs."""
    size = TEXTURE_SIZE
    rows, cols = np.mgrid[0:size, 0:size]
    base = generator.uniform(0.35, 0.75, 3)
    image = np.repeat(base[None, None], size, axis=0).repeat(size, axis=1)
    for coordinate in (rows, cols):  # the plaid: two stripe sets in each direction
        for period, share in ((generator.uniform(90, 140), 0.3), (generator.uniform(30, 50), 0.15)):
            stripe = ((coordinate / period + generator.uniform()) % 1.0) < share
            image[stripe] = 0.5 * image[stripe] + 0.5 * generator.uniform(0.1, 0.9, 3)
    weave = 0.5 + 0.5 * np.sin(np.pi * rows / 3.0) * np.sin(np.pi * cols / 3.0)
    image *= (0.88 + 0.12 * weave)[..., None]
    image *= (0.75 + 0.45 * _octaves(generator, size, size, ((4, 4), (16, 16), (64, 64))))[
        ..., None
    ]
    _stamp(image, generator, 220, (0.004, 0.012), lambda g: g.uniform(0.05, 0.95, 3), 0.85)
    _stamp(image, generator, 600, (0.001, 0.003), lambda g: g.uniform(0.0, 1.0, 3), 0.7)
    image = image + generator.normal(0.0, 0.025, image.shape)
    return np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)
