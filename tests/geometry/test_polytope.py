"""Polytope construction, queries and conversions, against brute force and closed forms."""

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, convex_hull, load_polytope_json, save_polytope_json

SETTINGS = settings(max_examples=25, deadline=None)


def random_cloud(seed: int, count: int = 60, dim: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(count, dim)) * rng.uniform(0.2, 2.0, size=dim)


def cube_grid(points_per_side: int = 5) -> np.ndarray:
    grid = np.linspace(0.0, 1.0, points_per_side)
    return np.array(list(itertools.product(grid, repeat=3)))


# ------------------------------------------------------------------------------ hulls


@SETTINGS
@given(seed=st.integers(0, 10_000), count=st.integers(4, 200), dim=st.sampled_from([2, 3]))
def test_hull_contains_points_and_vertices_are_input_points(seed, count, dim):
    points = random_cloud(seed, max(count, dim + 1), dim)
    hull = Polytope.from_points(points)
    assert np.all(hull.contains(points, tol=1e-9))
    # Every vertex is one of the input points.
    gaps = np.min(np.linalg.norm(hull.vertices[:, None] - points[None], axis=2), axis=1)
    assert np.all(gaps == 0.0)
    # Rows are unit and every facet is touched by a vertex (supporting, tight).
    assert np.allclose(np.linalg.norm(hull.A, axis=1), 1.0)
    assert np.allclose(np.max(hull.vertices @ hull.A.T, axis=0), hull.b, atol=1e-12)
    # Every vertex is extreme: it lies on at least `dim` facets.
    active = np.abs(hull.vertices @ hull.A.T - hull.b) <= 1e-9
    assert np.all(active.sum(axis=1) >= dim)


def test_cube_grid_hull_merges_coplanar_facets():
    hull = convex_hull(cube_grid())
    assert hull.num_facets == 6
    assert hull.num_vertices == 8
    assert np.isclose(hull.volume(), 1.0)


def test_hull_of_large_cloud_uses_prefilter_and_is_exact():
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.0, 1.0, size=(20_000, 3))
    hull = convex_hull(points)
    assert np.all(hull.contains(points, tol=1e-12))
    from scipy.spatial import ConvexHull

    reference = ConvexHull(points)
    assert set(map(tuple, hull.vertices)) == set(map(tuple, points[reference.vertices]))
    assert np.isclose(hull.volume(), reference.volume)


def test_hull_with_duplicates_matches_hull_without():
    points = random_cloud(1, 30)
    doubled = np.vstack([points, points, points[:5]])
    assert np.isclose(convex_hull(doubled).volume(), convex_hull(points).volume())


def test_square_hull_in_2d():
    points = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.5, 0.5]], dtype=float)
    hull = convex_hull(points)
    assert hull.num_facets == 4 and hull.num_vertices == 4
    assert np.isclose(hull.volume(), 1.0)


@pytest.mark.parametrize(
    "points, fragment",
    [
        (np.zeros((3, 3)), "at least 4 points"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]]), "finite"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.inf, 0, 1]]), "finite"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]]), "flat"),
        (np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]]), "flat"),
        (np.array([[1.0, 2.0, 3.0]] * 10), "flat"),
        (np.zeros(5), "shape"),
        (np.zeros((4, 3, 1)), "shape"),
        ([["a", "b", "c"]] * 4, "numbers"),
    ],
)
def test_bad_point_clouds_raise_naming_points(points, fragment):
    with pytest.raises(NerfreachError, match="points") as info:
        Polytope.from_points(points)
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


def test_flat_large_cloud_is_detected():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(size=(10_000, 2)), np.zeros(10_000)])
    with pytest.raises(NerfreachError, match="flat"):
        convex_hull(points)


# ------------------------------------------------------------------------ half-spaces


def test_from_halfspaces_removes_redundant_rows_and_normalises():
    A = np.vstack([np.eye(3), -np.eye(3), [[1.0, 1.0, 1.0]], [[2.0, 0.0, 0.0]]])
    b = np.array([1, 1, 1, 1, 1, 1, 10, 2.0])
    cube = Polytope.from_halfspaces(A, b)
    assert cube.num_facets == 6
    assert cube.num_vertices == 8
    assert np.allclose(np.sort(np.abs(cube.vertices).ravel()), 1.0)
    assert np.isclose(cube.volume(), 8.0)


def test_from_halfspaces_of_a_hull_gives_back_its_vertices():
    hull = convex_hull(random_cloud(7, 80))
    again = Polytope.from_halfspaces(hull.A * 3.0, hull.b * 3.0)
    assert again.num_facets == hull.num_facets
    distances = np.min(np.linalg.norm(again.vertices[:, None] - hull.vertices[None], axis=2), 1)
    assert np.all(distances < 1e-9)
    assert again.num_vertices == hull.num_vertices


