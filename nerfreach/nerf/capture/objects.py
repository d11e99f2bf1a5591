"""Procedural objects (no downloads): a quadrotor, a mug, a tree and a crate, as coloured meshes.

Every object is a ``trimesh.Trimesh`` in its own frame (metres, centred near the origin, z up)
whose faces carry colours (``mesh.visual.face_colors``), one colour per part, so that rendered
images have texture. :func:`write_object` and :func:`write_obj` export a mesh as a Wavefront
OBJ with per-face normals and one ``.mtl`` material (a diffuse colour ``Kd``) per colour,
which is what Drake's ``RenderEngineVtk`` shows. :func:`load_mesh` reads any mesh file
(OBJ, PLY, STL, GLB, ...) into one coloured ``Trimesh`` with one-line errors.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_text

__all__ = [
    "OBJECTS",
    "crate_mesh",
    "load_mesh",
    "mug_mesh",
    "quadrotor_mesh",
    "tree_mesh",
    "write_obj",
    "write_object",
]

_SECTIONS = 32
"""Facets around the circumference of round parts."""


def _coloured(mesh: trimesh.Trimesh, rgb: Sequence[float]) -> trimesh.Trimesh:
    """Returns ``mesh`` with every face coloured ``rgb`` (components in [0, 1])."""
    mesh = mesh.copy()
    rgba = np.array([*rgb, 1.0]) * 255.0
    mesh.visual = trimesh.visual.ColorVisuals(
        mesh, face_colors=np.tile(np.round(rgba).astype(np.uint8), (len(mesh.faces), 1))
    )
    return mesh


def _translation(x: float, y: float, z: float) -> np.ndarray:
    return trimesh.transformations.translation_matrix([x, y, z])


def _segment_box(start, end, width: float, thickness: float) -> trimesh.Trimesh:
    """A box from ``start`` to ``end`` (3-vectors) with the given cross-section."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    box = trimesh.creation.box(extents=[length, width, thickness])
    yaw = np.arctan2(axis[1], axis[0])
    pitch = -np.arcsin(np.clip(axis[2] / length, -1.0, 1.0))
    rotation = trimesh.transformations.euler_matrix(0.0, pitch, yaw, axes="sxyz")
    box.apply_transform(_translation(*((start + end) / 2)) @ rotation)
    return box


def _concatenate(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate(parts)
    mesh.fix_normals(multibody=True)
    return mesh


def quadrotor_mesh() -> trimesh.Trimesh:
    """A quadrotor about 0.6 m across (rotor tip to rotor tip on a diagonal), z up.

    Parts, each its own colour: a central body with a top canopy, four arms on the
    diagonals, four motors, four rotor rings (annuli: ducts around the propellers), and
    landing gear (four struts and two skids). The base of the skids is at z = -0.09 m,
    the rotor rings' tops at z = +0.065 m.
    """
    parts: list[trimesh.Trimesh] = []
    # Central body and canopy.
    body = trimesh.creation.box(extents=[0.16, 0.12, 0.05])
    parts.append(_coloured(body, (0.12, 0.30, 0.80)))
    canopy = trimesh.creation.box(extents=[0.09, 0.07, 0.025])
    canopy.apply_translation([0.01, 0.0, 0.0375])
    parts.append(_coloured(canopy, (0.95, 0.95, 0.95)))
    # Arms, motors and rotor rings at the four diagonals.
    arm_reach = 0.21  # distance of a motor axis from the centre
    ring_colours = [
        (0.90, 0.15, 0.12),  # front left: red
        (0.95, 0.80, 0.10),  # front right: yellow
        (0.15, 0.70, 0.25),  # back right: green
        (0.75, 0.25, 0.80),  # back left: magenta
    ]
    for index, angle in enumerate(np.deg2rad([45.0, -45.0, -135.0, 135.0])):
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        tip = arm_reach * direction
        arm = _segment_box(0.05 * direction, tip, width=0.022, thickness=0.018)
        parts.append(_coloured(arm, (0.18, 0.18, 0.20)))
        motor = trimesh.creation.cylinder(radius=0.02, height=0.04, sections=_SECTIONS)
        motor.apply_translation([tip[0], tip[1], 0.015])
        parts.append(_coloured(motor, (0.70, 0.70, 0.72)))
        ring = trimesh.creation.annulus(r_min=0.078, r_max=0.09, height=0.02, sections=48)
        ring.apply_translation([tip[0], tip[1], 0.055])
        parts.append(_coloured(ring, ring_colours[index]))
        hub = trimesh.creation.cylinder(radius=0.01, height=0.03, sections=16)
        hub.apply_translation([tip[0], tip[1], 0.045])
        parts.append(_coloured(hub, (0.10, 0.10, 0.10)))
    # Landing gear: four struts down from the body to two skids along x.
    leg_colour = (0.95, 0.50, 0.10)
    for side in (-1.0, 1.0):
        for front in (-1.0, 1.0):
            strut = _segment_box(
                [0.05 * front, 0.04 * side, -0.025],
                [0.06 * front, 0.08 * side, -0.085],
                width=0.012,
                thickness=0.012,
            )
            parts.append(_coloured(strut, leg_colour))
        skid = trimesh.creation.cylinder(radius=0.007, height=0.20, sections=16)
        skid.apply_transform(
            _translation(0.0, 0.08 * side, -0.083)
            @ trimesh.transformations.rotation_matrix(np.pi / 2, [0.0, 1.0, 0.0])
        )
        parts.append(_coloured(skid, (0.25, 0.25, 0.25)))
    return _concatenate(parts)


def mug_mesh() -> trimesh.Trimesh:
    """A mug (open cylinder with a bottom and a ring handle), 0.12 m tall, base at z = -0.06."""
    wall = trimesh.creation.annulus(r_min=0.042, r_max=0.05, height=0.11, sections=48)
    wall.apply_translation([0.0, 0.0, 0.005])
    bottom = trimesh.creation.cylinder(radius=0.05, height=0.012, sections=48)
    bottom.apply_translation([0.0, 0.0, -0.054])
    band = trimesh.creation.annulus(r_min=0.05, r_max=0.052, height=0.02, sections=48)
    band.apply_translation([0.0, 0.0, 0.03])
    handle = trimesh.creation.torus(
        major_radius=0.03, minor_radius=0.008, major_sections=32, minor_sections=12
    )
    handle.apply_transform(
        _translation(0.07, 0.0, 0.0)
        @ trimesh.transformations.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0])
    )
    return _concatenate(
        [
            _coloured(wall, (0.85, 0.20, 0.15)),
            _coloured(bottom, (0.30, 0.20, 0.15)),
            _coloured(band, (0.95, 0.95, 0.90)),
            _coloured(handle, (0.20, 0.45, 0.85)),
        ]
    )


