"""Training on the analytic box: quality, extraction, checkpoints, resume, interrupts, errors."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, load_polytope_json
from nerfreach.nerf.config import ExtractConfig, FieldConfig, SamplingConfig, TrainerConfig
from nerfreach.nerf.extraction.extract import extract_object
from nerfreach.nerf.extraction.point_cloud import (
    captured_surface_points,
    depth_step,
    field_point_cloud,
)
from nerfreach.nerf.extraction.quality import intersection_over_union
from nerfreach.nerf.fields.regions import edge_pixels
from nerfreach.nerf.training import run as trainer_module
from nerfreach.nerf.training.checkpoint import load_model, read_checkpoint
from nerfreach.nerf.training.loop import train_model

torch.set_num_threads(1)


def _small_config(iterations: int = 250, checkpoint_every: int = 500) -> TrainerConfig:
    return TrainerConfig(
        iterations=iterations,
        rays_per_batch=1024,
        growth_iterations=(80,),
        occupancy_update_iterations=(80, 160),
        checkpoint_every=checkpoint_every,
        field=FieldConfig(num_voxels_initial=24**3, num_voxels_final=40**3, feature_channels=6),
    )


def _bookkeeping_config(iterations: int, checkpoint_every: int = 500) -> TrainerConfig:
    """:func:`_small_config` with a coarse visual-hull carve, for the tests of checkpoints,
    resuming and flags (they do not look at the scene box the carve bounds)."""
    return dataclasses.replace(
        _small_config(iterations, checkpoint_every), sampling=SamplingConfig(carve_resolution=32)
    )


@pytest.fixture(scope="module")
def dataset(nerf_box):
    return nerf_box.dataset(views=20, size=32, test_every=10)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, dataset):
    out = tmp_path_factory.mktemp("model")
    summary = train_model(dataset, out, config=_small_config(), progress=False)
    return out, summary


@pytest.mark.slow
def test_training_writes_model_folder_and_reaches_quality(nerf_box, trained):
    out, summary = trained
    for name in ("checkpoint.pt", "cameras.json", "train_metrics.json"):
        assert (out / name).is_file()
    for picture in summary["pictures"].values():
        assert picture.endswith(".png") and (out / picture.split("/")[-1]).stat().st_size > 0
    metrics = json.loads((out / "train_metrics.json").read_text())
    assert metrics["step"] == 250 and metrics["use_depth"] is True
    assert metrics["held_out_psnr"] > 20.0
    # the scene box comes from the cameras and silhouettes, and holds the object
    assert np.all(np.array(metrics["scene_lower"]) <= nerf_box.lower)
    assert np.all(np.array(metrics["scene_upper"]) >= nerf_box.upper)


def _box_distance(nerf_box, points: np.ndarray) -> np.ndarray:
    """Signed distance of points (K, 3) to the analytic box's surface (> 0 outside)."""
    outside = np.maximum(points - nerf_box.upper, nerf_box.lower - points).max(axis=1)
    inside = np.minimum(points - nerf_box.lower, nerf_box.upper - points).min(axis=1)
    return np.where(outside > 0, outside, -inside)


def test_captured_depth_points_lie_on_the_box_and_in_the_hull(nerf_box, trained, tmp_path):
    model_dir, _ = trained
    model = load_model(model_dir)
    assert model.depths is not None and model.depths.shape == model.masks.shape
    points = captured_surface_points(model)
    # independent reference: the analytic box; every point lies on one of its faces
    assert len(points) == int((model.masks & (model.depths > 0)).sum()) > 1000
    assert np.abs(_box_distance(nerf_box, points)).max() < 1e-5
    summary = extract_object(model, tmp_path / "object")
    assert summary["captured_depth_points"] == len(points)
    hull = load_polytope_json(tmp_path / "object" / "hull.json")
    assert bool(np.all(hull.contains(points)))
    without = extract_object(
        model, tmp_path / "without", config=ExtractConfig(use_captured_depth=False)
    )
    assert without["captured_depth_points"] == 0 and summary["grid_points"] == 0
    assert without["grid_points"] > 0 and without["measured_free_space_points"] == 0


