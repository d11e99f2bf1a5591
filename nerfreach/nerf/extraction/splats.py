"""Gaussian splats trained elsewhere, and a convex hull that provably covers them (DESIGN §5c).

A splat PLY (the Inria 3DGS, nerfstudio ``ns-export gaussian-splat`` and gsplat exports) holds
one vertex per Gaussian: ``x, y, z`` (the mean), ``opacity`` (a logit: the opacity is its
sigmoid), ``scale_0..2`` (natural logarithms of the standard deviations along the Gaussian's
axes), ``rot_0..3`` (its rotation as a quaternion ``w, x, y, z``, not necessarily of unit
length: renderers normalise it, so does :func:`quaternion_matrices`), and colour terms
(``f_dc_0..2``, ``f_rest_*``) and ``nx, ny, nz`` that the hull does not need. A PLY is read as
splats when its vertices carry any of ``opacity``, ``scale_*``, ``rot_*`` (:func:`is_splat_ply`).

The k-sigma ellipsoid of a Gaussian with mean ``mu``, rotation ``R`` and scales ``s`` is
``E = {mu + R diag(k s) z : |z| <= 1}``. A 3DGS rasteriser draws a Gaussian where its alpha,
``opacity exp(-d^2 / 2)`` at Mahalanobis distance ``d``, reaches 1/255, so within
``d <= sqrt(2 ln(255 opacity)) <= 3.33``, and the Inria one only inside a square of 3 sigma of
the longest projected axis. ``k = 3`` (where the density is 1.1 % of its peak) holds all but
that faint rim; ``k = 3.33`` holds all of it.

Soundness of :func:`splat_polytope`, a short proof. The support of ``E`` along a direction
``a`` is ``h_E(a) = max_{|z| <= 1} a . (mu + R diag(k s) z) = a . mu + k |diag(s) R^T a|``,
because ``a . (R D z) = (D R^T a) . z`` (``D = diag(k s)``), whose maximum over the unit ball
is ``|D R^T a|`` (Cauchy-Schwarz, attained at ``z = D R^T a / |D R^T a|``). For any finite
set of directions ``a_j``, every ``E_i`` lies in the half-space ``{x : a_j . x <= h_{E_i}(a_j)}``
and so in ``{x : a_j . x <= max_i h_{E_i}(a_j)}``; the intersection ``P`` of these
half-spaces over ``j`` therefore contains every ``E_i`` (an outer bound, exact in the sense
that each plane touches the hull of the ellipsoids). ``P`` is bounded because the directions
include a quasi-uniform sphere set that positively spans R^3. A facet budget is met by
:func:`nerfreach.geometry.simplify` of ``P``'s vertices, an outer polytope of them and so of
``P``. The directions are chosen for tightness, not for soundness: the facet normals of the
hull of the means (reduced to a budget with ``simplify``), which make ``P`` follow the
object's faces, plus the sphere set, which rounds off the corners.

nerfstudio's splatfacto trains, and ``ns-export gaussian-splat`` writes, in the dataparser's
normalised frame. nerfstudio records that frame in ``dataparser_transforms.json``:
``transform`` ``T = [Q | t]`` (3x4) and ``scale`` ``c``, with ``x_normalised = c (Q x + t)``;
its own way back (``transform_poses_to_original_space``) is ``x = T^-1 (x_normalised / c)``.
:func:`to_dataset_frame` maps the Gaussians back: means as above, rotations ``Q^T R`` and
scales ``s / c``. The frame reached is the one nerfstudio calls original: the dataset's
``transforms.json`` frame, or COLMAP's own frame where ``transforms.json`` records an
``applied_transform`` (``ns-process-data``), which nerfstudio folds into ``T``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nerfreach.errors import NerfreachError

if TYPE_CHECKING:
    from nerfreach.geometry import Polytope

SPLAT_PROPERTIES = ("opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3")
"""The vertex properties a splat PLY must carry besides x, y, z."""

SH_C0 = 0.28209479177387814
"""The zeroth spherical-harmonic basis value: a DC term ``f`` shows the colour 0.5 + SH_C0 f."""


@dataclass(frozen=True)
class SplatSettings:
    """How splats become a hull (the CLI sets the first two)."""

    k_sigma: float = 3.0
    """Each Gaussian is covered out to its k-sigma ellipsoid (3: the 3DGS rasterisers'
    footprint; 3.33 also holds the rim a renderer may draw at alpha 1/255)."""
    min_opacity: float = 0.05
    """Gaussians whose opacity (the sigmoid of the PLY's logit) is below this are dropped as
    floaters or haze; lower is more conservative, higher drops more floaters."""
    sphere_directions: int = 128
    """Quasi-uniform directions (a Fibonacci sphere) among the hull's facet normals."""
    mean_hull_directions: int = 512
    """At most this many facet normals of the means' hull (reduced with ``simplify``)."""
    cluster_spacing: float = 4.0
    """``--crop auto``: two means are linked when within this many times the median
    nearest-neighbour spacing of the means (through the cells of a grid that fine)."""


@dataclass(frozen=True)
class Gaussians:
    """Gaussians in one frame: means, rotations, scales (standard deviations), opacities."""

    means: np.ndarray
    """(N, 3) centres."""
    rotations: np.ndarray
    """(N, 3, 3) orthonormal matrices whose columns are the Gaussians' axes."""
    scales: np.ndarray
    """(N, 3) standard deviations along those axes (the exponentials of the PLY's)."""
    opacities: np.ndarray
    """(N,) opacities in [0, 1] (the sigmoids of the PLY's logits)."""
    colours: np.ndarray | None = None
    """(N, 3) colours in [0, 1] of the DC terms, or None."""

    def __len__(self) -> int:
        return int(len(self.means))

    def select(self, keep: np.ndarray) -> Gaussians:
        """The Gaussians where ``keep`` ((N,) bool) is set."""
        colours = None if self.colours is None else self.colours[keep]
        return Gaussians(
            self.means[keep], self.rotations[keep], self.scales[keep], self.opacities[keep], colours
        )

    def scaled(self, factor: float) -> Gaussians:
        """Means and scales multiplied by ``factor`` (a change of units)."""
        return replace(self, means=self.means * factor, scales=self.scales * factor)


# ------------------------------------------------------------------------------ files


def ply_vertex_properties(path) -> tuple[str, ...] | None:
    """The names of a PLY's vertex properties from its header (None: no PLY header there)."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(65536)
    except OSError:
        return None
    if not head.startswith(b"ply") or b"end_header" not in head:
        return None
    names: list[str] = []
    element = None
    for line in head.split(b"end_header")[0].decode("ascii", "replace").splitlines():
        words = line.split()
        if len(words) >= 2 and words[0] == "element":
            element = words[1]
        elif len(words) >= 3 and words[0] == "property" and element == "vertex":
            names.append(words[-1])
    return tuple(names)


def is_splat_ply(path) -> bool:
    """Whether ``path`` is a PLY whose vertices carry opacity, scales or rotations."""
    names = ply_vertex_properties(path) or ()
    return any(name in SPLAT_PROPERTIES for name in names)


def quaternion_matrices(quaternions: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of (N, 4) quaternions ``w, x, y, z``, normalised first.

    A zero quaternion gives the identity (as the 3DGS renderers' formula does for it).
    """
    q = np.asarray(quaternions, np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(norm > 0, q / np.where(norm > 0, norm, 1.0), 0.0)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def read_splat_ply(path) -> tuple[Gaussians, int]:
    """The Gaussians of a splat PLY and how many rows were left out as not finite.

    Raises:
        NerfreachError: naming the file when it is missing, unreadable, or lacks one of
            x, y, z and :data:`SPLAT_PROPERTIES`.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"splat PLY {path}: file not found")
    try:
        with open(path, "rb") as stream:
            loaded = trimesh.exchange.ply.load_ply(stream, prefer_color="vertex")
        element = loaded["metadata"]["_ply_raw"]["vertex"]
        vertices, names = element["data"], tuple(element["properties"])  # binary: a record
    except Exception as error:  # array; ASCII: a dict of columns
        raise NerfreachError(f"splat PLY {path}: unreadable ({error})") from None
    missing = [name for name in ("x", "y", "z", *SPLAT_PROPERTIES) if name not in names]
    if missing:
        raise NerfreachError(
            f"splat PLY {path}: expected vertex properties x,y,z, opacity, scale_0..2 and "
            f"rot_0..3 (a 3DGS export); missing {', '.join(missing)}"
        )

    def columns(*keys: str) -> np.ndarray:
        return np.stack([np.asarray(vertices[key], np.float64).reshape(-1) for key in keys], 1)

    means = columns("x", "y", "z")
    logit = columns("opacity")[:, 0]
    log_scales = columns("scale_0", "scale_1", "scale_2")
    quaternions = columns("rot_0", "rot_1", "rot_2", "rot_3")
    finite = np.isfinite(np.hstack([means, logit[:, None], log_scales, quaternions])).all(axis=1)
    colours = None
    if all(f"f_dc_{i}" in names for i in range(3)):
        colours = np.clip(0.5 + SH_C0 * columns("f_dc_0", "f_dc_1", "f_dc_2"), 0.0, 1.0)
        colours = np.nan_to_num(colours[finite], nan=0.5)
    gaussians = Gaussians(
        means=means[finite],
        rotations=quaternion_matrices(quaternions[finite]),
        scales=np.exp(np.minimum(log_scales[finite], 700.0)),
        opacities=1.0 / (1.0 + np.exp(-np.clip(logit[finite], -700.0, 700.0))),
        colours=colours,
    )
    return gaussians, int((~finite).sum())


def rotation_quaternions(rotations: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions ``w, x, y, z`` of (N, 3, 3) rotations (scipy)."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(np.asarray(rotations, np.float64)).as_quat()
    return np.roll(xyzw, 1, axis=1)


def write_splat_ply(path, gaussians: Gaussians) -> Path:
    """A binary splat PLY in the 3DGS layout (rotations must be proper: determinant +1)."""
    from nerfreach.io_utils import atomic_write_bytes

    opacity = np.clip(gaussians.opacities, 1e-12, 1 - 1e-12)
    colours = (
        gaussians.colours if gaussians.colours is not None else np.full((len(opacity), 3), 0.5)
    )
    values = {
        **dict(zip("xyz", gaussians.means.T, strict=True)),
        **{f"n{axis}": np.zeros(len(opacity)) for axis in "xyz"},
        **{f"f_dc_{i}": (colours[:, i] - 0.5) / SH_C0 for i in range(3)},
        "opacity": np.log(opacity / (1 - opacity)),
        **{f"scale_{i}": np.log(gaussians.scales[:, i]) for i in range(3)},
        **{f"rot_{i}": q for i, q in enumerate(rotation_quaternions(gaussians.rotations).T)},
    }
    records = np.zeros(len(opacity), dtype=[(name, "<f4") for name in values])
    for name, column in values.items():
        records[name] = column
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(records)}"]
    header += [f"property float {name}" for name in values] + ["end_header"]
    return atomic_write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + records.tobytes())


def read_dataparser_transforms(path) -> tuple[np.ndarray, np.ndarray, float]:
    """``Q`` (3x3, orthonormal), ``t`` (3,) and ``scale`` of nerfstudio's
    ``dataparser_transforms.json`` (``x_normalised = scale (Q x + t)``).

    ``Q`` is the nearest orthonormal matrix to the file's (its rows are float32 round-offs of
    one); a reflection is kept as it is.

    Raises:
        NerfreachError: naming the file when it is missing, not JSON, lacks ``transform``
            (3x4 or 4x4) or ``scale`` (a positive number), or ``Q`` is not a rotation.
    """
    path = Path(path)
    expected = "expected JSON with 'transform' (3x4) and 'scale' (a positive number)"
    try:
        data = json.loads(path.read_text())
        matrix = np.asarray(data["transform"], np.float64)
        scale = float(data["scale"])
    except FileNotFoundError:
        raise NerfreachError(f"dataparser transforms {path}: file not found") from None
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise NerfreachError(f"dataparser transforms {path}: {expected} ({error!r})") from None
    if matrix.shape not in ((3, 4), (4, 4)) or not np.isfinite(matrix).all():
        raise NerfreachError(f"dataparser transforms {path}: {expected}; transform {matrix.shape}")
    if not (np.isfinite(scale) and scale > 0):
        raise NerfreachError(f"dataparser transforms {path}: {expected}; scale {scale}")
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    rotation = u @ vt
    if np.abs(rotation - matrix[:3, :3]).max() > 1e-3:
        raise NerfreachError(
            f"dataparser transforms {path}: the transform's 3x3 part is not a rotation"
        )
    return rotation, matrix[:3, 3].copy(), scale


def to_dataset_frame(gaussians: Gaussians, rotation, translation, scale: float) -> Gaussians:
    """Gaussians of nerfstudio's normalised frame in the dataset's frame and units."""
    rotation = np.asarray(rotation, np.float64)
    means = (gaussians.means / scale - np.asarray(translation, np.float64)) @ rotation
    rotations = np.einsum("ji,njk->nik", rotation, gaussians.rotations)
    return replace(gaussians, means=means, rotations=rotations, scales=gaussians.scales / scale)


def to_normalised_frame(gaussians: Gaussians, rotation, translation, scale: float) -> Gaussians:
    """The inverse of :func:`to_dataset_frame` (what nerfstudio's dataparser applies)."""
    rotation = np.asarray(rotation, np.float64)
    means = scale * (gaussians.means @ rotation.T + np.asarray(translation, np.float64))
    rotations = np.einsum("ij,njk->nik", rotation, gaussians.rotations)
    return replace(gaussians, means=means, rotations=rotations, scales=gaussians.scales * scale)


# ------------------------------------------------------------------------------ the hull


def _deep_inside(means: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(N,) bool: the ball of ``radii`` around each mean lies inside the hull ``I`` of the
    extreme means along 26 directions (Akl-Toussaint's inner polytope).

    Such a Gaussian never sets a support: along any ``a``, ``a . mu + k max s <= h_I(a) +
    k min_j min s_j <= max_j (a . mu_j + k min s_j)``, which another Gaussian reaches.
    """
    from scipy.spatial import ConvexHull, QhullError

    from nerfreach.geometry.hull import extreme_point_indices

    if len(means) < 64:
        return np.zeros(len(means), bool)
    try:
        inner = ConvexHull(means[extreme_point_indices(means)])
    except (QhullError, ValueError):  # flat or too few extremes: keep them all
        return np.zeros(len(means), bool)
    normals, offsets = inner.equations[:, :3], inner.equations[:, 3]  # unit normals
    scale = float(np.ptp(means, axis=0).max())
    return (means @ normals.T + offsets).max(axis=1) + radii < -1e-12 * scale


def ellipsoid_supports(
    gaussians: Gaussians, directions: np.ndarray, k_sigma: float, chunk: int = 4096
) -> np.ndarray:
    """``max_i a . mu_i + k |diag(s_i) R_i^T a|`` for each row ``a`` of ``directions``.

    Exact: a Gaussian is evaluated along a direction only where its bounding ball (radius
    ``k max s``) reaches the largest inscribed-ball support (radius ``k min s``) of any
    Gaussian there, since elsewhere its own support is below another's. Before that, the
    Gaussians whose ball shrunk by the smallest inscribed radius lies inside an inner polytope
    of the means (:func:`_deep_inside`) are left out: along every direction their support is
    at most another's.
    """
    directions = np.asarray(directions, np.float64)
    outer = k_sigma * gaussians.scales.max(axis=1)
    inner = k_sigma * gaussians.scales.min(axis=1)
    gaussians = gaussians.select(~_deep_inside(gaussians.means, outer - inner.min()))
    means, scales, rotations = gaussians.means, gaussians.scales, gaussians.rotations
    outer, inner = k_sigma * scales.max(axis=1), k_sigma * scales.min(axis=1)
    spans = [slice(start, start + chunk) for start in range(0, len(means), chunk)]
    lower = np.full(len(directions), -np.inf)
    for span in spans:
        lower = np.maximum(lower, (means[span] @ directions.T + inner[span, None]).max(axis=0))
    supports = np.full(len(directions), -np.inf)
    for span in spans:
        centre = means[span] @ directions.T
        rows, cols = np.nonzero(centre + outer[span, None] >= lower)
        rows_global = rows + span.start
        local = np.einsum("pji,pj->pi", rotations[rows_global], directions[cols])  # R^T a
        extent = k_sigma * np.linalg.norm(local * scales[rows_global], axis=1)
        np.maximum.at(supports, cols, centre[rows, cols] + extent)
    return supports


def hull_directions(means: np.ndarray, settings: SplatSettings) -> np.ndarray:
    """Facet normals of the means' hull (at most ``mean_hull_directions`` of them) and a
    Fibonacci sphere of ``sphere_directions``; the sphere alone when the means are flat."""
    from nerfreach.geometry import Polytope, fibonacci_directions, simplify

    sphere = fibonacci_directions(settings.sphere_directions)
    try:
        hull = Polytope.from_points(means)
    except NerfreachError:  # fewer than 4 means, or all in one plane
        return sphere
    if hull.num_facets > settings.mean_hull_directions:
        hull = simplify(hull, settings.mean_hull_directions).polytope
    return np.vstack([hull.A, sphere])


def splat_polytope(
    gaussians: Gaussians, settings: SplatSettings | None = None, max_facets: int | None = None
) -> Polytope:
    """A convex polytope containing every Gaussian's k-sigma ellipsoid (proof: module doc).

    Args:
        gaussians: at least one Gaussian.
        settings: ``k_sigma`` and the direction sets.
        max_facets: an outer polytope of at most this many facets (None: every direction's).
    """
    from nerfreach.geometry import Polytope, simplify

    settings = settings or SplatSettings()
    if len(gaussians) == 0:
        raise NerfreachError("splats: no Gaussian to hull")
    directions = hull_directions(gaussians.means, settings)
    supports = ellipsoid_supports(gaussians, directions, settings.k_sigma)
    polytope = Polytope.from_halfspaces(directions, supports)
    if max_facets is not None and polytope.num_facets > max_facets:
        polytope = simplify(polytope, int(max_facets)).polytope
    return polytope


def largest_cluster(means: np.ndarray, spacing: float = 4.0) -> tuple[np.ndarray, float]:
    """``--crop auto`` for splats: the means in the connected cluster holding the most.

    Means fall into the cells of a grid of edge ``c = spacing x`` the median distance from a
    mean to its nearest other; cells sharing a face, edge or corner are connected (so two
    means at most ``c`` apart are always in one cluster). Floaters apart from the object go;
    a support it stands on (a floor, a table) stays, and needs ``--crop``.

    Returns:
        (N,) bool mask of the kept means and the cell edge ``c``.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    means = np.asarray(means, np.float64)
    if len(means) < 3:
        return np.ones(len(means), bool), 0.0
    nearest = cKDTree(means).query(means, k=2)[0][:, 1]
    cell = float(spacing * np.median(nearest))
    if not cell > 0:
        return np.ones(len(means), bool), 0.0
    keys = np.floor((means - means.min(axis=0)) / cell)
    cells, owner, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    pairs = cKDTree(cells).query_pairs(r=1.0, p=np.inf, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (len(cells),) * 2)
    _, label = connected_components(graph, directed=False)
    sizes = np.bincount(label, weights=counts)
    return label[owner.reshape(-1)] == int(np.argmax(sizes)), cell


def splats_on_mesh(
    mesh, count: int, seed: int = 0, scale_range=(2e-4, 1e-3), opacity: float = 0.9
) -> Gaussians:
    """A synthetic splat of a mesh (tests, benchmarks): Gaussians at ``count`` surface samples
    and at every vertex, with random rotations and log-uniform anisotropic scales."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    samples = np.asarray(mesh.sample(count, seed=seed))
    means = np.vstack([samples, np.asarray(mesh.vertices)])
    low, high = np.log(scale_range[0]), np.log(scale_range[1])
    return Gaussians(
        means=means,
        rotations=Rotation.random(len(means), random_state=seed).as_matrix(),
        scales=np.exp(rng.uniform(low, high, (len(means), 3))),
        opacities=np.full(len(means), float(opacity)),
        colours=rng.uniform(0, 1, (len(means), 3)),
    )
