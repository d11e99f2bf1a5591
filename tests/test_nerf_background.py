"""The contracted background grid and the median-depth point of a ray."""

from __future__ import annotations

import numpy as np
import torch

from nerfreach.nerf.background import BackgroundField, contract
from nerfreach.nerf.point_cloud import _median_distance
from nerfreach.nerf.rendering import RenderOutput
from nerfreach.nerf.sampling import RaySamples


def test_contraction_is_identity_inside_bounded_and_radially_monotone():
    rng = np.random.default_rng(0)
    inside = torch.tensor(rng.uniform(-0.5, 0.5, (100, 3)), dtype=torch.float64)
    assert torch.allclose(contract(inside), inside)
    direction = torch.tensor([[0.6, 0.0, 0.8]], dtype=torch.float64)
    radii = torch.tensor([1.0, 1.5, 3.0, 10.0, 1e6], dtype=torch.float64)[:, None]
    norms = contract(radii * direction).norm(dim=-1)
    # closed form 2 - 1/r beyond the unit ball; continuous at r = 1; below 2 everywhere
    assert torch.allclose(norms, 2.0 - 1.0 / radii[:, 0])
    assert bool((norms[1:] > norms[:-1]).all()) and bool((norms < 2.0).all())


def _rays(count=64):
    rng = np.random.default_rng(1)
    origins = torch.tensor(rng.normal(size=(count, 3)) * 0.1 + [0, 0, 1.5], dtype=torch.float32)
    directions = torch.tensor(rng.normal(size=(count, 3)), dtype=torch.float32)
    return origins, directions / directions.norm(dim=1, keepdim=True)


def test_empty_background_shows_its_far_colour_and_dense_one_its_grid_colour():
    lower, upper = torch.tensor([-0.2, -0.2, -0.2]), torch.tensor([0.2, 0.2, 0.2])
    background = BackgroundField(lower, upper, resolution=16, samples=24)
    origins, directions = _rays()
    with torch.no_grad():
        background.grid[:, 0] = -30.0  # no density anywhere
        background.far_colour[:] = torch.tensor([2.0, -1.0, 0.0])
        empty = background.render(origins, directions)
        assert torch.allclose(
            empty, torch.sigmoid(background.far_colour).expand_as(empty), atol=1e-5
        )
        background.grid[:, 0] = 30.0  # opaque everywhere: the first sample's colour
        background.grid[:, 1:] = torch.tensor([1.0, 0.0, -1.0])[:, None, None, None]
        dense = background.render(origins, directions)
        expected = torch.sigmoid(torch.tensor([1.0, 0.0, -1.0]))
        assert torch.allclose(dense, expected.expand_as(dense), atol=1e-4)


def test_background_colour_has_gradients_for_training():
    lower, upper = torch.tensor([-0.2, -0.2, -0.2]), torch.tensor([0.2, 0.2, 0.2])
    background = BackgroundField(lower, upper, resolution=8, samples=8)
    origins, directions = _rays(16)
    background.render(origins, directions, torch.rand(16)).sum().backward()
    assert background.grid.grad.abs().sum() > 0 and background.far_colour.grad.abs().sum() > 0


def test_median_distance_interpolates_inside_the_crossing_sample():
    step = 0.1
    distances = torch.tensor([0.05, 0.15, 0.25, 0.35, 0.05, 0.15], dtype=torch.float32)
    ray_index = torch.tensor([0, 0, 0, 0, 1, 1])
    weights = torch.tensor([0.1, 0.2, 0.4, 0.3, 0.1, 0.1])
    samples = RaySamples(distances[:, None].expand(6, 3), ray_index, distances, step)
    output = RenderOutput(
        rgb=torch.zeros(2, 3),
        opacity=torch.tensor([1.0, 0.2]),
        distance=torch.tensor([0.235, 0.1]),
        weights=weights,
    )
    median = _median_distance(samples, output, 2)
    # ray 0: 0.3 before the third sample, which holds 0.4: half of it reaches 1/2, so the
    # crossing is the middle of [0.2, 0.3); ray 1 never reaches 1/2 and keeps its mean
    assert torch.allclose(median, torch.tensor([0.25, 0.1]), atol=1e-6)
