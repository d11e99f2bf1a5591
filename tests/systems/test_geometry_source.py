"""NerfGeometrySource: an object's polytope and point cloud, placed by its pose."""

import numpy as np
import pytest
import trimesh

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, save_polytope_json
from nerfreach.systems import GeometrySetSource, NerfGeometrySource


def _cube(half: float = 0.5) -> Polytope:
    return Polytope.box([-half] * 3, [half] * 3)


def test_obstacle_polytope_is_translated_into_the_world():
    cube = _cube(0.5)
    p_WO = np.array([2.0, -1.0, 3.5])
    source = NerfGeometrySource(cube, "obstacle", p_PO=p_WO, name="obstacle_0")
    context = source.CreateDefaultContext()
    polytope = source.get_polytope_output_port().Eval(context)
    np.testing.assert_allclose(polytope.vertices.min(axis=0), p_WO - 0.5)
    np.testing.assert_allclose(polytope.vertices.max(axis=0), p_WO + 0.5)
    # H-representation moved consistently: A unchanged, b = b0 + A p.
    assert polytope.contains(p_WO)
    assert not polytope.contains(p_WO + np.array([0.51, 0.0, 0.0]))
    assert source.get_name() == "obstacle_0"
    assert source.role == "obstacle"
    cloud = source.get_point_cloud_output_port().Eval(context)
    assert cloud.shape == (0, 3)


def test_ego_body_defaults_to_the_robot_frame():
    body = Polytope.box([-0.3, -0.2, -0.1], [0.3, 0.2, 0.1])
    source = NerfGeometrySource(body, "ego")
    polytope = source.get_polytope_output_port().Eval(source.CreateDefaultContext())
    np.testing.assert_allclose(np.sort(polytope.vertices, axis=0), np.sort(body.vertices, axis=0))
    assert source.get_name() == "ego"


def test_hull_json_with_point_cloud_beside_it(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.4, 0.4, size=(200, 3))
    hull = Polytope.from_points(points)
    save_polytope_json(tmp_path / "hull.json", hull, margin=0.0)
    trimesh.PointCloud(points).export(tmp_path / "point_cloud.ply")
    p_WO = np.array([7.5, 7.5, 7.5])
    for given in (tmp_path, tmp_path / "hull.json"):
        source = NerfGeometrySource(given, "goal", p_PO=p_WO)
        context = source.CreateDefaultContext()
        polytope = source.get_polytope_output_port().Eval(context)
        np.testing.assert_allclose(
            np.sort(polytope.vertices, axis=0), np.sort(hull.vertices + p_WO, axis=0), atol=1e-9
        )
        cloud = source.get_point_cloud_output_port().Eval(context)
        np.testing.assert_allclose(cloud, points + p_WO, atol=1e-6)
        assert np.all(polytope.contains(cloud, tol=1e-6))


def test_explicit_point_cloud_array():
    points = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    source = NerfGeometrySource(_cube(), "obstacle", p_PO=[1, 1, 1], point_cloud=points)
    cloud = source.get_point_cloud_output_port().Eval(source.CreateDefaultContext())
    np.testing.assert_allclose(cloud, points + 1.0)


def test_bad_arguments_name_the_argument(tmp_path):
    with pytest.raises(NerfreachError, match="role"):
        NerfGeometrySource(_cube(), "wall")
    with pytest.raises(NerfreachError, match="hull"):
        NerfGeometrySource(tmp_path / "missing" / "hull.json", "obstacle")
    with pytest.raises(NerfreachError, match="p_PO"):
        NerfGeometrySource(_cube(), "obstacle", p_PO=[1.0, 2.0])


def test_geometry_set_source_publishes_the_placed_list(tmp_path):
    save_polytope_json(tmp_path / "hull.json", _cube(0.25), margin=0.0)
    objects = [_cube(0.5), tmp_path / "hull.json", _cube(0.1)]
    offsets = [[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5], [0.0, 0.0, 0.0]]
    source = GeometrySetSource(objects, translations=offsets)
    assert source.get_name() == "obstacles" and source.role == "obstacle"
    published = source.get_polytopes_output_port().Eval(source.CreateDefaultContext())
    assert isinstance(published, list) and len(published) == 3
    for polytope, half, offset in zip(published, (0.5, 0.25, 0.1), offsets, strict=True):
        np.testing.assert_allclose(polytope.vertices.min(axis=0), np.asarray(offset) - half)
        np.testing.assert_allclose(polytope.vertices.max(axis=0), np.asarray(offset) + half)
    empty = GeometrySetSource([], name="none")
    assert empty.get_polytopes_output_port().Eval(empty.CreateDefaultContext()) == []


def test_geometry_set_source_bad_arguments_name_the_argument():
    with pytest.raises(NerfreachError, match="translations"):
        GeometrySetSource([_cube()], translations=[[0, 0, 0], [1, 1, 1]])
    with pytest.raises(NerfreachError, match=r"translations\[0\]"):
        GeometrySetSource([_cube()], translations=[[0, 0]])
    with pytest.raises(NerfreachError, match="role"):
        GeometrySetSource([_cube()], role="wall")
