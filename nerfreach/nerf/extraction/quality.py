"""Quality of a hull against a ground-truth mesh: volume IoU, Chamfer distance, coverage.

Coverage is the fraction of ground-truth surface samples (and mesh vertices) inside the
hull; an obstacle hull that misses part of the object is unsafe, so it must be 1.0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope

COVERAGE_TOLERANCE_M = 1e-6
"""A surface sample counts as covered within 1 micron of the hull (float32 PLY rounding)."""

SURFACE_SAMPLES = 20000
"""Ground-truth surface samples for Chamfer distance and coverage."""


def load_ground_truth(path):
    """A trimesh of a ground-truth mesh file; errors name the file."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"ground truth {path}: file not found")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as error:
        raise NerfreachError(f"ground truth {path}: unreadable mesh ({error})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise NerfreachError(f"ground truth {path}: no triangles")
    return mesh


def intersection_over_union(first: Polytope, second: Polytope) -> float:
    """Exact volume IoU of two convex polytopes (their intersection by halfspaces)."""
    try:
        both = Polytope.from_halfspaces(
            np.vstack([first.A, second.A]), np.concatenate([first.b, second.b])
        )
        common = both.volume()
    except NerfreachError:
        common = 0.0
    union = first.volume() + second.volume() - common
    return float(common / union) if union > 0 else 0.0


def surface_reference(mesh, samples: int = SURFACE_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples (seeded) and the samples together with the mesh's vertices."""
    surface = np.asarray(mesh.sample(samples, seed=0))
    return surface, np.vstack([surface, np.asarray(mesh.vertices)])


def chamfer(points: np.ndarray, reference: np.ndarray, surface: np.ndarray) -> dict:
    """Mean distance cloud to mesh, mesh to cloud, and their symmetric mean (metres)."""
    from scipy.spatial import cKDTree

    to_mesh = cKDTree(reference).query(points)[0]
    to_cloud = cKDTree(points).query(surface)[0]
    return {
        "chamfer_m": float(0.5 * (to_mesh.mean() + to_cloud.mean())),
        "chamfer_cloud_to_mesh_m": float(to_mesh.mean()),
        "chamfer_mesh_to_cloud_m": float(to_cloud.mean()),
    }


def coverage(hull: Polytope, reference: np.ndarray) -> tuple[float, float]:
    """Fraction of ``reference`` points inside ``hull`` and the largest distance outside."""
    outside = (reference @ hull.A.T - hull.b).max(axis=1)
    return float(np.mean(outside <= COVERAGE_TOLERANCE_M)), float(max(0.0, outside.max()))


def hull_metrics(
    hull: Polytope, points: np.ndarray, mesh, samples: int = SURFACE_SAMPLES, exact=None
) -> dict:
    """IoU with the mesh's convex hull, symmetric Chamfer, coverage of the mesh surface.

    With ``exact`` (the hull before inflation), also the smallest margin that would have
    covered the surface (``margin_needed_m``) and the exact hull's IoU.
    """
    surface, reference = surface_reference(mesh, samples)
    truth_hull = Polytope.from_points(mesh.vertices)
    covered, worst = coverage(hull, reference)
    result = {
        "iou": intersection_over_union(hull, truth_hull),
        **chamfer(points, reference, surface),
        "coverage": covered,
        "max_uncovered_m": worst,
        "facets": hull.num_facets,
        "hull_volume_m3": hull.volume(),
        "ground_truth_hull_volume_m3": truth_hull.volume(),
        "surface_samples": int(len(reference)),
    }
    if exact is not None:
        result["margin_needed_m"] = coverage(exact, reference)[1]
        result["exact_hull_iou"] = intersection_over_union(exact, truth_hull)
    return result