def tree_mesh() -> trimesh.Trimesh:
    """A stylised potted tree about 1 m tall: pot, trunk, two cones of foliage, a star on top."""
    pot = trimesh.creation.cylinder(radius=0.14, height=0.16, sections=_SECTIONS)
    pot.apply_translation([0.0, 0.0, -0.42])
    trunk = trimesh.creation.cylinder(radius=0.04, height=0.4, sections=_SECTIONS)
    trunk.apply_translation([0.0, 0.0, -0.15])
    lower = trimesh.creation.cone(radius=0.32, height=0.45, sections=_SECTIONS)
    lower.apply_translation([0.0, 0.0, -0.05])
    upper = trimesh.creation.cone(radius=0.22, height=0.35, sections=_SECTIONS)
    upper.apply_translation([0.0, 0.0, 0.15])
    star = trimesh.creation.icosphere(subdivisions=1, radius=0.04)
    star.apply_translation([0.0, 0.0, 0.5])
    return _concatenate(
        [
            _coloured(pot, (0.65, 0.30, 0.15)),
            _coloured(trunk, (0.40, 0.25, 0.10)),
            _coloured(lower, (0.10, 0.50, 0.15)),
            _coloured(upper, (0.25, 0.70, 0.20)),
            _coloured(star, (0.95, 0.85, 0.10)),
        ]
    )


def crate_mesh() -> trimesh.Trimesh:
    """A 0.3 m cube with each of its six faces a different colour (a simple convex object)."""
    box = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    face_colours = {
        (1, 0, 0): (0.90, 0.20, 0.15),
        (-1, 0, 0): (0.20, 0.70, 0.25),
        (0, 1, 0): (0.15, 0.35, 0.90),
        (0, -1, 0): (0.95, 0.80, 0.10),
        (0, 0, 1): (0.95, 0.95, 0.95),
        (0, 0, -1): (0.60, 0.30, 0.70),
    }
    colours = np.array(
        [face_colours[tuple(np.round(normal).astype(int))] for normal in box.face_normals]
    )
    rgba = np.round(np.hstack([colours, np.ones((len(colours), 1))]) * 255).astype(np.uint8)
    box.visual = trimesh.visual.ColorVisuals(box, face_colors=rgba)
    return box


OBJECTS: dict[str, Callable[[], trimesh.Trimesh]] = {
    "quadrotor": quadrotor_mesh,
    "mug": mug_mesh,
    "tree": tree_mesh,
    "crate": crate_mesh,
}
"""Built-in objects: name -> factory of a coloured mesh in the object's own frame."""


