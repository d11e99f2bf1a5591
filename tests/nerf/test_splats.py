"""Hulls of Gaussian splats: PLY reading, ellipsoid supports, coverage, floaters, frames, errors.

The references are independent of the module: scipy's quaternions, hand-written ASCII PLYs,
Monte Carlo points on every kept Gaussian's k-sigma ellipsoid, the mesh's own convex hull, and
a forward dataparser transform composed with scipy's rotations.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nerfreach.cli import main
from nerfreach.cli import objects as cli
from nerfreach.geometry import Polytope
from nerfreach.nerf.capture.objects import quadrotor_mesh
from nerfreach.nerf.extraction.extract import hull_from_splats, load_object_polytope
from nerfreach.nerf.extraction.quality import intersection_over_union
from nerfreach.nerf.extraction.splats import (
    Gaussians,
    SplatSettings,
    ellipsoid_supports,
    is_splat_ply,
    largest_cluster,
    quaternion_matrices,
    read_splat_ply,
    splat_polytope,
    splats_on_mesh,
    to_dataset_frame,
    write_splat_ply,
)

SURFACE_SAMPLES = 1500


def _ellipsoid_points(gaussians: Gaussians, k_sigma: float, per: int, seed: int = 0):
    """Points on the boundary (``|z| = 1``, the worst case) and inside of each ellipsoid."""
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(len(gaussians), per, 3))
    z /= np.linalg.norm(z, axis=2, keepdims=True)
    z[:, per // 2 :] *= rng.random((len(gaussians), per - per // 2, 1)) ** (1 / 3)
    local = k_sigma * gaussians.scales[:, None, :] * z
    return gaussians.means[:, None, :] + np.einsum("nij,npj->npi", gaussians.rotations, local)


def _outside(polytope: Polytope, points: np.ndarray) -> np.ndarray:
    """How far each point lies outside the polytope's inequalities (<= 0: inside)."""
    return (points.reshape(-1, 3) @ polytope.A.T - polytope.b).max(axis=1)


@pytest.fixture(scope="module")
def quadrotor(tmp_path_factory):
    """The quadrotor's splat PLY, its mesh, and its object folder written by the CLI."""
    folder = tmp_path_factory.mktemp("splat")
    mesh = quadrotor_mesh()
    mesh.export(folder / "quadrotor.obj")
    gaussians = splats_on_mesh(mesh, SURFACE_SAMPLES, seed=3)
    write_splat_ply(folder / "splat.ply", gaussians)
    args = ["hull", str(folder / "splat.ply"), "--out", str(folder / "object")]
    assert main([*args, "--ground-truth", str(folder / "quadrotor.obj")]) == 0
    return folder, mesh, gaussians


def test_quaternions_are_scipys_after_normalisation():
    rng = np.random.default_rng(0)
    wxyz = rng.normal(size=(50, 4)) * rng.uniform(0.1, 10, (50, 1))
    expected = Rotation.from_quat(np.roll(wxyz, -1, axis=1)).as_matrix()  # scipy: x, y, z, w
    assert np.allclose(quaternion_matrices(wxyz), expected, atol=1e-12)
    assert np.allclose(quaternion_matrices(np.zeros((1, 4))), np.eye(3))


def test_an_ascii_splat_ply_written_by_hand_is_read_with_its_activations(tmp_path):
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "f_rest_0"]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    rows = np.array(
        [
            [0.1, 0.2, 0.3, 0, 0, 1, 0.0, 1.0, -1.0, 0.5, 0.0, -5.0, -6.0, -7.0, 2, 0, 0, 0],
            [1.0, 2.0, 3.0, 0, 0, 1, 0.0, 0.0, 0.0, 0.0, 2.0, -1.0, 0.0, 1.0, 0, 0, 0, 3],
            [np.nan, 0, 0, 0, 0, 1, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1, 0, 0, 0],
        ]
    )
    header = ["ply", "format ascii 1.0", f"element vertex {len(rows)}"]
    header += [f"property float {name}" for name in names] + ["end_header"]
    body = "\n".join(" ".join(repr(float(v)) for v in row) for row in rows)
    (tmp_path / "s.ply").write_text("\n".join(header) + "\n" + body + "\n")
    assert is_splat_ply(tmp_path / "s.ply")
    gaussians, not_finite = read_splat_ply(tmp_path / "s.ply")
    assert not_finite == 1 and len(gaussians) == 2
    assert np.allclose(gaussians.means, [[0.1, 0.2, 0.3], [1, 2, 3]], atol=1e-7)
    assert np.allclose(gaussians.opacities, [0.5, 1 / (1 + np.exp(-2.0))], atol=1e-7)
    assert np.allclose(gaussians.scales, np.exp([[-5, -6, -7], [-1, 0, 1]]), rtol=1e-6)
    half_turn_z = np.diag([-1.0, -1.0, 1.0])  # quaternion (0, 0, 0, 3): 180 degrees about z
    assert np.allclose(gaussians.rotations, [np.eye(3), half_turn_z], atol=1e-7)
    c0 = 0.28209479177387814
    assert np.allclose(gaussians.colours[0], [0.5, 0.5 + c0, 0.5 - c0], atol=1e-6)


