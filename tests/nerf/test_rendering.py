"""Volume rendering and ray conventions against closed forms and brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerfreach.nerf.config import FieldConfig, SamplingConfig
from nerfreach.nerf.fields.voxel import VoxelRadianceField
from nerfreach.nerf.rendering.compositing import (
    composite,
    compositing_weights,
    render_rays,
    termination_fraction,
)
from nerfreach.nerf.rendering.rays import camera_rays, intersect_box, project_points
from nerfreach.nerf.rendering.samplers import march_rays
from nerfreach.nerf.training.losses import RayBatch, free_space

torch.set_num_threads(1)


def _slab_samples(sigma: float, start: float, length: float, count: int):
    step = length / count
    distances = start + (torch.arange(count, dtype=torch.float64) + 0.5) * step
    alpha = torch.full((count,), 1.0 - math.exp(-sigma * step), dtype=torch.float64)
    return distances, alpha, step


def test_constant_slab_opacity_matches_closed_form():
    sigma, start, length = 7.0, 0.4, 0.3
    distances, alpha, _ = _slab_samples(sigma, start, length, 300)
    ray_index = torch.zeros(300, dtype=torch.long)
    weights, transmittance = compositing_weights(alpha, ray_index, 1)
    assert float(weights.sum()) == pytest.approx(1.0 - math.exp(-sigma * length), rel=1e-9)
    # T_i = exp(-sigma * (t_i - start - step / 2)) exactly for the discrete quadrature
    expected_t = torch.exp(-sigma * (distances - start - length / 600))
    assert torch.allclose(transmittance, expected_t, rtol=1e-9)


def test_constant_slab_expected_depth_matches_continuous_closed_form():
    sigma, start, length = 5.0, 1.0, 0.5
    distances, alpha, _ = _slab_samples(sigma, start, length, 4000)
    ray_index = torch.zeros(4000, dtype=torch.long)
    weights, _ = compositing_weights(alpha, ray_index, 1)
    colours = torch.zeros(4000, 3, dtype=torch.float64)
    output = composite(
        weights, colours, distances, ray_index, 1, torch.ones(3, dtype=torch.float64)
    )
    opacity = 1.0 - math.exp(-sigma * length)
    # E[t | absorbed in slab] = start + 1/sigma - L exp(-sigma L) / (1 - exp(-sigma L))
    expected = start + 1.0 / sigma - length * math.exp(-sigma * length) / opacity
    assert float(output.distance[0]) == pytest.approx(expected, abs=1e-4)
    assert float(output.opacity[0]) == pytest.approx(opacity, rel=1e-9)
    # black emitters in front of a white background: rgb = 1 - opacity
    assert torch.allclose(output.rgb[0], torch.full((3,), 1.0 - opacity, dtype=torch.float64))


def test_termination_fraction_matches_numerical_integration():
    # light entering an interval of optical depth x stops at s in [0, 1] with density
    # x exp(-x s); its mean position given that it stops there, by the trapezoidal rule
    s = np.linspace(0.0, 1.0, 200001)
    for x in (1e-5, 3e-3, 0.02, 0.3, 1.0, 4.0, 25.0, 120.0):
        density = x * np.exp(-x * s)
        expected = np.trapezoid(s * density, s) / np.trapezoid(density, s)
        got = float(termination_fraction(torch.tensor(x, dtype=torch.float64)))
        assert got == pytest.approx(expected, abs=1e-6), x


def test_rendered_depth_of_an_opaque_box_is_exact_at_a_coarse_step():
    # a constant field: light stops at entry + 1 / sigma on average; with the samples at
    # their interval centres it would come out up to half a step deeper
    field = VoxelRadianceField([-1.0] * 3, [1.0] * 3, FieldConfig(), num_voxels=9**3)
    sampling = SamplingConfig(step_ratio=0.8)
    with torch.no_grad():
        # dense (optical depth 2.7 a step, light stops in the first steps) and faint (0.06 a
        # step, half the light passes the box)
        for raw in (8.0, 2.0):
            field.density.fill_(raw)
            sigma = float(field.density_per_metre(torch.zeros(1, 3)))
            origins = torch.tensor([[-3.0, 0.1, 0.2], [0.3, -3.0, -0.1]])
            directions = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
            output, _ = render_rays(field, origins, directions, sampling, torch.ones(3))
            length = 2.0
            opacity = 1.0 - math.exp(-sigma * length)
            expected = 2.0 + 1.0 / sigma - length * math.exp(-sigma * length) / opacity
            assert output.opacity.numpy() == pytest.approx([opacity] * 2, rel=1e-4)
            assert output.distance.numpy() == pytest.approx([expected] * 2, abs=1e-4)


def test_free_space_term_is_the_light_stopped_before_the_depth_target():
    # a constant field over [-1, 1]^3 (sigma per metre): a ray entering at distance 2 has
    # lost 1 - exp(-sigma (d - 2)) of its light by distance d, so the weight more than
    # m voxels before a target z is that at d = z - m voxel (to within one fine step)
    field = VoxelRadianceField([-1.0] * 3, [1.0] * 3, FieldConfig(), num_voxels=9**3)
    sampling = SamplingConfig(step_ratio=0.02)
    with torch.no_grad():
        field.density.fill_(3.0)
        sigma = float(field.density_per_metre(torch.zeros(1, 3)))
        origins = torch.tensor([[-3.0, 0.1, 0.2], [-3.0, -0.2, 0.3], [0.2, -3.0, 0.1]])
        directions = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        output, samples = render_rays(field, origins, directions, sampling, torch.ones(3))
        voxel, margin = field.voxel_size, 0.5
        targets = torch.tensor([2.4, 0.0, 2.9])  # the second ray has no depth
        batch = RayBatch(torch.zeros(3, 3), None, targets, torch.ones(3))
        got = float(free_space(output, samples, batch, voxel, margin))
        stopped = [1.0 - math.exp(-sigma * (z - margin * voxel - 2.0)) for z in (2.4, 2.9)]
        step = sampling.step_ratio * voxel
        assert got == pytest.approx(sum(stopped) / 2, abs=sigma * step)
        assert sigma * step < 0.02  # the tolerance is tight against the values (0.4-0.9)
        # nothing in front of the targets: no charge
        batch = RayBatch(torch.zeros(3, 3), None, torch.tensor([2.0, 0.0, 1.9]), torch.ones(3))
        assert float(free_space(output, samples, batch, voxel, margin)) == 0.0


def test_packed_weights_equal_brute_force_products():
    generator = torch.Generator().manual_seed(3)
    counts = [5, 0, 1, 7, 3]
    alpha = torch.rand(sum(counts), generator=generator, dtype=torch.float64) * 0.9
    ray_index = torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))
    weights, _ = compositing_weights(alpha, ray_index, len(counts))
    expected, position = [], 0
    for count in counts:
        transmittance = 1.0
        for a in alpha[position : position + count].tolist():
            expected.append(transmittance * a)
            transmittance *= 1.0 - a
        position += count
    assert torch.allclose(weights, torch.tensor(expected, dtype=torch.float64), atol=1e-12)
    colours = torch.rand(sum(counts), 3, generator=generator, dtype=torch.float64)
    background = torch.tensor([0.2, 0.4, 0.6], dtype=torch.float64)
    output = composite(weights, colours, torch.ones_like(alpha), ray_index, len(counts), background)
    assert float(output.opacity[1]) == 0.0  # a ray without samples shows the background
    assert torch.allclose(output.rgb[1], background)


def test_gradients_flow_through_compositing():
    alpha = torch.tensor([0.2, 0.5, 0.3, 0.9], dtype=torch.float64, requires_grad=True)
    ray_index = torch.tensor([0, 0, 1, 1])
    weights, _ = compositing_weights(alpha, ray_index, 2)
    weights.sum().backward()
    # d/d alpha_0 of (1 - (1-a0)(1-a1)) = 1 - a1
    assert float(alpha.grad[0]) == pytest.approx(0.5)
    assert float(alpha.grad[3]) == pytest.approx(1.0 - 0.3)


def test_ray_through_pixel_projects_back_to_its_centre():
    rng = np.random.default_rng(1)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation *= np.sign(np.linalg.det(rotation))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, [0.3, -0.2, 1.0]
    fx, fy, cx, cy = 50.0, 55.0, 16.0, 15.0
    rows, cols = np.array([0, 7, 29]), np.array([3, 16, 31])
    origins, directions, z_scale = camera_rays(pose, fx, fy, cx, cy, rows, cols)
    points = origins + directions * 2.0

    class Cameras:
        camera_to_world = pose[None]

    Cameras.fx, Cameras.fy, Cameras.cx, Cameras.cy = [np.array([v]) for v in (fx, fy, cx, cy)]
    uv, depth = project_points(Cameras, 0, points)
    assert np.allclose(uv, np.stack([cols + 0.5, rows + 0.5], axis=1))
    assert np.allclose(depth, 2.0 * z_scale)


def test_box_intersection_and_marching_respects_mask():
    origins = torch.tensor([[-2.0, 0.0, 0.0], [-2.0, 5.0, 0.0]])
    directions = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    lower, upper = -torch.ones(3), torch.ones(3)
    t_near, t_far = intersect_box(origins, directions, lower, upper)
    assert torch.allclose(t_near[0], torch.tensor(1.0)) and torch.allclose(
        t_far[0], torch.tensor(3.0)
    )
    assert bool(t_far[1] <= t_near[1])
    samples = march_rays(origins, directions, lower, upper, 0.1, 100, lambda p: p[:, 0] > 0)
    assert samples.positions.shape[0] == 10
    assert bool((samples.ray_index == 0).all()) and bool((samples.positions[:, 0] > 0).all())