def test_octahedron_vertices_from_halfspaces():
    A = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    octahedron = Polytope.from_halfspaces(A, np.ones(8))
    assert octahedron.num_vertices == 6
    assert np.isclose(octahedron.volume(), 4.0 / 3.0)


@pytest.mark.parametrize(
    "A, b, fragment",
    [
        (np.eye(3), np.ones(3), "unbounded"),
        (np.vstack([np.eye(3), -np.eye(3)[:2]]), np.ones(5), "unbounded"),
        (np.array([[1.0, 0, 0], [-1.0, 0, 0]]), np.ones(2), "unbounded"),
        (np.vstack([np.eye(3), -np.eye(3)]), np.array([1, 1, 1, -2, 1, 1.0]), "empty"),
        (np.vstack([np.eye(3), -np.eye(3)]), np.array([1, 1, 1, -1, 1, 1.0]), "full-dim"),
        (np.vstack([np.eye(3), -np.eye(3)]), np.array([1, 1, np.nan, 1, 1, 1.0]), "finite"),
        (np.vstack([np.eye(3), -np.eye(3)]), np.ones(5), "shape"),
        (np.ones(3), np.ones(3), "shape"),
    ],
)
def test_bad_halfspaces_raise_naming_the_argument(A, b, fragment):
    with pytest.raises(NerfreachError) as info:
        Polytope.from_halfspaces(A, b)
    message = str(info.value)
    assert fragment in message
    assert message.startswith(("A", "b"))


def test_zero_row_with_negative_offset_is_empty():
    A = np.vstack([np.eye(2), -np.eye(2), [[0.0, 0.0]]])
    with pytest.raises(NerfreachError, match="empty"):
        Polytope.from_halfspaces(A, [1, 1, 1, 1, -1.0])
    square = Polytope.from_halfspaces(A, [1, 1, 1, 1, 1.0])
    assert square.num_facets == 4


# ---------------------------------------------------------------------------- queries


@SETTINGS
@given(seed=st.integers(0, 10_000))
def test_support_matches_brute_force_over_points(seed):
    points = random_cloud(seed, 50)
    hull = convex_hull(points)
    directions = np.random.default_rng(seed + 1).normal(size=(20, 3))
    expected = np.max(directions @ points.T, axis=1)
    assert np.allclose(hull.support(directions), expected, atol=1e-12)
    assert math.isclose(hull.support(directions[0]), expected[0], abs_tol=1e-12)
    point = hull.support_point(directions[0])
    assert math.isclose(float(point @ directions[0]), expected[0], abs_tol=1e-12)


def test_contains_single_and_many():
    box = Polytope.box([0, 0, 0], [1, 2, 3])
    assert box.contains([0.5, 1, 1]) is True
    assert box.contains([1.5, 1, 1]) is False
    mask = box.contains(np.array([[0.5, 1, 1], [1, 2, 3], [1, 2, 3.001]]))
    assert mask.tolist() == [True, True, False]
    assert box.contains([1.0005, 1, 1], tol=1e-3)


def test_box_vertices_and_errors():
    box = Polytope.box([-1, -2, -3], [1, 2, 3])
    assert box.num_vertices == 8 and box.num_facets == 6
    assert np.isclose(box.volume(), 48.0)
    assert np.allclose(box.center(), 0.0)
    with pytest.raises(NerfreachError, match="upper"):
        Polytope.box([0, 0, 0], [1, 0, 1])
    with pytest.raises(NerfreachError, match="upper"):
        Polytope.box([0, 0, 0], [1, 1])
    with pytest.raises(NerfreachError, match="lower"):
        Polytope.box([0, np.nan, 0], [1, 1, 1])


def test_volume_of_simplex_and_monte_carlo():
    simplex = convex_hull(np.vstack([np.zeros(3), np.diag([1.0, 2.0, 3.0])]))
    assert np.isclose(simplex.volume(), 1.0 * 2.0 * 3.0 / 6.0)
    hull = convex_hull(random_cloud(11, 40))
    rng = np.random.default_rng(12)
    lower, upper = hull.vertices.min(axis=0), hull.vertices.max(axis=0)
    samples = rng.uniform(lower, upper, size=(200_000, 3))
    estimate = np.mean(hull.contains(samples, tol=0.0)) * np.prod(upper - lower)
    assert abs(estimate - hull.volume()) < 0.02 * hull.volume()


