"""Benchmark: train the ``fast`` radiance field on captured objects and extract their hulls.

Cases (48 views each, every case in its own process so peak memory is its own):

- ``rgbd``: the quadrotor, white background, RGB-D, 128x128 (issue targets: IoU >= 0.95,
  coverage 1, held-out PSNR >= 28 dB, train + extract <= 60 s on 2 idle cores);
- ``rgb``: the same, RGB only;
- ``room``: the quadrotor inside a textured room, RGB only (no alpha, no depth), lens
  distortion ``k1,k2,p1,p2 = -0.08,0.02,0.001,-0.001``, JPEG 90, 256x256 (IoU >= 0.85,
  coverage 1, PSNR >= 24 dB, <= 5 min);
- ``mug``: the mug in the room, RGB only, 256x256 (same targets);
- ``hd``: the quadrotor in the room at 1080x1920 (portrait), trained and extracted with the
  default caps (train + extract <= 10 min);
- ``real``: a real capture (``--real-data``, default ``../shared/data/fox`` beside the
  repository: instant-ngp's ``data/nerf/fox``, 50 phone photos of a fox head on a wall) with
  the defaults: held-out PSNR >= 22 dB, train + extract <= 10 min, and the hull is the
  object's, not the room's: at most 0.6 camera radii across, its centre within 0.3 camera
  radii of the look-at point, nothing flagged missing. Skipped, saying where to get the data,
  when the folder is absent;
- ``quick`` (``--quick``): the quadrotor, 8 views of 32x32, 10 iterations, a check that the
  pipeline runs; its targets are reported, and only the correctness one counts (a hull was
  written);
- ``floor``, ``table``, ``wall``, ``cushion``: the object on a support in the room
  (``capture_dataset``'s ``placement``): the quadrotor on the floor and against the wall,
  the mug on a table and sunk into a cushion, RGB only, 256x256 (targets as ``room``).

For each case it prints the wall time of train + extract, held-out PSNR, hull IoU, Chamfer
distance, coverage, the margin and its parts, the crop, facets and peak memory beside the
targets, and the load average (``/proc/loadavg``) before and after (the machine may be
shared; compare timings only from the same run). Writes ``outputs/bench/nerf.json``
(``_report``) and exits 1 when a case misses a target.

    .venv/bin/python benchmarks/bench_nerf.py [--cases rgbd,rgb,room,mug,hd] [--threads 2]
        [--iterations N] [--dataset DIR (one case)] [--keep DIR (models and objects)]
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

CASES = {
    "rgbd": {
        "object": "quadrotor",
        "size": (128, 128),
        "capture": {},
        "depth": True,
        "targets": {"iou": 0.95, "psnr": 28.0, "seconds": 60.0},
    },
    "rgb": {
        "object": "quadrotor",
        "size": (128, 128),
        "capture": {},
        "depth": False,
        "targets": {"iou": 0.90, "psnr": 28.0, "seconds": 240.0},
    },
    "room": {
        "object": "quadrotor",
        "size": (256, 256),
        "capture": {
            "background": "room",
            "distortion": {"k1": -0.08, "k2": 0.02, "p1": 0.001, "p2": -0.001},
            "jpeg_quality": 90,
        },
        "depth": False,
        "targets": {"iou": 0.85, "psnr": 24.0, "seconds": 300.0},
    },
    "mug": {
        "object": "mug",
        "size": (256, 256),
        "capture": {"background": "room"},
        "depth": False,
        "targets": {"iou": 0.85, "psnr": 24.0, "seconds": 300.0},
    },
    "hd": {
        "object": "quadrotor",
        "size": (1080, 1920),
        "capture": {"background": "room", "jpeg_quality": 90},
        "depth": False,
        "targets": {"iou": 0.85, "psnr": 24.0, "seconds": 600.0},
    },
    "real": {
        "object": None,
        "size": None,
        "capture": None,
        "depth": False,
        "targets": {"psnr": 22.0, "seconds": 600.0, "across_r": 0.6, "offset_r": 0.3},
    },
    "quick": {
        "object": "quadrotor",
        "size": (32, 32),
        "views": 8,
        "iterations": 10,
        "capture": {},
        "depth": True,
        "targets": {"iou": 0.95, "psnr": 28.0, "seconds": 60.0},
    },
    **{
        placement: {
            "object": thing,
            "size": (256, 256),
            "capture": {"background": "room", "placement": placement},
            "depth": False,
            "targets": {"iou": 0.85, "psnr": 24.0, "seconds": 300.0},
        }
        for placement, thing in (
            ("floor", "quadrotor"),
            ("table", "mug"),
            ("wall", "quadrotor"),
            ("cushion", "mug"),
        )  # fmt: skip
    },
}

REAL_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "fox"
"""Where the ``real`` case looks for its capture by default."""


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _run_case(
    dataset: Path, case: str, threads: int, iterations: int | None, keep: Path | None = None
) -> dict:
    import torch

    torch.set_num_threads(threads)
    from nerfreach.nerf.data.dataset import DEFAULT_MAX_IMAGE_SIDE, load_dataset
    from nerfreach.nerf.extraction.extract import extract_object
    from nerfreach.nerf.training.loop import train_model

    with tempfile.TemporaryDirectory(prefix="bench_nerf_") as scratch:
        folder = scratch if keep is None else keep / case
        started = time.perf_counter()
        # the default cap on the training resolution, as `nerfreach train` applies it
        loaded = load_dataset(dataset, downscale=None, max_image_side=DEFAULT_MAX_IMAGE_SIDE)
        trained = train_model(
            loaded,
            Path(folder) / "model",
            use_depth=CASES[case]["depth"],
            max_iterations=iterations,
            progress=False,
        )
        train_seconds = time.perf_counter() - started
        extracted = extract_object(Path(folder) / "model", Path(folder) / "object")
        total = time.perf_counter() - started
        metrics = json.loads((Path(folder) / "object" / "metrics.json").read_text())
        hull = json.loads((Path(folder) / "object" / "hull.json").read_text())
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    crop = extracted.get("crop", {})
    return {
        **_hull_placement(loaded, hull),
        "case": case,
        "seconds": total,
        "train_seconds": train_seconds,
        "extract_seconds": total - train_seconds,
        "evaluation_seconds": trained.get("evaluation_seconds", 0.0),
        "resolution": trained.get("held_out_resolution"),
        "psnr": trained["held_out_psnr"],
        "iou": metrics.get("iou"),
        "exact_hull_iou": metrics.get("exact_hull_iou"),
        "chamfer_m": metrics.get("chamfer_m"),
        "coverage": metrics.get("coverage"),
        "margin_m": extracted["margin_m"],
        "voxel_m": extracted["voxel_m"],
        "depth_spread_m": extracted.get("depth_spread_m", 0.0),
        "silhouette_margin_m": extracted.get("silhouette_margin_m", 0.0),
        "captured_depth_points": extracted.get("captured_depth_points", 0),
        "grid_points": extracted.get("grid_points", 0),
        "depth_rounding_m": extracted.get("depth_rounding_m", 0.0),
        "measured_free_space_points": extracted.get("measured_free_space_points", 0),
        "photo_region_nodes": (extracted.get("photo_check") or {}).get("largest_nodes"),
        "margin_needed_m": metrics.get("margin_needed_m"),
        "facets": metrics["facets"],
        "crop": crop.get("method", "none"),
        "crop_planes": len(crop.get("planes", [])),
        "flags": extracted.get("flags", []),
        "peak_memory_gib": peak_kib / 2**20,
        "iterations": trained["step"],
        "dataset": str(dataset),
        "downscale": int(loaded.downscale),
        "full_size": [int(loaded.full_width), int(loaded.full_height)],
    }


def _hull_placement(dataset, hull: dict) -> dict:
    """The hull's size and place in camera radii: its widest extent, and its centre's distance
    from where the cameras look."""
    import numpy as np

    from nerfreach.nerf.rendering.rays import look_at_center

    centre = look_at_center(dataset)
    radius = float(np.median(np.linalg.norm(dataset.camera_to_world[:, :3, 3] - centre, axis=1)))
    vertices = np.asarray(hull["vertices"], float) / float(hull.get("metres_per_unit") or 1.0)
    across = float(np.max(np.linalg.norm(vertices[:, None] - vertices[None], axis=-1)))
    middle = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    return {
        "across_r": across / radius,
        "offset_r": float(np.linalg.norm(middle - centre)) / radius,
    }


def _capture(case: str, scratch: Path) -> Path:
    from nerfreach.diagrams.capture import capture_dataset
    from nerfreach.nerf.capture.objects import write_object

    spec = CASES[case]
    mesh = write_object(spec["object"], scratch / f"{spec['object']}.obj")
    width, height = spec["size"]
    return Path(
        capture_dataset(
            mesh,
            scratch / f"dataset_{case}",
            views=spec.get("views", 48),
            width=width,
            height=height,
            progress=False,
            **spec["capture"],
        )
    ).parent


def _report(result: dict, load_before: str, load_after: str) -> None:
    from nerfreach.nerf.config import ExtractConfig

    target = CASES[result["case"]]["targets"]
    spec = CASES[result["case"]]
    if spec["size"] is None:
        what = f"real capture {result['dataset']}"
    else:
        width, height = spec["size"]
        what = (
            f"{spec['object']}, {width}x{height}, {'RGB-D' if spec['depth'] else 'RGB only'}, "
            f"{spec['capture'] or 'white'}"
        )
    print(
        f"== {result['case']}: {what} "
        f"({result['iterations']} iterations; load average {load_before} -> {load_after})"
    )
    needed = result["margin_needed_m"]
    scored = result["iou"] is not None
    number = lambda value, form: "-" if value is None else format(value, form)  # noqa: E731
    rows = [
        (
            "wall time train + extract",
            f"{result['seconds']:.1f} s",
            f"<= {target['seconds']:.0f} s",
        ),
        ("  of which train", f"{result['train_seconds']:.1f} s", ""),
        ("  of which held-out eval", f"{result['evaluation_seconds']:.1f} s", ""),
        ("  of which extract", f"{result['extract_seconds']:.1f} s", ""),
        (
            "training resolution",
            f"{result['resolution']} (1/{result['downscale']} of {result['full_size']})",
            "",
        ),
        ("held-out PSNR", f"{result['psnr']:.2f} dB", f">= {target['psnr']:.0f} dB"),
        ("hull IoU (inflated)", number(result["iou"], ".4f"), f">= {target.get('iou', '-')}"),
        ("hull IoU (before margin)", number(result["exact_hull_iou"], ".4f"), ""),
        (
            "Chamfer (symmetric mean)",
            f"{result['chamfer_m'] * 1000:.2f} mm" if scored else "-",
            "",
        ),
        ("coverage", number(result["coverage"], ".4f"), "= 1.0" if scored else ""),
        (
            "hull across / camera radius",
            f"{result['across_r']:.3f}",
            f"<= {target['across_r']}" if "across_r" in target else "",
        ),
        (
            "hull centre to look-at / radius",
            f"{result['offset_r']:.3f}",
            f"<= {target['offset_r']}" if "offset_r" in target else "",
        ),
        ("margin (default rule)", f"{result['margin_m'] * 1000:.2f} mm", ""),
        ("  half a voxel", f"{result['voxel_m'] * 500:.2f} mm", ""),
        ("  depth spread", f"{result['depth_spread_m'] * 1000:.2f} mm", ""),
        ("  depth rounding (if larger)", f"{result['depth_rounding_m'] * 1000:.2f} mm", ""),
        ("  silhouette residual", f"{result['silhouette_margin_m'] * 1000:.2f} mm", ""),
        (
            "margin needed for coverage",
            f"{needed * 1000:.2f} mm" if needed is not None else "-",
            "",
        ),
        ("captured depth points in the cloud", f"{result['captured_depth_points']}", ""),
        ("field points in measured free space", f"{result['measured_free_space_points']}", ""),
        ("density-grid nodes in the cloud", f"{result['grid_points']}", ""),
        (
            "photo check, largest region",
            "-"
            if result["photo_region_nodes"] is None
            else f"{result['photo_region_nodes']} nodes",
            f"< {ExtractConfig().photo_check_min_nodes} nodes (flag)",
        ),
        ("crop", f"{result['crop'].split(' (')[0]}, {result['crop_planes']} planes", ""),
        ("facets", f"{result['facets']}", ""),
        ("peak memory", f"{result['peak_memory_gib']:.2f} GiB", "<= 4 GiB"),
    ]
    for name, value, goal in rows:
        print(f"  {name:<28} {value:>16}   {goal}")
    for flag in result["flags"]:
        print(f"  flag: {flag}")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--dataset", type=Path, default=None, help="an existing dataset (one case)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--iterations", type=int, default=None, help="override the preset")
    parser.add_argument(
        "--cases", "--modes", default="rgbd,rgb", help=f"comma list of {list(CASES)}"
    )
    parser.add_argument(
        "--keep", type=Path, default=None, help="keep each case's model and object in DIR/CASE"
    )
    parser.add_argument(
        "--real-data",
        type=Path,
        default=REAL_DATA,
        help=f"the real capture of the `real` case (default {REAL_DATA})",
    )
    parser.add_argument("--quick", action="store_true", help="the tiny case 'quick' alone")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        result = _run_case(args.dataset, args.child, args.threads, args.iterations, args.keep)
        print(json.dumps(result))
        return 0
    cases = ["quick"] if args.quick else args.cases.split(",")
    results = []
    unknown = [case for case in cases if case not in CASES]
    if unknown:
        parser.error(f"unknown cases {unknown}; expected some of {list(CASES)}")
    if args.dataset is not None and len(cases) != 1:
        parser.error("--dataset goes with exactly one case")
    with tempfile.TemporaryDirectory(prefix="bench_nerf_data_") as scratch:
        captured: dict[str, Path] = {}
        for case in cases:
            if args.dataset is not None:
                dataset = args.dataset
            elif case == "real":
                dataset = args.real_data
                if not (dataset / "transforms.json").is_file() and not dataset.is_file():
                    print(
                        f"== real: skipped: no capture at {dataset} (get instant-ngp's "
                        "data/nerf/fox, or give --real-data DIR)"
                    )
                    continue
            else:
                key = json.dumps([CASES[case][k] for k in ("object", "size", "capture")])
                if key not in captured:
                    captured[key] = _capture(case, Path(scratch))
                dataset = captured[key]
            command = [sys.executable, __file__, "--child", case, "--dataset", str(dataset)]
            command += ["--threads", str(args.threads)]
            iterations = args.iterations or CASES[case].get("iterations")
            if iterations is not None:
                command += ["--iterations", str(iterations)]
            if args.keep is not None:
                command += ["--keep", str(args.keep.resolve())]
            before = _load()
            completed = subprocess.run(command, capture_output=True, text=True, check=False)
            if completed.returncode != 0:
                print(completed.stderr[-3000:], file=sys.stderr)
                return 1
            results.append(json.loads(completed.stdout.strip().splitlines()[-1]))
            _report(results[-1], before, _load())
    return _write_results(results, quick=args.quick)


def _write_results(results: list[dict], quick: bool) -> int:
    """``outputs/bench/nerf.json``: every case's figures and its targets; the exit code."""
    from _report import Target, write_results

    targets = []
    for result in results:
        goal, case = CASES[result["case"]]["targets"], result["case"]
        targets += [
            Target(f"{case}: train + extract", result["seconds"], "<=", goal["seconds"], "s"),
            Target(f"{case}: held-out PSNR", result["psnr"], ">=", goal["psnr"], "dB"),
            Target(f"{case}: peak memory", result["peak_memory_gib"], "<=", 4.0, "GiB"),
            Target(f"{case}: hull facets", result["facets"], ">=", 4, correctness=True),
        ]
        if "iou" in goal:  # scored against the ground truth
            targets += [
                Target(f"{case}: hull IoU", result["iou"], ">=", goal["iou"]),
                Target(f"{case}: coverage", result["coverage"], ">=", 1.0),
            ]
        else:  # a real capture: the hull is the object's, not the room's
            missing = any("POSSIBLY MISSING" in flag for flag in result["flags"])
            targets += [
                Target(f"{case}: hull across / r", result["across_r"], "<=", goal["across_r"]),
                Target(
                    f"{case}: centre to look-at / r", result["offset_r"], "<=", goal["offset_r"]
                ),
                Target(f"{case}: photo check, nothing missing", not missing, "==", True),
            ]
    figures = {result["case"]: result for result in results}
    return write_results("nerf", figures, targets, quick=quick)


if __name__ == "__main__":
    sys.exit(main())
