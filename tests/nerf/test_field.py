"""The voxel radiance field: shapes, gradients, coarse-to-fine growth, occupancy."""

from __future__ import annotations

import numpy as np
import torch

from nerfreach.nerf.config import FieldConfig, TrainerConfig
from nerfreach.nerf.fields.voxel import VoxelRadianceField, grid_shape_for, spherical_harmonics

torch.set_num_threads(1)
LOWER, UPPER = np.array([-0.3, -0.2, -0.1]), np.array([0.3, 0.2, 0.1])


def _field(voxels=16**3) -> VoxelRadianceField:
    torch.manual_seed(0)
    return VoxelRadianceField(LOWER, UPPER, FieldConfig(num_voxels_initial=voxels))


def test_output_shapes_ranges_and_gradients():
    field = _field()
    positions = (
        torch.rand(50, 3) * torch.tensor(UPPER - LOWER).float() + torch.tensor(LOWER).float()
    )
    directions = torch.nn.functional.normalize(torch.randn(50, 3), dim=-1)
    with torch.no_grad():
        field.features.normal_()
    sigma, rgb = field(positions, directions)
    assert sigma.shape == (50,) and rgb.shape == (50, 3)
    assert bool((sigma > 0).all()) and bool(((rgb >= 0) & (rgb <= 1)).all())
    (sigma.sum() + rgb.sum()).backward()
    for parameter in [field.density, field.features, *field.decoder.parameters()]:
        assert parameter.grad is not None and torch.isfinite(parameter.grad).all()
    assert float(field.density.grad.abs().sum()) > 0


def test_initial_opacity_of_one_voxel_step_is_alpha_init():
    field = _field()
    sigma = field.density_per_metre(torch.zeros(1, 3))
    alpha = 1.0 - torch.exp(-sigma * field.voxel_size)
    assert abs(float(alpha) - field.config.alpha_init) < 1e-6


def test_start_colour_centres_an_untrained_field_on_that_colour():
    rgb = np.array([0.35, 0.32, 0.8])
    positions = torch.rand(400, 3) * torch.tensor(UPPER - LOWER).float()
    positions = positions + torch.tensor(LOWER).float()
    directions = torch.nn.functional.normalize(torch.randn(400, 3), dim=-1)
    field = _field()
    before = field(positions, directions)[1]
    field.start_colour(rgb)
    after = field(positions, directions)[1]
    # the logit shifts by logit(rgb) - bias; what is left is the decoder's small random term
    assert np.abs(after.detach().numpy().mean(0) - rgb).max() < 0.05
    assert np.abs(before.detach().numpy().mean(0) - rgb).max() > 0.1


def test_grid_is_cubic_voxels_over_the_box():
    shape = grid_shape_for(LOWER, UPPER, 20**3)
    extent = UPPER - LOWER
    voxel = extent / np.array(shape)
    assert np.allclose(voxel, voxel.mean(), rtol=0.1)
    assert 0.8 * 20**3 < np.prod(shape) < 1.25 * 20**3


def test_growth_preserves_a_linear_density_exactly():
    field = _field(10**3)
    nodes, _ = field.density_nodes()
    with torch.no_grad():
        field.density.copy_((nodes @ torch.tensor([1.0, -2.0, 3.0])).view(field.density.shape))
    points = (torch.rand(200, 3) * 2 - 1) * 0.9 * torch.tensor(UPPER).float()
    before = field.raw_density(points)
    field.grow(24**3)
    assert np.prod(field.grid_shape) > 10 * 10**3
    assert torch.allclose(field.raw_density(points), before, atol=1e-5)


def test_occupancy_mask_skips_empty_cells_and_outside():
    field = _field()
    field.occupancy = torch.zeros(4, 4, 4, dtype=torch.bool)
    field.occupancy[0, 0, 0] = True  # the cell at the lower corner
    points = torch.tensor([[-0.29, -0.19, -0.09], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert field.occupied(points).tolist() == [True, False, False]
    with torch.no_grad():
        field.density.fill_(-30.0)
    field.update_occupancy(1e-3, None)
    assert not bool(field.occupancy.any())


def test_spherical_harmonics_are_orthonormal_on_the_sphere():
    directions = torch.nn.functional.normalize(torch.randn(200000, 3, dtype=torch.float64), dim=-1)
    basis = spherical_harmonics(directions, 2)
    gram = basis.T @ basis * (4 * np.pi / directions.shape[0])
    assert torch.allclose(gram, torch.eye(9, dtype=torch.float64), atol=0.03)


def test_config_presets_round_trip():
    for name in ("fast", "quality"):
        config = TrainerConfig.preset(name)
        assert TrainerConfig.from_dict(config.to_dict()) == config
    assert (
        TrainerConfig.preset("quality").field.num_voxels_final
        > TrainerConfig().field.num_voxels_final
    )
