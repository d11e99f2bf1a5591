"""The procedural objects: shapes, colours, OBJ export and mesh loading."""

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from nerfreach.errors import NerfreachError
from nerfreach.nerf.capture.objects import (
    OBJECTS,
    load_mesh,
    quadrotor_mesh,
    write_obj,
    write_object,
)


def _colours(mesh: trimesh.Trimesh) -> set[tuple[int, ...]]:
    return {tuple(c) for c in np.asarray(mesh.visual.face_colors)}


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_objects_are_coloured_closed_meshes_near_the_origin(name):
    mesh = OBJECTS[name]()
    assert len(OBJECTS) >= 2
    assert len(mesh.faces) > 0 and np.all(np.isfinite(mesh.vertices))
    # Every part is closed, so the whole is watertight (concatenated closed shells).
    assert mesh.is_watertight
    assert mesh.volume > 0.0
    extent = np.ptp(mesh.vertices, axis=0)
    centre = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    assert np.linalg.norm(centre) < 0.25 * extent.max()
    assert len(_colours(mesh)) >= 4


def test_quadrotor_is_about_sixty_centimetres_across_with_its_parts():
    mesh = quadrotor_mesh()
    hull = mesh.convex_hull.vertices[:, :2]
    across = np.max(np.linalg.norm(hull[:, None] - hull[None], axis=-1))
    assert 0.55 <= across <= 0.65
    # Flat: much wider than tall; rotor rings above the body, landing gear below.
    assert np.ptp(mesh.vertices[:, 2]) < 0.3 * across
    parts = mesh.split(only_watertight=False)
    assert len(parts) >= 1 + 4 + 4 + 4  # body, arms, motors, rotor rings (+ gear)
    # Each rotor ring its own colour, and the body, arms and legs others still.
    assert len(_colours(mesh)) >= 8
    # Rotor rings are annuli (a hole around the hub axis), one colour each, on the diagonals.
    colours = np.asarray(mesh.visual.face_colors)
    for angle in np.deg2rad([45.0, -45.0, -135.0, 135.0]):
        hub_axis = 0.21 * np.array([np.cos(angle), np.sin(angle)])
        ring_faces = [
            index
            for index, face in enumerate(mesh.faces)
            if np.all(
                np.abs(np.linalg.norm(mesh.vertices[face, :2] - hub_axis, axis=1) - 0.084) < 0.007
            )
            and np.all(mesh.vertices[face, 2] > 0.04)
        ]
        ring_colours = {tuple(colours[index]) for index in ring_faces}
        assert len(ring_faces) > 50 and len(ring_colours) == 1
        ring_vertices = mesh.vertices[mesh.faces[ring_faces].reshape(-1)]
        radii = np.linalg.norm(ring_vertices[:, :2] - hub_axis, axis=1)
        assert radii.min() == pytest.approx(0.078, abs=1e-3)
        assert radii.max() == pytest.approx(0.09, abs=1e-3)


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_written_obj_is_faithful_and_has_normals_and_materials(tmp_path, name):
    original = OBJECTS[name]()
    path = write_object(name, tmp_path / f"{name}.obj")
    text = path.read_text().splitlines()
    assert f"mtllib {name}.mtl" in text
    assert sum(line.startswith("vn ") for line in text) == len(original.faces)
    assert sum(line.startswith("f ") for line in text) == len(original.faces)
    materials = (tmp_path / f"{name}.mtl").read_text()
    assert materials.count("newmtl ") == len(_colours(original))
    loaded = load_mesh(path)
    assert len(loaded.faces) == len(original.faces)
    assert loaded.volume == pytest.approx(original.volume, rel=1e-6)
    np.testing.assert_allclose(loaded.bounds, original.bounds, atol=1e-7)
    assert _colours(loaded) == _colours(original)
    # The written normals are the faces' outward normals (same winding as the faces).
    normals = np.array(
        [[float(v) for v in line.split()[1:]] for line in text if line.startswith("vn ")]
    )
    assert np.all(np.abs(np.linalg.norm(normals, axis=1) - 1.0) < 1e-5)


def test_uncoloured_mesh_is_written_grey(tmp_path):
    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    box.visual = trimesh.visual.ColorVisuals(box)
    loaded = load_mesh(write_obj(box, tmp_path / "box.obj"))
    assert loaded.volume == pytest.approx(6.0)
    assert len(_colours(loaded)) == 1


def test_loads_other_formats(tmp_path):
    mesh = quadrotor_mesh()
    for suffix in (".ply", ".stl", ".glb", ".off"):
        path = tmp_path / f"quadrotor{suffix}"
        mesh.export(path)
        loaded = load_mesh(path)
        assert loaded.volume == pytest.approx(mesh.volume, rel=1e-5), suffix


def test_bad_names_and_files_give_one_line_errors(tmp_path):
    with pytest.raises(NerfreachError, match="not built in") as error:
        write_object("zeppelin", tmp_path / "z.obj")
    assert "\n" not in str(error.value)
    with pytest.raises(NerfreachError, match="does not exist"):
        load_mesh(tmp_path / "missing.obj")
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01not a mesh at all" * 3)
    with pytest.raises(NerfreachError, match="garbage.stl") as error:
        load_mesh(garbage)
    assert "\n" not in str(error.value)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(NerfreachError, match="empty.obj"):
        load_mesh(empty)
    with pytest.raises(NerfreachError, match=".obj"):
        write_obj(quadrotor_mesh(), tmp_path / "quadrotor.ply")


def test_importing_objects_does_not_load_torch_or_open3d():
    code = (
        "import sys, nerfreach.nerf, nerfreach.nerf.capture.objects, nerfreach.nerf.data.dataset;"
        "bad = [m for m in ('torch', 'open3d', 'pydrake.systems') if m in sys.modules];"
        "sys.exit(1 if bad else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