def test_measured_depth_leaves_out_the_field_points_it_saw_through(nerf_box, trained):
    model = load_model(trained[0])
    measured = field_point_cloud(model)
    field = field_point_cloud(model, ExtractConfig(use_captured_depth=False, use_grid_points=False))
    with_grid = field_point_cloud(model, ExtractConfig(use_captured_depth=False))
    assert measured.grid_points == 0 and with_grid.grid_points > 0 and field.grid_points == 0
    kept = {tuple(point) for point in measured.points}
    dropped = np.array([point for point in field.points if tuple(point) not in kept])
    assert len(dropped) == measured.measured_free_space_points > 0
    assert len(measured) + len(dropped) == len(field)

    # independent reference: the analytic box; a dropped point lies in front of the face its
    # ray measured, so outside the box, while the points kept straddle the faces
    assert _box_distance(nerf_box, dropped).min() > 0
    assert (
        abs(float(np.median(_box_distance(nerf_box, measured.points))))
        < 0.5 * model.field.voxel_size
    )


def test_the_depth_step_is_the_images_rounding():
    rng = np.random.default_rng(0)
    depths = rng.uniform(0.8, 1.2, (4, 16, 16))
    assert depth_step(depths) == 0.0  # float depth varies continuously
    millimetres = np.round(depths * 1000) / 1000
    millimetres[0, :4] = 0.0  # unknown pixels do not count
    assert depth_step(millimetres) == pytest.approx(1e-3, rel=1e-4)
    assert depth_step(np.round(depths * 100) / 100) == pytest.approx(1e-2, rel=1e-4)
    assert depth_step(np.zeros((2, 3, 3))) == 0.0


def test_a_coarse_depth_step_widens_the_margin(trained, tmp_path):
    model = load_model(trained[0])
    voxel = model.field.voxel_size
    fine = extract_object(model, tmp_path / "fine")
    assert fine["depth_rounding_m"] < 1e-6  # the box's depth images are floats
    model.depths = np.round(model.depths * 100) / 100  # as if saved in centimetres
    coarse = extract_object(model, tmp_path / "coarse")
    assert coarse["depth_rounding_m"] == pytest.approx(0.005, rel=1e-3)
    assert coarse["margin_m"] >= 0.5 * voxel + 0.005 - 1e-6
    assert fine["margin_m"] < coarse["margin_m"]


@pytest.mark.slow
def test_extraction_gives_a_covering_hull_with_modest_iou(nerf_box, trained, tmp_path):
    model_dir, _ = trained
    mesh_path = tmp_path / "box.obj"
    nerf_box.mesh().export(mesh_path)
    summary = extract_object(model_dir, tmp_path / "object", ground_truth=mesh_path)
    for name in (
        "point_cloud.ply",
        "hull.obj",
        "hull.json",
        "metrics.json",
        "point_cloud_hull.png",
    ):
        assert (tmp_path / "object" / name).is_file()
    hull_json = json.loads((tmp_path / "object" / "hull.json").read_text())
    assert {"A", "b", "vertices", "margin"} <= set(hull_json)
    metrics = json.loads((tmp_path / "object" / "metrics.json").read_text())
    assert {"iou", "chamfer_m", "coverage", "facets"} <= set(metrics)
    # the default margin: half a voxel plus the field's depth spread, or the silhouette residual
    voxel = load_model(model_dir).field.voxel_size
    expected = max(0.5 * voxel + summary["depth_spread_m"], summary["silhouette_margin_m"])
    assert hull_json["margin"] == pytest.approx(expected) and hull_json["margin"] >= voxel / 2
    assert 0.0 <= summary["depth_spread_m"] < 2 * voxel
    assert summary["silhouette_foreground_pixels"] > 0
    # independent reference: the exact box, and Monte Carlo containment of its surface
    hull = load_polytope_json(tmp_path / "object" / "hull.json")
    truth = Polytope.box(nerf_box.lower, nerf_box.upper)
    assert intersection_over_union(hull, truth) == pytest.approx(metrics["iou"], abs=1e-6)
    assert metrics["iou"] >= 0.55, metrics  # the margin adds the (coarse) field's depth spread
    rng = np.random.default_rng(0)
    corners = (
        np.array(np.meshgrid(*zip(nerf_box.lower, nerf_box.upper, strict=True), indexing="ij"))
        .reshape(3, -1)
        .T
    )
    surface = rng.uniform(nerf_box.lower, nerf_box.upper, size=(5000, 3))
    axis = rng.integers(0, 3, 5000)
    surface[np.arange(5000), axis] = np.where(
        rng.random(5000) < 0.5, nerf_box.lower[axis], nerf_box.upper[axis]
    )
    assert bool(np.all(hull.contains(np.vstack([surface, corners]))))
    assert metrics["coverage"] == 1.0
    assert summary["facets"] == metrics["facets"] == hull.num_facets


