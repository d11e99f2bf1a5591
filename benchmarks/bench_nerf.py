"""Benchmark: train the ``fast`` radiance field on the default quadrotor and extract its hull.

48 views at 128x128 of ``nerfreach.nerf.objects.quadrotor_mesh`` (captured with
``nerfreach.diagrams.capture.capture_dataset`` into a temporary folder, or read from
``--dataset``). For RGB-D and for RGB only, each in its own process (so peak memory is its
own), prints the wall time of train + extract, held-out PSNR, hull IoU, Chamfer distance,
coverage, facets and peak memory, with the targets beside them.

    .venv/bin/python benchmarks/bench_nerf.py [--dataset DIR] [--threads 2] [--iterations N]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGETS = {
    "rgbd": {"iou": 0.95, "seconds": 60.0},
    "rgb": {"iou": 0.90, "seconds": 240.0},
}


def _run_mode(dataset: Path, mode: str, threads: int, iterations: int | None) -> dict:
    import torch

    torch.set_num_threads(threads)
    from nerfreach.nerf.extract import extract_object
    from nerfreach.nerf.trainer import train_model

    with tempfile.TemporaryDirectory(prefix="bench_nerf_") as folder:
        started = time.perf_counter()
        trained = train_model(
            dataset,
            Path(folder) / "model",
            use_depth=(mode == "rgbd"),
            max_iterations=iterations,
            progress=False,
        )
        train_seconds = time.perf_counter() - started
        extracted = extract_object(Path(folder) / "model", Path(folder) / "object")
        total = time.perf_counter() - started
        metrics = json.loads((Path(folder) / "object" / "metrics.json").read_text())
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "mode": mode,
        "seconds": total,
        "train_seconds": train_seconds,
        "extract_seconds": total - train_seconds,
        "psnr": trained["held_out_psnr"],
        "iou": metrics["iou"],
        "exact_hull_iou": metrics.get("exact_hull_iou"),
        "chamfer_m": metrics["chamfer_m"],
        "coverage": metrics["coverage"],
        "margin_m": extracted["margin_m"],
        "voxel_m": extracted["voxel_m"],
        "depth_spread_m": extracted.get("depth_spread_m", 0.0),
        "silhouette_margin_m": extracted.get("silhouette_margin_m", 0.0),
        "margin_needed_m": metrics.get("margin_needed_m"),
        "facets": metrics["facets"],
        "peak_memory_gib": peak_kib / 2**20,
        "iterations": trained["step"],
    }


def _dataset(argument: Path | None, scratch: Path) -> Path:
    if argument is not None:
        return argument
    from nerfreach.diagrams.capture import capture_dataset
    from nerfreach.nerf.objects import write_object

    mesh = write_object("quadrotor", scratch / "quadrotor.obj")
    return Path(capture_dataset(mesh, scratch / "dataset", views=48, width=128, height=128)).parent


def _report(result: dict) -> None:
    target = TARGETS[result["mode"]]
    label = "RGB-D" if result["mode"] == "rgbd" else "RGB only"
    print(f"== {label} ({result['iterations']} iterations)")
    rows = [
        (
            "wall time train + extract",
            f"{result['seconds']:.1f} s",
            f"<= {target['seconds']:.0f} s",
        ),
        ("  of which train", f"{result['train_seconds']:.1f} s", ""),
        ("  of which extract", f"{result['extract_seconds']:.1f} s", ""),
        ("held-out PSNR", f"{result['psnr']:.2f} dB", ">= 28 dB"),
        ("hull IoU (inflated)", f"{result['iou']:.4f}", f">= {target['iou']:.2f}"),
        ("hull IoU (before margin)", f"{result['exact_hull_iou']:.4f}", ""),
        ("Chamfer (symmetric mean)", f"{result['chamfer_m'] * 1000:.2f} mm", ""),
        ("coverage", f"{result['coverage']:.4f}", "= 1.0"),
        ("margin (default rule)", f"{result['margin_m'] * 1000:.2f} mm", ""),
        ("  one voxel", f"{result['voxel_m'] * 1000:.2f} mm", ""),
        ("  depth spread", f"{result['depth_spread_m'] * 1000:.2f} mm", ""),
        ("  silhouette residual", f"{result['silhouette_margin_m'] * 1000:.2f} mm", ""),
        ("margin needed for coverage", f"{result['margin_needed_m'] * 1000:.2f} mm", ""),
        ("facets", f"{result['facets']}", ""),
        ("peak memory", f"{result['peak_memory_gib']:.2f} GiB", "<= 4 GiB"),
    ]
    for name, value, goal in rows:
        print(f"  {name:<28} {value:>12}   {goal}")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--dataset", type=Path, default=None, help="an existing 48-view dataset")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--iterations", type=int, default=None, help="override the preset")
    parser.add_argument("--modes", default="rgbd,rgb", help="comma list of rgbd, rgb")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(_run_mode(args.dataset, args.child, args.threads, args.iterations)))
        return 0
    with tempfile.TemporaryDirectory(prefix="bench_nerf_data_") as scratch:
        dataset = _dataset(args.dataset, Path(scratch))
        for mode in args.modes.split(","):
            command = [sys.executable, __file__, "--child", mode, "--dataset", str(dataset)]
            command += ["--threads", str(args.threads)]
            if args.iterations is not None:
                command += ["--iterations", str(args.iterations)]
            completed = subprocess.run(command, capture_output=True, text=True, check=False)
            if completed.returncode != 0:
                print(completed.stderr[-3000:], file=sys.stderr)
                return 1
            _report(json.loads(completed.stdout.strip().splitlines()[-1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
