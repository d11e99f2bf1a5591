"""``NerfGeometrySource``: one object (robot body, obstacle or goal) as a polytope with a role.

Every object in a scene is the same kind of thing: a convex polytope (usually the hull a NeRF
produced, ``hull.json``) with a role and a pose. The source publishes the object's polytope
in the frame its role calls for, and the object's point cloud (when a ``point_cloud.ply``
sits beside ``hull.json``) for drawing. :class:`GeometrySetSource` publishes many objects of
one role (the obstacles) as one list.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.nerf.data.object_folder import load_object_folder
from nerfreach.nerf.extraction.point_cloud import read_ply

ROLES = ("ego", "obstacle", "goal")
"""The roles an object can play. ``ego`` is the robot's own body."""


def read_point_cloud(path: str | os.PathLike) -> np.ndarray:
    """Reads the points of a PLY point cloud (or mesh vertices) as an ``(N, 3)`` array."""
    return read_ply(path).points


class NerfGeometrySource(LeafSystem):
    """Publishes one object's polytope (and its point cloud) placed by a fixed translation.

    The object is given in its own frame O (``hull.json`` as written by ``nerfreach extract``
    or ``nerfreach hull``, or a :class:`~nerfreach.geometry.Polytope`). The translation
    ``p_PO`` places O in a parent frame P that depends on the role:

    - ``obstacle`` and ``goal``: P is the world frame W; the output is the object in W.
    - ``ego`` (the robot's body S): P is the robot frame R, whose origin is the state's
      position; the output is S in R (what the C-space obstacles ``O ⊕ (−S)`` need). The
      visualizer draws it at the robot's pose.

    The robot translates only, so a pose is a translation. The outputs are constant; they are
    computed once at construction.

    .. pydrake_system::

        name: NerfGeometrySource
        output_ports:
        - polytope
        - point_cloud

    ``polytope`` holds a :class:`~nerfreach.geometry.Polytope`; ``point_cloud`` an ``(N, 3)``
    float array in the same frame (``N = 0`` when the object has no point cloud).

    Args:
        object_polytope: a Polytope, or the path of a ``hull.json`` (or of the object folder
            holding one).
        role: one of ``"ego"``, ``"obstacle"``, ``"goal"``.
        p_PO: translation of the object frame O in the parent frame P (3 numbers).
        point_cloud: an ``(N, 3)`` array or a PLY path in frame O; by default the
            ``point_cloud.ply`` beside ``hull.json`` when there is one.
        name: the system's name (default ``"<role>"``).
    """

    def __init__(
        self,
        object_polytope: Polytope | str | os.PathLike,
        role: str,
        p_PO: Sequence[float] | np.ndarray | None = None,
        point_cloud: np.ndarray | str | os.PathLike | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__()
        if role not in ROLES:
            raise NerfreachError(f"role: expected one of {', '.join(ROLES)}, got {role!r}")
        self._role = role
        polytope_O, cloud_O = _load_object(object_polytope, point_cloud)
        if p_PO is None:
            p_PO = np.zeros(polytope_O.dim)
        p_PO = np.asarray(p_PO, dtype=float).reshape(-1)
        if p_PO.shape != (polytope_O.dim,) or not np.all(np.isfinite(p_PO)):
            raise NerfreachError(
                f"p_PO: expected {polytope_O.dim} finite numbers, got {p_PO.tolist()}"
            )
        self._p_PO = p_PO
        self._polytope = polytope_O.translate(p_PO)
        self._point_cloud = cloud_O + p_PO if cloud_O.size else np.zeros((0, polytope_O.dim))
        self.set_name(name or role)
        self._polytope_port = self.DeclareAbstractOutputPort(
            "polytope",
            alloc=lambda: AbstractValue.Make(self._polytope),
            calc=self.CalcPolytope,
        )
        self._point_cloud_port = self.DeclareAbstractOutputPort(
            "point_cloud",
            alloc=lambda: AbstractValue.Make(self._point_cloud),
            calc=self.CalcPointCloud,
        )

    @property
    def role(self) -> str:
        """The object's role: ``"ego"``, ``"obstacle"`` or ``"goal"``."""
        return self._role

    @property
    def polytope(self) -> Polytope:
        """The published polytope (in W, or in R for the ego body)."""
        return self._polytope

    def get_polytope_output_port(self):
        """Returns the output port ``polytope``."""
        return self._polytope_port

    def get_point_cloud_output_port(self):
        """Returns the output port ``point_cloud``."""
        return self._point_cloud_port

    def CalcPolytope(self, context: Context, output: AbstractValue) -> None:
        """Writes the placed polytope."""
        output.set_value(self._polytope)

    def CalcPointCloud(self, context: Context, output: AbstractValue) -> None:
        """Writes the placed point cloud."""
        output.set_value(self._point_cloud)


class GeometrySetSource(LeafSystem):
    """Publishes a list of objects of one role (usually the obstacles) as polytopes.

    The list-valued counterpart of :class:`NerfGeometrySource`, so that a scene with a
    thousand obstacles is one system and one port rather than a thousand. Each object is
    given as a :class:`NerfGeometrySource` accepts it (a Polytope or a ``hull.json`` path),
    already placed in the parent frame of its role, or with a translation each.

    .. pydrake_system::

        name: GeometrySetSource
        output_ports:
        - polytopes

    ``polytopes`` holds a list of :class:`~nerfreach.geometry.Polytope` (the same list
    object every time: the scene is static).

    Args:
        objects: the objects.
        role: one of ``"ego"``, ``"obstacle"``, ``"goal"`` (default ``"obstacle"``).
        translations: one translation per object (default none).
        name: the system's name (default ``"<role>s"``).
    """

    def __init__(
        self,
        objects: Sequence[Polytope | str | os.PathLike],
        role: str = "obstacle",
        translations: Sequence[Sequence[float]] | np.ndarray | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__()
        if role not in ROLES:
            raise NerfreachError(f"role: expected one of {', '.join(ROLES)}, got {role!r}")
        self._role = role
        objects = list(objects)
        if translations is not None and len(translations) != len(objects):
            raise NerfreachError(
                f"translations: expected one per object ({len(objects)}), got {len(translations)}"
            )
        polytopes = []
        for index, item in enumerate(objects):
            polytope, _ = _load_object(item, np.zeros((0, 3)))
            if translations is not None:
                offset = np.asarray(translations[index], dtype=float).reshape(-1)
                if offset.shape != (polytope.dim,) or not np.all(np.isfinite(offset)):
                    raise NerfreachError(
                        f"translations[{index}]: expected {polytope.dim} finite numbers, "
                        f"got {offset.tolist()}"
                    )
                polytope = polytope.translate(offset)
            polytopes.append(polytope)
        self._polytopes = polytopes
        self.set_name(name or f"{role}s")
        self._polytopes_port = self.DeclareAbstractOutputPort(
            "polytopes",
            alloc=lambda: AbstractValue.Make(list(self._polytopes)),
            calc=self.CalcPolytopes,
        )

    @property
    def role(self) -> str:
        """The objects' role."""
        return self._role

    @property
    def polytopes(self) -> list[Polytope]:
        """The published polytopes (a copy of the list)."""
        return list(self._polytopes)

    def get_polytopes_output_port(self):
        """Returns the output port ``polytopes``."""
        return self._polytopes_port

    def CalcPolytopes(self, context: Context, output: AbstractValue) -> None:
        """Writes the list of placed polytopes."""
        output.set_value(self._polytopes)


def _load_object(
    object_polytope: Polytope | str | os.PathLike,
    point_cloud: np.ndarray | str | os.PathLike | None,
) -> tuple[Polytope, np.ndarray]:
    """Returns the object's polytope and point cloud, both in the object frame."""
    if isinstance(object_polytope, Polytope):
        if point_cloud is None:
            return object_polytope, np.zeros((0, object_polytope.dim))
        if isinstance(point_cloud, (str, os.PathLike)):
            return object_polytope, read_point_cloud(point_cloud)
        cloud = np.asarray(point_cloud, dtype=float).reshape(-1, object_polytope.dim)
        return object_polytope, cloud
    loaded = load_object_folder(object_polytope, point_cloud)
    return loaded.polytope, loaded.points