def test_written_splats_read_back(tmp_path):
    gaussians = splats_on_mesh(quadrotor_mesh(), 200, seed=1)
    write_splat_ply(tmp_path / "s.ply", gaussians)
    again, not_finite = read_splat_ply(tmp_path / "s.ply")
    assert not_finite == 0 and len(again) == len(gaussians)
    assert np.allclose(again.means, gaussians.means, atol=1e-6)
    assert np.allclose(again.rotations, gaussians.rotations, atol=1e-6)
    assert np.allclose(again.scales, gaussians.scales, rtol=1e-5)


def _needles(count: int = 25, seed: int = 0) -> Gaussians:
    """Strongly anisotropic Gaussians (100:1) in random rotations."""
    rng = np.random.default_rng(seed)
    return Gaussians(
        means=rng.uniform(-1, 1, (count, 3)),
        rotations=Rotation.random(count, random_state=seed).as_matrix(),
        scales=np.tile([0.2, 0.002, 0.002], (count, 1)),
        opacities=np.ones(count),
    )


def test_supports_match_brute_force_over_the_ellipsoids():
    gaussians = _needles(6)
    directions = Rotation.random(40, random_state=1).apply([1.0, 0.0, 0.0])
    points = _ellipsoid_points(gaussians, 3.0, 20000).reshape(-1, 3)
    brute = (points @ directions.T).max(axis=0)
    supports = ellipsoid_supports(gaussians, directions, 3.0)
    assert np.all(brute <= supports + 1e-12)
    assert np.allclose(brute, supports, rtol=0, atol=2e-3)  # sampled maxima, 0.6 m needles


def test_pruned_supports_equal_every_gaussians_supports(quadrotor):
    """The pruning (inner polytope, bounding balls) leaves out no Gaussian that sets one."""
    _, _, gaussians = quadrotor
    directions = Rotation.random(300, random_state=2).apply([0.0, 0.0, 1.0])
    local = np.einsum("nji,mj->nmi", gaussians.rotations, directions)  # R^T a, every pair
    every = gaussians.means @ directions.T + 3.0 * np.linalg.norm(
        local * gaussians.scales[:, None, :], axis=2
    )
    assert np.allclose(ellipsoid_supports(gaussians, directions, 3.0), every.max(axis=0),
                       rtol=0, atol=1e-15)  # fmt: skip


def test_the_hull_holds_needles_and_a_transposed_rotation_would_not():
    """Fails if the support used diag(s) R a instead of diag(s) R^T a: the same Gaussians
    with transposed rotations give a hull that misses points of the true ellipsoids."""
    gaussians = _needles()
    points = _ellipsoid_points(gaussians, 3.0, 400)
    assert _outside(splat_polytope(gaussians), points).max() <= 1e-9
    transposed = Gaussians(
        gaussians.means,
        gaussians.rotations.transpose(0, 2, 1),
        gaussians.scales,
        gaussians.opacities,
    )
    assert _outside(splat_polytope(transposed), points).max() > 0.05