def test_translate_reflect_inflate():
    hull = convex_hull(random_cloud(5, 40))
    offset = np.array([1.0, -2.0, 0.5])
    moved = hull.translate(offset)
    assert np.allclose(moved.vertices, hull.vertices + offset)
    assert np.all(moved.contains(hull.vertices + offset))
    assert np.isclose(moved.volume(), hull.volume())
    mirrored = hull.reflect()
    assert np.all(mirrored.contains(-hull.vertices))
    directions = np.random.default_rng(0).normal(size=(10, 3))
    assert np.allclose(mirrored.support(directions), hull.support(-directions))
    # Inflating by delta: every point within delta of P is inside; facets move out by delta.
    delta = 0.1
    inflated = hull.inflate(delta)
    assert inflated.num_facets == hull.num_facets
    assert np.allclose(inflated.b, hull.b + delta)
    rng = np.random.default_rng(1)
    along = rng.normal(size=(500, 3))
    along = delta * along / np.linalg.norm(along, axis=1, keepdims=True)
    neighbours = hull.vertices[rng.integers(0, hull.num_vertices, 500)] + along
    assert np.all(inflated.contains(neighbours))
    assert np.all(np.max(inflated.vertices @ inflated.A.T - inflated.b, axis=1) <= 1e-9)
    assert hull.inflate(0.0) is hull
    with pytest.raises(NerfreachError, match="margin"):
        hull.inflate(-0.01)
    with pytest.raises(NerfreachError, match="margin"):
        hull.inflate(float("nan"))


def test_inflated_box_volume_closed_form():
    box = Polytope.box([0, 0, 0], [1, 2, 3])
    assert np.isclose(box.inflate(0.5).volume(), 2.0 * 3.0 * 4.0)


def test_query_shape_errors():
    box = Polytope.box([0, 0, 0], [1, 1, 1])
    with pytest.raises(NerfreachError, match="directions"):
        box.support(np.ones(2))
    with pytest.raises(NerfreachError, match="points"):
        box.contains(np.ones((3, 2)))
    with pytest.raises(NerfreachError, match="offset"):
        box.translate([1, 2])


def test_arrays_are_read_only_and_inputs_untouched():
    A = np.vstack([np.eye(3), -np.eye(3)])
    b = np.ones(6)
    cube = Polytope.from_halfspaces(A, b)
    with pytest.raises(ValueError):
        cube.A[0, 0] = 5.0
    assert A.flags.writeable


# --------------------------------------------------------------------- drake and json


def test_drake_round_trip():
    hull = convex_hull(random_cloud(9, 50))
    h = hull.to_hpolyhedron()
    again = Polytope.from_hpolyhedron(h)
    assert np.isclose(again.volume(), hull.volume())
    v = hull.to_vpolytope()
    assert np.isclose(v.CalcVolume(), hull.volume())
    from_v = Polytope.from_vpolytope(v)
    assert from_v.num_vertices == hull.num_vertices
    # Drake agrees on membership.
    rng = np.random.default_rng(2)
    for point in rng.normal(size=(20, 3)):
        assert h.PointInSet(point, 1e-9) == hull.contains(point)
    with pytest.raises(NerfreachError, match="h must be"):
        Polytope.from_hpolyhedron("not a polyhedron")


def test_json_round_trip_and_files(tmp_path):
    hull = convex_hull(random_cloud(4, 30)).inflate(0.02)
    data = json.loads(json.dumps(hull.to_json_dict()))
    again = Polytope.from_json_dict(data, source="x")
    assert np.array_equal(again.A, hull.A) and np.array_equal(again.b, hull.b)
    assert np.isclose(again.volume(), hull.volume())
    path = save_polytope_json(tmp_path / "hull.json", hull, margin=0.02)
    stored = json.loads(path.read_text())
    assert stored["margin"] == 0.02
    loaded = load_polytope_json(path)
    assert np.array_equal(loaded.b, hull.b)
    only_vertices = Polytope.from_json_dict({"vertices": hull.vertices.tolist()})
    assert np.isclose(only_vertices.volume(), hull.volume())