@pytest.mark.slow
def test_facet_budget_is_respected(trained, tmp_path):
    model_dir, _ = trained
    summary = extract_object(model_dir, tmp_path / "object", max_facets=12, margin=0.0)
    assert summary["facets"] <= 12
    hull = load_polytope_json(tmp_path / "object" / "hull.json")
    points = trimesh_points(tmp_path / "object" / "point_cloud.ply")
    assert bool(np.all(hull.contains(points, tol=1e-6)))


def trimesh_points(path):
    from nerfreach.nerf.extraction.point_cloud import read_ply

    return read_ply(path).points


@pytest.mark.slow
def test_resume_continues_from_the_saved_step(dataset, tmp_path):
    direct = tmp_path / "direct"
    resumed = tmp_path / "resumed"
    config = _bookkeeping_config(iterations=10, checkpoint_every=5)
    train_model(dataset, direct, config=config, progress=False)
    calls = {"count": 0}
    original = trainer_module.render_rays

    def interrupting(*args, **kwargs):  # stop the run after the step-5 checkpoint
        calls["count"] += 1
        if calls["count"] == 7:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    trainer_module.render_rays = interrupting
    try:
        with pytest.raises(KeyboardInterrupt):
            train_model(dataset, resumed, config=config, progress=False)
    finally:
        trainer_module.render_rays = original
    assert read_checkpoint(resumed / "checkpoint.pt")[1]["step"] == 5
    summary = train_model(dataset, resumed, config=config, progress=False)
    assert summary["resumed"] and summary["step"] == 10
    first = read_checkpoint(direct / "checkpoint.pt")[0]["field"]
    second = read_checkpoint(resumed / "checkpoint.pt")[0]["field"]
    for key in first:
        assert torch.allclose(first[key].float(), second[key].float(), atol=1e-4), key


@pytest.mark.slow
def test_interrupt_keeps_the_last_checkpoint_and_reraises(dataset, tmp_path, monkeypatch):
    calls = {"count": 0}
    original = trainer_module.render_rays

    def interrupting(*args, **kwargs):
        calls["count"] += 1
        if calls["count"] == 13:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "render_rays", interrupting)
    with pytest.raises(KeyboardInterrupt):
        config = _bookkeeping_config(40, checkpoint_every=5)
        train_model(dataset, tmp_path, config=config, progress=False)
    assert read_checkpoint(tmp_path / "checkpoint.pt")[1]["step"] == 10
    assert not list(tmp_path.glob(".checkpoint*"))  # no temporary left behind
    monkeypatch.setattr(trainer_module, "render_rays", original)
    summary = train_model(dataset, tmp_path, config=_bookkeeping_config(12), progress=False)
    assert summary["resumed"] and summary["step"] == 12


def test_model_directory_without_checkpoint_is_a_one_line_error(tmp_path):
    with pytest.raises(NerfreachError, match=str(tmp_path)) as error:
        extract_object(tmp_path, tmp_path / "object")
    assert "\n" not in str(error.value)
    with pytest.raises(NerfreachError, match="not a folder"):
        load_model(tmp_path / "missing")