def test_quadrotor_hull_holds_every_ellipsoid_covers_the_mesh_and_is_tight(quadrotor):
    folder, mesh, gaussians = quadrotor
    hull = load_object_polytope(folder / "object")
    points = _ellipsoid_points(gaussians, 3.0, 24)
    assert _outside(hull, points).max() <= 1e-9
    surface = np.vstack([mesh.sample(20000, seed=5), mesh.vertices])
    assert _outside(hull, surface).max() <= 1e-9  # coverage 1 by an independent sample
    iou = intersection_over_union(hull, Polytope.from_points(mesh.vertices))
    assert iou >= 0.9
    metrics = json.loads((folder / "object" / "metrics.json").read_text())
    assert metrics["coverage"] == 1.0 and metrics["iou"] == pytest.approx(iou)
    assert metrics["splats"]["kept"] == len(gaussians) and not metrics["flags"]
    for name in ("hull.obj", "hull.json", "point_cloud.ply", "point_cloud_hull.png"):
        assert (folder / "object" / name).is_file()


def test_a_facet_budget_still_holds_every_ellipsoid(quadrotor, tmp_path):
    folder, _, gaussians = quadrotor
    summary = hull_from_splats(folder / "splat.ply", tmp_path / "object", max_facets=40)
    hull = load_object_polytope(tmp_path / "object")
    assert summary["facets"] <= 40 and hull.num_facets <= 40
    assert _outside(hull, _ellipsoid_points(gaussians, 3.0, 12)).max() <= 1e-9


def test_floaters_are_dropped_by_opacity_and_crop_and_counted(quadrotor, tmp_path, capsys):
    folder, mesh, gaussians = quadrotor
    rng = np.random.default_rng(7)
    faint = splats_on_mesh(mesh.copy().apply_scale(1.5), 30, seed=8, opacity=0.01)
    far_means = rng.uniform(-1, 1, (20, 3)) + [3.0, 0.0, 0.0]
    far = Gaussians(far_means, Rotation.random(20, random_state=9).as_matrix(),
                    np.full((20, 3), 0.01), np.full(20, 0.9), np.full((20, 3), 0.5))  # fmt: skip
    parts = [
        (g.means, g.rotations, g.scales, g.opacities, g.colours) for g in (gaussians, faint, far)
    ]
    joined = [np.concatenate(column) for column in zip(*parts, strict=True)]
    write_splat_ply(tmp_path / "floaters.ply", Gaussians(*joined))
    crop = "0,0,0,0,0,0,1.2,1.2,1.2"
    args = ["hull", str(tmp_path / "floaters.ply"), "--out", str(tmp_path / "object")]
    assert main([*args, "--crop", crop]) == 0
    out = capsys.readouterr().out
    assert f"{len(faint)} below opacity 0.05, 20 outside the crop, {len(gaussians)} kept" in out
    counts = json.loads((tmp_path / "object" / "metrics.json").read_text())["splats"]
    total = len(gaussians) + len(faint) + 20
    assert counts == {**counts, "gaussians": total, "dropped_opacity": len(faint)}
    assert counts["dropped_crop"] == 20 and counts["kept"] == len(gaussians)
    reference = load_object_polytope(folder / "object")
    hull = load_object_polytope(tmp_path / "object")
    assert hull.volume() == pytest.approx(reference.volume(), rel=1e-9)
    assert main([*args, "--crop", "auto"]) == 0  # the far ones are apart from the object
    counts = json.loads((tmp_path / "object" / "metrics.json").read_text())["splats"]
    assert counts["dropped_opacity"] == len(faint) and counts["dropped_crop"] == 20
    assert main([*args, "--crop", crop, "--min-opacity", "0.005"]) == 0  # faint ones kept
    counts = json.loads((tmp_path / "object" / "metrics.json").read_text())["splats"]
    assert counts["dropped_opacity"] == 0 and counts["kept"] == len(gaussians) + len(faint)


def test_largest_cluster_keeps_the_bigger_of_two_clouds():
    rng = np.random.default_rng(0)
    big, small = rng.normal(size=(500, 3)) * 0.1, rng.normal(size=(100, 3)) * 0.1 + 5.0
    keep, cell = largest_cluster(np.vstack([big, small]))
    assert cell > 0 and keep[:500].all() and not keep[500:].any()