def test_json_errors_name_file_and_key(tmp_path):
    with pytest.raises(NerfreachError, match="missing.json: file not found"):
        load_polytope_json(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(NerfreachError, match="bad.json: not valid JSON"):
        load_polytope_json(bad)
    keyless = tmp_path / "keyless.json"
    keyless.write_text(json.dumps({"A": [[1, 0, 0]]}))
    with pytest.raises(NerfreachError, match="keyless.json: expected keys 'A' and 'b'"):
        load_polytope_json(keyless)
    mismatched = tmp_path / "mismatched.json"
    mismatched.write_text(json.dumps({"A": np.eye(3).tolist(), "b": [1, 2]}))
    with pytest.raises(NerfreachError, match="mismatched.json: key 'b'"):
        load_polytope_json(mismatched)
    unbounded = tmp_path / "unbounded.json"
    unbounded.write_text(json.dumps({"A": np.eye(3).tolist(), "b": [1, 2, 3]}))
    with pytest.raises(NerfreachError, match="unbounded.json: keys 'A', 'b'.*unbounded"):
        load_polytope_json(unbounded)
    with pytest.raises(NerfreachError, match="src: expected a JSON object"):
        Polytope.from_json_dict([1, 2], source="src")


def _polygon_area_vector(points: np.ndarray) -> np.ndarray:
    """Twice the vector area of a closed polygon (its normal times twice its area)."""
    return np.cross(points, np.roll(points, -1, axis=0)).sum(axis=0)


def test_edges_and_faces_of_a_box():
    box = Polytope.box([0, 0, 0], [1, 2, 3])
    edges = box.edges()
    assert edges.shape == (12, 2) and np.all(edges[:, 0] < edges[:, 1])
    lengths = np.sort(np.linalg.norm(box.vertices[edges[:, 0]] - box.vertices[edges[:, 1]], axis=1))
    np.testing.assert_allclose(lengths, [1] * 4 + [2] * 4 + [3] * 4)
    faces = box.faces()
    assert len(faces) == 6 and all(face.size == 4 for face in faces)
    for normal, face in zip(box.A, faces, strict=True):
        area = _polygon_area_vector(box.vertices[face]) / 2.0
        # Counter-clockwise about the outward normal: the vector area points along it.
        assert area @ normal > 0
        np.testing.assert_allclose(np.cross(area, normal), 0.0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_edges_and_faces_of_random_hulls_against_qhull(seed):
    generator = np.random.default_rng(seed)
    points = generator.normal(size=(40, 3))
    hull = Polytope.from_points(points)
    from scipy.spatial import ConvexHull

    reference = ConvexHull(points)
    # Triangulated qhull: every simplex edge between two extreme points whose two simplices
    # lie on different facets is a polytope edge (random points: all facets are triangles).
    simplex_edges = {
        tuple(sorted(pair))
        for simplex in reference.simplices
        for pair in itertools.combinations(simplex.tolist(), 2)
    }
    index_of = {tuple(np.round(v, 12)): i for i, v in enumerate(hull.vertices)}
    expected = {
        tuple(
            sorted(
                (index_of[tuple(np.round(points[a], 12))], index_of[tuple(np.round(points[b], 12))])
            )
        )
        for a, b in simplex_edges
    }
    assert {tuple(edge) for edge in hull.edges().tolist()} == expected
    # Euler: V - E + F = 2; the faces tile the surface (qhull's area), each oriented outward.
    assert hull.num_vertices - len(hull.edges()) + hull.num_facets == 2
    faces = hull.faces()
    areas = [_polygon_area_vector(hull.vertices[face]) / 2.0 for face in faces]
    assert sum(np.linalg.norm(a) for a in areas) == pytest.approx(reference.area, rel=1e-12)
    assert all(a @ n > 0 for a, n in zip(areas, hull.A, strict=True))
    # The same polytope from its half-spaces (incidence from slacks) has the same edges.
    again = Polytope.from_halfspaces(hull.A, hull.b)
    distances = np.linalg.norm(again.vertices[:, None, :] - hull.vertices[None, :, :], axis=2)
    match = distances.argmin(axis=1)
    assert distances.min(axis=1).max() < 1e-9
    mapped = {tuple(sorted(match[edge].tolist())) for edge in again.edges()}
    assert mapped == expected


def test_derived_data_is_cached_and_follows_translation():
    from scipy.spatial import ConvexHull

    generator = np.random.default_rng(5)
    body = Polytope.from_points(generator.normal(size=(30, 3)))
    assert body.volume() == pytest.approx(ConvexHull(body.vertices).volume, rel=1e-12)
    assert body.incidence is body.incidence
    moved = body.translate([1.0, 2.0, 3.0])
    assert moved.incidence[0] is body.incidence[0]  # carried, not recomputed
    np.testing.assert_array_equal(moved.edges(), body.edges())
    mirrored = body.reflect()
    np.testing.assert_array_equal(mirrored.normal_cone_signs, body.normal_cone_signs[:, :, ::-1])
    with pytest.raises(AttributeError):
        body.A = np.eye(3)  # still a frozen dataclass


def test_edges_of_a_square_are_its_facets():
    square = Polytope.box([0, 0], [1, 1])
    assert len(square.edges()) == 4
    assert all(face.size == 2 for face in square.faces())
