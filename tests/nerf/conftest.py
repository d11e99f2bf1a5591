"""Shared fixtures of the nerf tests: the first hit of rays on triangles (an independent
reference for what the capture rig renders)."""

from __future__ import annotations

import numpy as np
import pytest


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