def test_the_dataparser_transform_round_trips(quadrotor, tmp_path):
    folder, _, gaussians = quadrotor
    rotation = Rotation.from_euler("zyx", [0.7, -0.3, 1.9])
    translation, scale = np.array([0.3, -1.2, 0.5]), 0.37
    normalised = Gaussians(
        means=scale * (rotation.apply(gaussians.means) + translation),
        rotations=(rotation * Rotation.from_matrix(gaussians.rotations)).as_matrix(),
        scales=gaussians.scales * scale,
        opacities=gaussians.opacities,
        colours=gaussians.colours,
    )
    write_splat_ply(tmp_path / "normalised.ply", normalised)
    transform = np.hstack([rotation.as_matrix(), translation[:, None]])
    path = tmp_path / "dataparser_transforms.json"
    path.write_text(json.dumps({"transform": transform.tolist(), "scale": scale}))
    back = to_dataset_frame(read_splat_ply(tmp_path / "normalised.ply")[0],
                            rotation.as_matrix(), translation, scale)  # fmt: skip
    assert np.allclose(back.means, gaussians.means, atol=1e-5)
    assert np.allclose(back.rotations, gaussians.rotations, atol=1e-6)
    assert np.allclose(back.scales, gaussians.scales, rtol=1e-5)
    args = ["hull", str(tmp_path / "normalised.ply"), "--out", str(tmp_path / "object")]
    assert main([*args, "--dataparser-transforms", str(path)]) == 0
    reference = load_object_polytope(folder / "object")
    hull = load_object_polytope(tmp_path / "object")
    assert intersection_over_union(hull, reference) > 0.999


def test_a_point_cloud_in_the_normalised_frame_is_mapped_back_too(tmp_path):
    from nerfreach.nerf.extraction.point_cloud import write_ply

    corners = np.array(np.meshgrid([0, 1], [0, 2], [0, 3], indexing="ij")).reshape(3, -1).T
    rotation, translation, scale = Rotation.from_rotvec([0.4, -1.0, 0.2]), np.ones(3), 0.25
    write_ply(tmp_path / "cloud.ply", scale * (rotation.apply(corners) + translation))
    transform = np.hstack([rotation.as_matrix(), translation[:, None]]).tolist()
    path = tmp_path / "dataparser_transforms.json"
    path.write_text(json.dumps({"transform": transform, "scale": scale}))
    args = ["hull", str(tmp_path / "cloud.ply"), "--out", str(tmp_path / "object")]
    assert main([*args, "--dataparser-transforms", str(path)]) == 0
    hull = load_object_polytope(tmp_path / "object")
    assert hull.volume() == pytest.approx(6.0, rel=1e-5) and hull.contains(corners, tol=1e-5).all()


def test_bad_inputs_are_one_line_errors_naming_the_file(tmp_path, capsys):
    gaussians = splats_on_mesh(quadrotor_mesh(), 50, seed=2)
    write_splat_ply(tmp_path / "good.ply", gaussians)
    data = (tmp_path / "good.ply").read_bytes()
    header = data[: data.index(b"end_header")]
    names = ["x", "y", "z", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    (tmp_path / "no_opacity.ply").write_text(
        "\n".join(["ply", "format ascii 1.0", "element vertex 1"])
        + "".join(f"\nproperty float {name}" for name in names)
        + "\nend_header\n0 0 0 -5 -5 -5 1 0 0 0\n"
    )
    (tmp_path / "truncated.ply").write_bytes(data[: len(header) + 200])
    (tmp_path / "bad.json").write_text(json.dumps({"transform": np.eye(4)[:3].tolist()}))
    (tmp_path / "cloud.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\n"
                                         "property float x\nproperty float y\n"
                                         "property float z\nend_header\n")  # fmt: skip
    cases = [
        (["no_opacity.ply"], "missing opacity"),
        (["truncated.ply"], "unreadable"),
        (["good.ply", "--dataparser-transforms", "bad.json"], "'transform' (3x4) and 'scale'"),
        (["cloud.ply", "--k-sigma", "2"], "applies to Gaussian-splat PLYs"),
    ]
    for args, expected in cases:
        out = tmp_path / "object"
        assert main(["hull", str(tmp_path / args[0]), "--out", str(out)] + [
            str(tmp_path / a) if a.endswith(".json") else a for a in args[1:]]) == 2  # fmt: skip
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(lines) == 1 and expected in lines[0], lines
        assert (args[-1] if args[-1].endswith(".json") else args[0]) in lines[0]
        assert not out.exists()


def test_the_cli_defaults_are_the_settings_defaults():
    assert cli.DEFAULT_K_SIGMA == SplatSettings().k_sigma
    assert cli.DEFAULT_MIN_OPACITY == SplatSettings().min_opacity