def _face_colours(mesh: trimesh.Trimesh) -> np.ndarray:
    """(F, 4) uint8 face colours of ``mesh``: its face or vertex colours, a texture sampled
    at the vertices, or a material's main colour; light grey where it has none."""
    count = len(mesh.faces)
    visual = mesh.visual
    try:
        if visual.kind == "texture":
            material = getattr(visual, "material", None)
            has_image = getattr(material, "image", None) is not None or (
                getattr(material, "baseColorTexture", None) is not None
            )
            if visual.uv is not None and has_image:
                visual = visual.to_color()
            elif material is not None and getattr(material, "main_color", None) is not None:
                colour = np.asarray(material.main_color, dtype=np.uint8).reshape(-1)[:4]
                return np.tile(colour, (count, 1))
        if visual.kind in ("face", "vertex"):
            colours = np.asarray(visual.face_colors, dtype=np.uint8)
            if colours.shape == (count, 4):
                return colours
    except Exception:
        pass
    return np.tile(np.array([178, 178, 178, 255], np.uint8), (count, 1))


def _with_face_colours(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy of ``mesh`` whose visual is plain face colours (see :func:`_face_colours`)."""
    colours = _face_colours(mesh)
    mesh = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=colours)
    return mesh


def write_obj(mesh: trimesh.Trimesh, path: str | os.PathLike) -> Path:
    """Writes ``mesh`` as an OBJ with per-face normals and an ``.mtl`` (one ``Kd`` per colour).

    The faces are grouped by colour; each group uses the material ``part_<k>`` whose diffuse
    colour is the group's colour. Both files are written atomically, the ``.mtl`` first.

    Args:
        mesh: a triangle mesh, coloured by ``mesh.visual`` (face, vertex or texture colours).
        path: the ``.obj`` file to write; the ``.mtl`` goes beside it with the same stem.

    Returns:
        The path of the OBJ file.
    """
    path = Path(path)
    if path.suffix.lower() != ".obj":
        raise NerfreachError(f"write_obj: path {path} must end in .obj")
    faces = np.asarray(mesh.faces, dtype=np.int64)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if len(faces) == 0:
        raise NerfreachError(f"write_obj: the mesh for {path} has no faces")
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    colours = _face_colours(mesh)
    unique_colours, colour_of_face = np.unique(colours, axis=0, return_inverse=True)
    colour_of_face = colour_of_face.reshape(-1)
    material_path = path.with_suffix(".mtl")
    material_lines = ["# nerfreach: one diffuse material per part colour"]
    for index, colour in enumerate(unique_colours):
        red, green, blue, alpha = (colour / 255.0).tolist()
        material_lines += [
            f"newmtl part_{index}",
            "Ka 0 0 0",
            f"Kd {red:.6f} {green:.6f} {blue:.6f}",
            "Ks 0 0 0",
            "Ns 10",
            f"d {alpha:.6f}",
            "illum 2",
            "",
        ]
    lines = [
        "# nerfreach OBJ: metres, the object's own frame",
        f"mtllib {material_path.name}",
    ]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"vn {x:.7g} {y:.7g} {z:.7g}" for x, y, z in normals]
    for index in range(len(unique_colours)):
        lines.append(f"g part_{index}")
        lines.append(f"usemtl part_{index}")
        for face_index in np.flatnonzero(colour_of_face == index):
            a, b, c = faces[face_index] + 1
            n = face_index + 1
            lines.append(f"f {a}//{n} {b}//{n} {c}//{n}")
    atomic_write_text(material_path, "\n".join(material_lines) + "\n")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def write_object(name: str, path: str | os.PathLike) -> Path:
    """Writes the built-in object ``name`` (a key of :data:`OBJECTS`) as an OBJ at ``path``."""
    if name not in OBJECTS:
        raise NerfreachError(
            f"object name {name!r} is not built in; expected one of {sorted(OBJECTS)}"
        )
    return write_obj(OBJECTS[name](), path)


def load_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """Reads a mesh file (OBJ, PLY, STL, GLB, OFF, ...) into one triangle mesh, colours kept.

    Scenes (several geometries, e.g. an OBJ with several materials) are concatenated in
    their scene frame. Raises ``NerfreachError`` (one line naming the file) when the file is
    missing, unreadable, or holds no triangles or non-finite vertices.
    """
    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"mesh file {path} does not exist")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise NerfreachError(f"mesh file {path} could not be read: {message}") from None
    if isinstance(loaded, trimesh.Scene):
        meshes = [
            _with_face_colours(geometry).apply_transform(loaded.graph.get(node)[0])
            for node in loaded.graph.nodes_geometry
            for geometry in [loaded.geometry[loaded.graph.get(node)[1]]]
            if isinstance(geometry, trimesh.Trimesh)
        ]
        if not meshes:
            raise NerfreachError(f"mesh file {path} holds no triangle mesh")
        mesh = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = _with_face_colours(loaded)
    else:
        raise NerfreachError(
            f"mesh file {path} holds a {type(loaded).__name__}, not a triangle mesh"
        )
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise NerfreachError(f"mesh file {path} has no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise NerfreachError(f"mesh file {path} has non-finite vertex coordinates")
    return mesh