def test_bad_arguments_are_errors(dataset, tmp_path):
    with pytest.raises(NerfreachError, match="preset"):
        train_model(dataset, tmp_path, preset="slow")
    with pytest.raises(NerfreachError, match="device"):
        train_model(dataset, tmp_path, device="no-such-device")
    with pytest.raises(NerfreachError, match="edge_ray_fraction"):
        bad = TrainerConfig(edge_ray_fraction=1.5)
        train_model(dataset, tmp_path, config=bad, progress=False)
    if not torch.cuda.is_available():
        with pytest.raises(NerfreachError, match="cuda"):
            train_model(dataset, tmp_path, device="cuda")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(NerfreachError, match="unreadable"):
        load_model(tmp_path / "broken")
    shutil.rmtree(tmp_path / "broken")


class _RunsCode:
    """Unpickling this runs ``touch`` on a marker file (what a hostile checkpoint could do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


@pytest.mark.slow
def test_checkpoint_with_a_pickled_callable_is_refused_without_running_it(trained, tmp_path):
    model_dir, _ = trained
    state, _ = read_checkpoint(model_dir / "checkpoint.pt")
    marker = tmp_path / "ran"
    state["payload"] = _RunsCode(marker)
    (tmp_path / "shared").mkdir()
    torch.save(state, tmp_path / "shared" / "checkpoint.pt")
    with pytest.raises(NerfreachError, match="refused") as error:
        load_model(tmp_path / "shared")
    assert "\n" not in str(error.value) and "system" in str(error.value)
    assert not marker.exists()
    # the saved checkpoint itself holds only tensors and plain data
    assert torch.load(model_dir / "checkpoint.pt", weights_only=True)["format"]


@pytest.mark.slow
def test_cli_refuses_the_crafted_checkpoint_in_one_line(trained, tmp_path, capsys):
    from nerfreach.cli import main

    model_dir, _ = trained
    state, _ = read_checkpoint(model_dir / "checkpoint.pt")
    state["payload"] = _RunsCode(tmp_path / "ran")
    (tmp_path / "shared").mkdir()
    torch.save(state, tmp_path / "shared" / "checkpoint.pt")
    status = main(["extract", str(tmp_path / "shared"), "--out", str(tmp_path / "object")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "refused" in lines[0]
    assert not (tmp_path / "ran").exists()


@pytest.mark.slow
def test_a_failed_run_says_so_and_strict_exits_nonzero(dataset, tmp_path, capsys):
    from nerfreach.cli import main

    config = dataclasses.replace(_bookkeeping_config(iterations=3), min_held_out_psnr=60.0)
    summary = train_model(dataset, tmp_path / "model", config=config, progress=False)
    assert summary["failed"] is True and "held-out PSNR" in summary["warning"]
    assert json.loads((tmp_path / "model" / "train_metrics.json").read_text())["failed"]
    assert "FAILED RUN" in capsys.readouterr().err
    # extraction carries the flag into its JSON files; --strict turns it into exit status 1
    status = main(
        ["extract", str(tmp_path / "model"), "--out", str(tmp_path / "object"), "--strict"]
    )
    assert status == 1
    hull = json.loads((tmp_path / "object" / "hull.json").read_text())
    metrics = json.loads((tmp_path / "object" / "metrics.json").read_text())
    assert metrics["failed"] and any("FAILED MODEL" in flag for flag in hull["flags"])
    status = main(["extract", str(tmp_path / "model"), "--out", str(tmp_path / "again")])
    assert status == 0  # without --strict the flags are reported, not fatal


def test_edge_pixels_are_both_sides_of_each_outline_within_one_view():
    rng = np.random.default_rng(4)
    masks = rng.random((3, 9, 11)) < 0.3
    masks[2] = True  # a view filled by the object has no outline (the border is not one)
    band = np.zeros(masks.shape, bool)
    band.reshape(-1)[edge_pixels(masks)] = True
    # brute force: a pixel is on the band when an 8-neighbour in its own view differs from it
    expected = np.zeros(masks.shape, bool)
    for view, row, col in np.ndindex(*masks.shape):
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = row + dr, col + dc
                if 0 <= r < masks.shape[1] and 0 <= c < masks.shape[2]:
                    expected[view, row, col] |= masks[view, r, c] != masks[view, row, col]
    assert np.array_equal(band, expected) and not band[2].any()
