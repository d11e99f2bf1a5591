"""Benchmark: the hull of a Gaussian-splat PLY of the quadrotor against its targets.

A synthetic splat of the procedural quadrotor (Gaussians at surface samples and at every
vertex, random rotations, log-uniform anisotropic scales of 0.2-1 mm, plus faint and far
floaters) is written as a 3DGS PLY and hulled by ``nerfreach hull`` with a crop box. Printed
beside the targets: the Gaussians kept and dropped, the hull's IoU with the mesh's convex hull
(target >= 0.9), the coverage of the mesh surface (target 1.0), the largest distance outside
the hull of Monte Carlo points on the kept Gaussians' 3-sigma ellipsoids (target <= 0), the
facets and the wall time. Exits 1 when a target is missed.

    .venv/bin/python benchmarks/bench_splats.py [--samples 4000,200000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from nerfreach.cli import main as nerfreach
from nerfreach.geometry import Polytope
from nerfreach.nerf.capture.objects import quadrotor_mesh
from nerfreach.nerf.extraction.splats import Gaussians, splats_on_mesh, write_splat_ply

TARGETS = {"iou": 0.9, "coverage": 1.0}


def _with_floaters(gaussians: Gaussians, mesh, seed: int) -> Gaussians:
    """The splat plus 2 % faint Gaussians around the object and 1 % opaque ones far away."""
    faint = splats_on_mesh(mesh.copy().apply_scale(1.3), len(gaussians) // 50, seed, opacity=0.01)
    far = splats_on_mesh(mesh, len(gaussians) // 100, seed + 1)
    far = Gaussians(
        far.means + [2.0, 0.0, 0.0], far.rotations, far.scales, far.opacities, far.colours
    )
    parts = [
        (g.means, g.rotations, g.scales, g.opacities, g.colours) for g in (gaussians, faint, far)
    ]
    return Gaussians(*[np.concatenate(column) for column in zip(*parts, strict=True)])


def _worst_outside(hull: Polytope, gaussians: Gaussians, per: int = 8, seed: int = 0) -> float:
    """The largest excess of Monte Carlo points on the ellipsoids over the hull's facets."""
    rng = np.random.default_rng(seed)
    worst = -np.inf
    for start in range(0, len(gaussians), 20000):
        part = slice(start, start + 20000)
        z = rng.normal(size=(len(gaussians.means[part]), per, 3))
        z /= np.linalg.norm(z, axis=2, keepdims=True)
        local = 3.0 * gaussians.scales[part, None, :] * z
        points = gaussians.means[part, None, :] + np.einsum(
            "nij,npj->npi", gaussians.rotations[part], local
        )
        worst = max(worst, float((points.reshape(-1, 3) @ hull.A.T - hull.b).max()))
    return worst


def run_case(samples: int, folder: Path) -> list:
    """Writes, hulls and scores one splat; prints one line; returns its targets."""
    from _report import Target

    mesh = quadrotor_mesh()
    mesh.export(folder / "quadrotor.obj")
    gaussians = splats_on_mesh(mesh, samples, seed=0)
    write_splat_ply(folder / "splat.ply", _with_floaters(gaussians, mesh, seed=1))
    out = folder / f"object_{samples}"
    args = ["hull", str(folder / "splat.ply"), "--out", str(out), "--crop", "0,0,0,0,0,0,1,1,1"]
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # its summary; the line below says it
        status = nerfreach([*args, "--ground-truth", str(folder / "quadrotor.obj")])
    seconds = time.perf_counter() - start
    if status != 0:
        print(f"samples {samples}: nerfreach hull exited {status} (MISSED)")
        return [Target(f"{samples} samples: hull command exits 0", False, "==", True, "", True)]
    metrics = json.loads((out / "metrics.json").read_text())
    hull_json = json.loads((out / "hull.json").read_text())
    hull = Polytope.from_halfspaces(hull_json["A"], hull_json["b"])
    worst = _worst_outside(hull, gaussians)
    met = {
        "iou": metrics["iou"] >= TARGETS["iou"],
        "coverage": metrics["coverage"] >= TARGETS["coverage"],
        "ellipsoids": worst <= 1e-9,
        "kept": metrics["splats"]["kept"] == len(gaussians),
    }
    counts = metrics["splats"]
    print(
        f"samples {samples}: {counts['gaussians']} Gaussians, {counts['dropped_opacity']} "
        f"below opacity, {counts['dropped_crop']} outside the crop, {counts['kept']} kept "
        f"(expected {len(gaussians)}); IoU {metrics['iou']:.4f} (>= {TARGETS['iou']}), "
        f"coverage {metrics['coverage']:.4f} (1.0), ellipsoid points outside by at most "
        f"{worst * 1000:.3g} mm (<= 0), {metrics['facets']} facets, {seconds:.1f} s "
        f"(whole hull command) -> {'met' if all(met.values()) else 'MISSED'}"
    )
    name = f"{samples} samples"
    return [
        Target(f"{name}: IoU against the mesh's hull", metrics["iou"], ">=", TARGETS["iou"]),
        Target(f"{name}: coverage", metrics["coverage"], ">=", 1.0, correctness=True),
        Target(f"{name}: ellipsoid points outside (m)", worst, "<=", 1e-9, correctness=True),
        Target(f"{name}: Gaussians kept", counts["kept"], "==", len(gaussians), correctness=True),
        Target(f"{name}: hull command", seconds, "<=", 60.0, "s"),
    ]


def main() -> int:
    """Runs the cases; exit status 1 when any target is missed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", default="4000,200000", help="surface samples per case")
    parser.add_argument("--keep", type=Path, default=None, help="keep the files in DIR")
    parser.add_argument("--quick", action="store_true", help="one small case (1000 samples)")
    args = parser.parse_args()
    from _report import write_results

    samples = [1000] if args.quick else [int(n) for n in args.samples.split(",")]
    with tempfile.TemporaryDirectory() as temporary:
        folder = args.keep or Path(temporary)
        folder.mkdir(parents=True, exist_ok=True)
        targets = [target for n in samples for target in run_case(n, folder)]
    return write_results("splats", {"samples": samples}, targets, quick=args.quick)


if __name__ == "__main__":
    sys.exit(main())
