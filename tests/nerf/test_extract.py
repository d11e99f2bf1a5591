"""Hulls from point-cloud PLYs: outputs, scoring against an exact box, facet budget, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.nerf.extraction.extract import hull_from_point_cloud, load_object_polytope
from nerfreach.nerf.extraction.point_cloud import read_ply, write_ply
from nerfreach.nerf.extraction.quality import intersection_over_union


def _box_cloud(nerf_box, count: int = 3000) -> np.ndarray:
    rng = np.random.default_rng(0)
    points = rng.uniform(nerf_box.lower, nerf_box.upper, size=(count, 3))
    axis = rng.integers(0, 3, count)
    side = rng.random(count) < 0.5
    points[np.arange(count), axis] = np.where(side, nerf_box.lower[axis], nerf_box.upper[axis])
    corners = np.array(
        np.meshgrid(*zip(nerf_box.lower, nerf_box.upper, strict=True), indexing="ij")
    )
    return np.vstack([points, corners.reshape(3, -1).T])


def test_ply_round_trip_with_colours(nerf_box, tmp_path):
    points = _box_cloud(nerf_box, 100)
    colours = np.random.default_rng(1).random((len(points), 3))
    write_ply(tmp_path / "cloud.ply", points, colours)
    cloud = read_ply(tmp_path / "cloud.ply")
    read_points, read_colours = cloud.points, cloud.colours
    assert np.allclose(read_points, points, atol=1e-6)
    assert np.allclose(read_colours, np.round(colours * 255) / 255, atol=1e-6)


def test_hull_of_box_cloud_is_the_box(nerf_box, tmp_path):
    mesh_path = tmp_path / "box.obj"
    nerf_box.mesh().export(mesh_path)
    write_ply(tmp_path / "cloud.ply", _box_cloud(nerf_box))
    summary = hull_from_point_cloud(
        tmp_path / "cloud.ply", tmp_path / "object", ground_truth=mesh_path, clean=False
    )
    hull_json = json.loads((tmp_path / "object" / "hull.json").read_text())
    assert {"A", "b", "vertices", "margin"} <= set(hull_json) and hull_json["margin"] == 0.0
    metrics = json.loads((tmp_path / "object" / "metrics.json").read_text())
    assert metrics["iou"] == pytest.approx(1.0, abs=1e-6)
    assert metrics["coverage"] == 1.0 and metrics["facets"] == 6 == summary["facets"]
    assert metrics["chamfer_m"] < 0.01
    for name in ("point_cloud.ply", "hull.obj", "point_cloud_hull.png"):
        assert (tmp_path / "object" / name).is_file()


def test_margin_inflates_and_iou_is_exact(nerf_box, tmp_path):
    write_ply(tmp_path / "cloud.ply", _box_cloud(nerf_box))
    hull_from_point_cloud(tmp_path / "cloud.ply", tmp_path / "object", margin=0.01, clean=False)
    hull = load_object_polytope(tmp_path / "object")
    inflated_box = Polytope.box(nerf_box.lower - 0.01, nerf_box.upper + 0.01)
    assert hull.volume() == pytest.approx(inflated_box.volume(), rel=1e-6)
    truth = Polytope.box(nerf_box.lower, nerf_box.upper)
    expected = truth.volume() / inflated_box.volume()  # the box lies inside its inflation
    assert intersection_over_union(hull, truth) == pytest.approx(expected, rel=1e-6)


def test_facet_budget_contains_every_point(tmp_path):
    rng = np.random.default_rng(2)
    points = rng.normal(size=(400, 3))
    summary = hull_from_point_cloud(points, tmp_path / "object", max_facets=10, clean=False)
    assert summary["facets"] <= 10
    assert bool(np.all(load_object_polytope(tmp_path / "object").contains(points, tol=1e-7)))


def test_too_few_points_and_unreadable_files_are_one_line_errors(tmp_path):
    write_ply(tmp_path / "three.ply", np.eye(3))
    with pytest.raises(NerfreachError, match="at least 4 points") as error:
        hull_from_point_cloud(tmp_path / "three.ply", tmp_path / "object")
    assert "\n" not in str(error.value)
    (tmp_path / "junk.ply").write_bytes(b"\x00\x01garbage")
    with pytest.raises(NerfreachError, match="not a PLY"):
        hull_from_point_cloud(tmp_path / "junk.ply", tmp_path / "object")
    with pytest.raises(NerfreachError, match="not found"):
        hull_from_point_cloud(tmp_path / "missing.ply", tmp_path / "object")


def test_silhouette_check_passes_the_true_hull_and_catches_a_shrunken_one(nerf_box):
    from nerfreach.nerf.extraction.silhouette import silhouette_margin

    dataset = nerf_box.dataset(views=12, size=32)
    masks = dataset.images[..., 3] > 0.5
    truth = Polytope.box(nerf_box.lower, nerf_box.upper)
    exact = silhouette_margin(truth, dataset, masks)
    assert exact["margin_m"] < 1e-9 and exact["uncovered_pixels"] == 0
    assert exact["foreground_pixels"] == int(masks.sum())
    shrink = 0.02
    shrunken = Polytope.box(nerf_box.lower + shrink, nerf_box.upper - shrink)
    check = silhouette_margin(shrunken, dataset, masks)
    assert check["uncovered_pixels"] > 0
    # the inflation it asks for covers every foreground ray, and cannot exceed the shrink
    assert 0.5 * shrink < check["margin_m"] <= shrink + 1e-9
    assert (
        silhouette_margin(shrunken.inflate(check["margin_m"] + 1e-9), dataset, masks)[
            "uncovered_pixels"
        ]
        == 0
    )


def test_ray_margin_matches_brute_force_over_the_ray():
    from nerfreach.nerf.extraction.silhouette import ray_margins

    rng = np.random.default_rng(3)
    polytope = Polytope.from_points(rng.normal(size=(40, 3)) * [0.3, 0.2, 0.1])
    origins = rng.normal(size=(30, 3)) * 0.2 + [0.0, 0.0, 1.5]
    directions = rng.normal(size=(30, 3)) * 0.3 + [0.0, 0.0, -1.0]
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    t = np.linspace(0.0, 5.0, 20001)
    points = origins[:, None, :] + t[None, :, None] * directions[:, None, :]
    brute = np.maximum((points @ polytope.A.T - polytope.b).max(axis=2).min(axis=1), 0.0)
    assert np.allclose(ray_margins(polytope, origins, directions), brute, atol=2e-4)


def test_median_distance_is_where_half_the_opacity_is_reached():
    """Against a per-ray loop; a ray split between two surfaces gets one of them, not the
    empty space between them where its expected distance lies."""
    from types import SimpleNamespace

    import torch

    from nerfreach.nerf.extraction.point_cloud import median_distance

    rng = np.random.default_rng(4)
    counts = rng.integers(0, 9, 30)
    counts[0] = 2
    index = torch.as_tensor(np.repeat(np.arange(30), counts))
    distances = torch.as_tensor(
        np.concatenate([np.sort(rng.uniform(0, 5, n)) for n in counts]), dtype=torch.float32
    )
    weights = torch.as_tensor(rng.uniform(0, 0.3, index.numel()), dtype=torch.float32)
    weights[:2] = torch.tensor([0.45, 0.5])  # ray 0: two surfaces, at d0 and d1
    opacity = torch.zeros(30).index_add(0, index, weights)
    expected = torch.zeros(30).index_add(0, index, weights * distances) / opacity.clamp_min(1e-6)
    output = SimpleNamespace(weights=weights, opacity=opacity, distance=expected)
    median = median_distance(output, SimpleNamespace(ray_index=index, distances=distances), 30)
    start = 0
    for ray, count in enumerate(counts):
        w, d = weights[start : start + count].numpy(), distances[start : start + count].numpy()
        start += count
        if count == 0:
            assert median[ray] == expected[ray]
            continue
        first = int(np.argmax(np.cumsum(w) >= 0.5 * w.sum() - 1e-6))
        assert np.isclose(float(median[ray]), d[first])
    assert float(median[0]) == float(distances[1])
    assert float(distances[0]) < float(expected[0]) < float(distances[1])
