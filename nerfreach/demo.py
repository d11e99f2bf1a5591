"""The whole mission on the embedded default objects (``nerfreach demo`` / ``make demo``).

Steps, each cached under the output folder and skipped when its inputs did not change:

1. write the procedural quadrotor mesh;
2. capture a multi-view RGB-D dataset of it (Drake ``RenderEngineVtk``);
3. train the radiance field on the CPU;
4. extract its point cloud and inflated convex hull;
5. draw the reachable sets of the double integrator (the paper's Fig. 1);
6. simulate scenario S1 with the NeRF hull as the robot body and S2 with it as the goal set.

A step's cache key is a hash of its parameters and of the files it reads; it is stored in
``<step>/.nerfreach-step.json`` after the step succeeds, so an interrupted step reruns.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nerfreach.io_utils import atomic_write_json, atomic_write_text

STAMP_NAME = ".nerfreach-step.json"


@dataclasses.dataclass(frozen=True)
class DemoSettings:
    """Parameters of the default mission."""

    object_name: str = "quadrotor"
    """Built-in object reconstructed by the NeRF (``nerfreach.nerf.capture.objects.OBJECTS``)."""
    views: int = 48
    """Number of camera views captured around the object."""
    image_size: int = 128
    """Width and height of each captured image, in pixels."""
    preset: str = "fast"
    """Trainer preset."""
    use_depth: bool = True
    """Train with the depth images as well as the colours."""
    train_iterations: int | None = None
    """Training iterations; None takes the preset's count."""
    seed: int = 0
    """Seed of capture jitter, training and the scenarios' random obstacles."""


def _hash_files(paths: list[Path]) -> str:
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(str(path.name).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _hash_tree(folder: Path) -> str:
    files = [p for p in folder.rglob("*") if p.is_file() and p.name != STAMP_NAME]
    return _hash_files(files)


def _cached_step(
    name: str,
    folder: Path,
    key: dict[str, Any],
    run: Callable[[], Any],
    force: bool,
) -> bool:
    """Runs ``run`` unless ``folder`` holds a stamp with the same ``key``; returns True if run."""
    stamp = folder / STAMP_NAME
    key_text = json.dumps(key, sort_keys=True)
    if not force and stamp.exists():
        try:
            if json.loads(stamp.read_text()).get("key") == key_text:
                print(f"[{name}] up to date: {folder}")
                return False
        except (OSError, json.JSONDecodeError):
            pass
    print(f"[{name}] running -> {folder}")
    start = time.perf_counter()
    run()
    atomic_write_json(stamp, {"key": key_text, "seconds": time.perf_counter() - start})
    print(f"[{name}] done in {time.perf_counter() - start:.1f} s")
    return True


def run_demo(
    out: str | Path = "outputs", force: bool = False, settings: DemoSettings | None = None
):
    """Runs the default mission into ``out`` and prints where its results are.

    Returns:
        A dict of the main output paths.
    """
    from nerfreach.diagrams.capture import capture_dataset
    from nerfreach.nerf.capture.objects import write_object
    from nerfreach.nerf.extraction.extract import extract_object
    from nerfreach.nerf.training.loop import train_model
    from nerfreach.runs import simulate

    settings = settings or DemoSettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = dataclasses.asdict(settings)

    objects_dir = out / "objects"
    mesh_path = objects_dir / f"{settings.object_name}.obj"
    _cached_step(
        "object",
        objects_dir,
        {"object": settings.object_name, "code": _source_hash("nerf/capture/objects.py")},
        lambda: write_object(settings.object_name, mesh_path),
        force,
    )

    dataset_dir = out / "dataset"
    _cached_step(
        "capture",
        dataset_dir,
        {
            "mesh": _hash_files([mesh_path]),
            "views": settings.views,
            "size": settings.image_size,
            "seed": settings.seed,
            "code": _source_hash(
                "nerf/capture/*.py",
                "nerf/data/*.py",
                "nerf/data/formats/*.py",
                "diagrams/capture*.py",
            ),
        },
        lambda: capture_dataset(
            mesh_path,
            dataset_dir,
            views=settings.views,
            width=settings.image_size,
            height=settings.image_size,
            seed=settings.seed,
        ),
        force,
    )

    model_dir = out / "model"
    _cached_step(
        "train",
        model_dir,
        {
            "dataset": _hash_tree(dataset_dir),
            "preset": settings.preset,
            "depth": settings.use_depth,
            "seed": settings.seed,
            "iterations": settings.train_iterations,
            "code": _source_hash(
                "nerf/config.py",
                "nerf/data/*.py",
                "nerf/data/formats/*.py",
                "nerf/fields/*.py",
                "nerf/rendering/*.py",
                "nerf/training/*.py",
            ),
        },
        lambda: train_model(
            dataset_dir,
            model_dir,
            preset=settings.preset,
            use_depth=settings.use_depth,
            seed=settings.seed,
            max_iterations=settings.train_iterations,
        ),
        force,
    )

    object_dir = out / "object"
    _cached_step(
        "extract",
        object_dir,
        {
            "model": _hash_tree(model_dir),
            "mesh": _hash_files([mesh_path]),
            "code": _source_hash("nerf/**/*.py", "geometry/*.py"),
        },
        lambda: extract_object(model_dir, object_dir, ground_truth=mesh_path),
        force,
    )

    figures_dir = out / "figures"
    _cached_step(
        "reachable sets",
        figures_dir,
        {"code": _source_hash("reach/*.py", "geometry/*.py")},
        lambda: _draw_reachable_sets(figures_dir / "reachable_sets.png"),
        force,
    )

    hull_json = object_dir / "hull.json"
    scenario_files = demo_scenario_files(hull_json, out / "scenarios", seed=settings.seed)
    runs: dict[str, Path] = {}
    for name, scenario_file in scenario_files.items():
        run_dir = out / "runs" / name
        _cached_step(
            f"simulate {name}",
            run_dir,
            {
                "scenario": _hash_files([scenario_file, hull_json]),
                "code": _source_hash(
                    "io_utils.py",
                    "plots.py",
                    "geometry/*.py",
                    "reach/*.py",
                    "planning/*.py",
                    "systems/*.py",
                    "diagrams/*.py",
                    "scenarios/*",
                ),
            },
            lambda scenario_file=scenario_file, run_dir=run_dir: simulate(scenario_file, run_dir),
            force,
        )
        runs[name] = run_dir

    summary = _summarise(out, object_dir, runs, params)
    return summary


def demo_scenario_files(hull_json: Path, folder: Path, seed: int = 0) -> dict[str, Path]:
    """Writes the paper's S1 and S2 with the NeRF hull substituted; returns their paths.

    S1 takes the hull as the robot body; S2 takes it as the goal set, placed at the packaged
    goal position. Paths in the files are relative, so the folder can be moved as a whole.
    """
    import yaml

    from nerfreach.scenarios import ObjectSpec, load_scenario, scenario_path

    folder = Path(folder)
    relative_hull = os.path.relpath(Path(hull_json).resolve(), folder.resolve())
    files = {}
    for name in ("s1", "s2"):
        scenario = load_scenario(scenario_path(name), seed=seed)
        if name == "s1":
            scenario = dataclasses.replace(
                scenario, body=ObjectSpec(kind="hull", path=relative_hull)
            )
        else:
            goal = ObjectSpec(kind="hull", path=relative_hull, position=scenario.goal.position)
            scenario = dataclasses.replace(scenario, goal=goal)
        scenario = dataclasses.replace(scenario, source_file="")
        data = dataclasses.asdict(scenario)
        data.pop("source_file", None)
        lines = yaml.safe_dump(data, sort_keys=False, default_flow_style=None).splitlines()
        header = (
            f"# The paper's {name.upper()} with the NeRF-extracted hull as the "
            f"{'robot body' if name == 's1' else 'goal set'} (written by `nerfreach demo`).\n"
        )
        path = folder / f"{name}.yaml"
        text = header + "\n".join(lines) + "\n"
        if not path.exists() or path.read_text() != text:
            atomic_write_text(path, text)
        files[name] = path
    return files


def _draw_reachable_sets(path: Path) -> None:
    from nerfreach.reach.figures import draw_reachable_sets

    draw_reachable_sets(path)


def _source_hash(*patterns: str) -> str:
    """A hash of the package sources matching ``patterns``, so code changes invalidate a step."""
    root = Path(__file__).resolve().parent
    files = {path for pattern in patterns for path in root.glob(pattern) if path.is_file()}
    return _hash_files(sorted(files))


def _summarise(out: Path, object_dir: Path, runs: dict[str, Path], params: dict) -> dict:
    lines = ["", "nerfreach demo: results"]
    summary: dict[str, Any] = {"settings": params, "object": str(object_dir), "runs": {}}
    metrics_path = object_dir / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    if "iou" in metrics:
        summary["hull_metrics"] = metrics
        lines.append(
            "  NeRF hull: IoU {iou:.3f}, Chamfer {chamfer_m:.4f} m, coverage {coverage:.3f}, "
            "{facets} facets".format(**metrics)
        )
    lines.append(f"  hull and point cloud: {object_dir}/hull.obj, {object_dir}/point_cloud.ply")
    for name, run_dir in runs.items():
        metrics = json.loads((run_dir / "metrics.json").read_text())
        summary["runs"][name] = {"folder": str(run_dir), **metrics}
        time_to_goal = metrics["time_to_goal_s"]
        time_text = "-" if time_to_goal is None else f"{time_to_goal:.2f} s"
        lines.append(
            f"  {name}: goal reached {metrics['goal_reached']}, "
            f"time {time_text}, min clearance {metrics['min_clearance_m']:.3f} m, "
            f"collisions {metrics['collisions']}, fallbacks {metrics['fallbacks']}"
        )
        lines.append(f"      recording {run_dir / 'recording.html'}")
        lines.append(f"      figures   {run_dir / 'trajectory.png'}, {run_dir / 'timeseries.png'}")
    lines.append(f"  reachable sets figure: {out / 'figures' / 'reachable_sets.png'}")
    atomic_write_json(out / "summary.json", summary)
    lines.append(f"  summary: {out / 'summary.json'}")
    print("\n".join(lines))
    return summary
