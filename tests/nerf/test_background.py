"""The background models (the contracted grid, the shells) and the median-depth point of a
ray."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nerfreach.nerf.fields.background import BackgroundField, ShellBackground, contract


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


def test_start_colour_makes_either_background_render_exactly_that_colour():
    lower, upper = torch.tensor([-0.2, -0.2, -0.2]), torch.tensor([0.2, 0.2, 0.2])
    origins, directions = _rays()
    rgb = torch.tensor([0.35, 0.32, 0.8])
    grid = BackgroundField(lower, upper, resolution=16, samples=24)
    shells = ShellBackground(lower, upper, camera_radius=1.0, shells=6, height=8)
    generator = torch.Generator().manual_seed(2)
    with torch.no_grad():  # any opacities: the weights of a ray sum to one over one colour
        grid.grid[:, 0] = torch.randn(grid.grid[:, 0].shape, generator=generator) * 3
        shells.opacity[:] = torch.randn(shells.opacity.shape[0], generator=generator) * 3
    for background in (grid, shells):
        background.start_colour(rgb.numpy())
        with torch.no_grad():
            rendered = background.render(origins, directions)
        assert torch.allclose(rendered, rgb.expand_as(rendered), atol=1e-5)


def test_background_colour_has_gradients_for_training():
    lower, upper = torch.tensor([-0.2, -0.2, -0.2]), torch.tensor([0.2, 0.2, 0.2])
    background = BackgroundField(lower, upper, resolution=8, samples=8)
    origins, directions = _rays(16)
    background.render(origins, directions, torch.rand(16)).sum().backward()
    assert background.grid.grad.abs().sum() > 0 and background.far_colour.grad.abs().sum() > 0


BOX = (torch.tensor([-0.2, -0.15, -0.1]), torch.tensor([0.2, 0.15, 0.1]))


def _shells(shells=8, height=16, colour_height=24):
    return ShellBackground(
        *BOX, 1.0, shells=shells, height=height, colour_height=colour_height, far_factor=8.0
    )


def _mixed_rays(count=400, seed=2):
    """Origins at the centre, between the box and the cameras, and at the cameras."""
    rng = np.random.default_rng(seed)
    radius = rng.choice([0.0, 0.5, 0.9, 1.0], count)[:, None]
    origins = rng.normal(size=(count, 3))
    origins *= radius / np.linalg.norm(origins, axis=1, keepdims=True)
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return torch.tensor(origins, dtype=torch.float64), torch.tensor(directions, dtype=torch.float64)


def test_shell_crossings_are_where_a_fine_march_crosses_each_shell():
    background = _shells().double()
    origins, directions = _mixed_rays()
    t, valid, unit = background.hits(origins, directions)
    radii = background.radii.numpy()
    near = background.near.numpy()
    assert radii[0] == pytest.approx(float(np.linalg.norm([0.2, 0.15, 0.1])))
    assert near.any() and not near.all() and radii[~near].min() >= 1.05
    lower, upper = (b.numpy() for b in BOX)
    steps = np.linspace(0.0, 20.0, 400_001)
    for ray in range(0, len(origins), 5):
        o, d = origins[ray].numpy(), directions[ray].numpy()
        points = o[None] + steps[:, None] * d[None]
        distance = np.linalg.norm(points, axis=1)
        misses_box = not ((points >= lower) & (points <= upper)).all(axis=1).any()
        expected = []
        for k, r in enumerate(radii):
            if near[k] and not misses_box:
                continue  # a near shell counts only on rays that miss the box
            side = distance > r
            for i in np.flatnonzero(side[1:] != side[:-1]):
                expected.append(steps[i])
        found = t[ray][valid[ray]].numpy()
        assert np.allclose(found, sorted(expected), atol=1e-4), ray  # and in that order
        radius = np.linalg.norm(o[None] + found[:, None] * d[None], axis=1)
        order = radii[background.crossing_shells.numpy()]
        assert np.allclose(radius, order[valid[ray].numpy()])
        assert np.allclose(unit[ray][valid[ray]].norm(dim=-1).numpy(), 1.0)


def test_shell_render_is_a_plain_front_to_back_compositing_of_the_crossings():
    """Each shell of one opacity, the panorama's colour linear in its row (which bilinear
    interpolation reproduces exactly): the colour of a ray is the front-to-back compositing
    of the panorama's colours at its crossing points' directions from the centre."""
    background = _shells().double()
    rng = np.random.default_rng(3)
    opacity_logit = rng.normal(size=background.shells)
    offset, slope = rng.normal(size=3), rng.normal(size=3) / background.colour_height
    rows = np.arange(background.colour_height, dtype=float)
    with torch.no_grad():
        background.opacity.view(background.shells, -1)[:] = torch.tensor(opacity_logit)[:, None]
        panorama = background.colour.view(background.colour_height, -1, 3)
        panorama[:] = torch.tensor(offset + slope * rows[:, None])[:, None, :]
    origins, directions = _mixed_rays(60)
    rendered, weights, distances = background.render_with_weights(origins, directions)
    t, valid, _ = background.hits(origins, directions)
    assert torch.equal(distances, t)
    order = background.crossing_shells.numpy()
    alpha = 1.0 - np.exp(-np.log1p(np.exp(opacity_logit + background.shift)))
    centre = background.center.numpy()
    for ray in range(len(origins)):
        crossings = sorted(
            (float(t[ray, i]), int(order[i])) for i in np.flatnonzero(valid[ray].numpy())
        )
        light, left = np.zeros(3), 1.0
        for index, (distance, shell) in enumerate(crossings):
            point = origins[ray].numpy() + distance * directions[ray].numpy() - centre
            row = np.arccos(np.clip(point[2] / np.linalg.norm(point), -1, 1)) / np.pi
            colour = 1.0 / (1.0 + np.exp(-(offset + slope * row * (background.colour_height - 1))))
            last = index == len(crossings) - 1  # the last shell's exit: opaque
            a = 1.0 if last else alpha[shell]
            light, left = light + left * a * colour, left * (1.0 - a)
        assert np.allclose(rendered[ray].detach().numpy(), light, atol=1e-7)
    assert torch.allclose(weights.sum(-1), torch.ones(len(origins), dtype=weights.dtype))


def test_shell_textures_are_bilinear_over_rows_and_wrap_around_columns():
    """The opacity textures (32 x 64) and the colour panorama (16 x 32) hold the same
    function of the texel's row and column; each lookup is its bilinear interpolation."""
    background = _shells(shells=2, height=32, colour_height=16)

    def texture(height):
        rows, columns = np.meshgrid(np.arange(height), np.arange(2 * height), indexing="ij")
        return torch.tensor(rows * 1.0 + np.cos(2 * np.pi * (columns + 0.5) / (2 * height)))

    with torch.no_grad():
        background.opacity.view(2, 32, 64)[:] = texture(32)
        background.colour.view(16, 32, 3)[..., 1] = texture(16)
    rng = np.random.default_rng(4)
    polar = rng.uniform(0.0, np.pi, 300)
    azimuth = rng.uniform(-np.pi, np.pi, 300)
    directions = np.stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], -1
    )
    crossings = background.crossing_shells.numel()
    unit = torch.tensor(directions, dtype=torch.float32)[:, None, :].expand(-1, crossings, -1)
    values = background._lookup(unit).detach().numpy()
    for channel, height in ((0, 32), (2, 16)):
        # rows: exactly linear; columns: the cosine's linear interpolation between texel
        # centres, across the seam at -pi too
        width = 2 * height
        column = (azimuth / (2 * np.pi) + 0.5) * width - 0.5
        left = np.floor(column)
        fraction = column - left
        cosine = (1 - fraction) * np.cos(2 * np.pi * (left + 0.5) / width) + fraction * np.cos(
            2 * np.pi * (left + 1.5) / width
        )
        expected = polar / np.pi * (height - 1) + cosine
        assert np.allclose(values[..., channel], expected[:, None], atol=1e-4)


def test_shell_textures_get_gradients_only_where_rays_cross():
    background = _shells()
    origins, directions = _rays(16)
    background.render(origins / 1.6, directions).sum().backward()
    for touched in (background.opacity.grad != 0, background.colour.grad.abs().sum(-1) > 0):
        assert 0 < int(touched.sum()) <= 16 * background.crossing_shells.numel() * 4


def test_shell_distortion_is_the_double_sum_over_crossing_pairs():
    background = _shells(shells=4)
    origins, directions = _mixed_rays(7)
    t, _, _ = background.hits(origins, directions)
    rng = np.random.default_rng(5)
    count = t.shape[1]
    weights = rng.dirichlet(np.ones(count), size=7)
    expected = []
    for ray, w in enumerate(weights):  # sum_ij w_i w_j |s_i - s_j|, s = max(t, 0) / r_last
        s = np.maximum(t[ray].numpy(), 0.0) / float(background.radii[-1])
        pairs = [w[i] * w[j] * abs(s[i] - s[j]) for i in range(count) for j in range(count)]
        expected.append(sum(pairs))
    value = background.distortion(torch.tensor(weights), t)
    assert float(value) == pytest.approx(np.mean(expected), rel=1e-9)
    one = torch.zeros(7, count, dtype=torch.float64)
    one[:, -1] = 1.0
    assert float(background.distortion(one, t)) == 0.0


def test_a_model_trained_on_shells_loads_with_its_shells_and_textures(nerf_box, tmp_path):
    from nerfreach.nerf.config import FieldConfig, TrainerConfig
    from nerfreach.nerf.training.checkpoint import load_model
    from nerfreach.nerf.training.loop import train_model

    config = TrainerConfig(
        iterations=3,
        rays_per_batch=256,
        growth_iterations=(),
        occupancy_update_iterations=(),
        background_model="shells",
        background_shells=6,
        background_texture_height=8,
        background_colour_height=12,
        eval_max_views=1,
        field=FieldConfig(num_voxels_initial=12**3, num_voxels_final=12**3, feature_channels=4),
    )
    dataset = nerf_box.room_dataset(views=5, size=12, radius=1.0)  # the loader does not know it
    summary = train_model(dataset, tmp_path / "m", config=config, progress=False)
    assert summary["background_model"] == "shells"
    model = load_model(tmp_path / "m")
    assert isinstance(model.background, ShellBackground)
    centre = (model.field.lower + model.field.upper) / 2
    radius = float((torch.tensor(dataset.camera_to_world[:, :3, 3]) - centre).norm(dim=1).max())
    fresh = ShellBackground(
        model.field.lower, model.field.upper, radius, shells=6, height=8, colour_height=12
    )
    assert torch.equal(model.background.crossing_shells, fresh.crossing_shells)
    assert torch.allclose(model.background.radii, fresh.radii)
    state = torch.load(tmp_path / "m" / "checkpoint.pt", weights_only=True)["background"]
    assert torch.equal(model.background.opacity, state["opacity"])
    assert torch.equal(model.background.colour, state["colour"])
    assert model.background.colour.shape == (12 * 24, 3)
    assert model.background.opacity.abs().sum() > 0  # trained: opacities start at 0


def _wrapped_total_variation(values):
    """Brute force over (shells, rows, columns, channels): mean over row pairs plus mean over
    column pairs, column ``-1``'s neighbour being column 0 (the wrap around the azimuth)."""
    shells, rows, columns, channels = values.shape
    down = [
        (values[k, i + 1, j, c] - values[k, i, j, c]) ** 2
        for k in range(shells)
        for i in range(rows - 1)
        for j in range(columns)
        for c in range(channels)
    ]
    across = [
        (values[k, i, (j + 1) % columns, c] - values[k, i, j, c]) ** 2
        for k in range(shells)
        for i in range(rows)
        for j in range(columns)
        for c in range(channels)
    ]
    return np.mean(down) + np.mean(across)


def test_shell_total_variations_are_the_mean_squared_neighbour_differences_with_wrap():
    background = _shells(shells=2, height=4, colour_height=3)
    rng = np.random.default_rng(6)
    opacity, colour = rng.normal(size=(2, 4, 8, 1)), rng.normal(size=(1, 3, 6, 3))
    with torch.no_grad():
        background.opacity.copy_(torch.tensor(opacity.reshape(-1), dtype=torch.float32))
        background.colour.copy_(torch.tensor(colour.reshape(-1, 3), dtype=torch.float32))
    value = float(background.opacity_total_variation().detach())
    assert value == pytest.approx(_wrapped_total_variation(opacity), rel=1e-5)
    value = float(background.colour_total_variation().detach())
    assert value == pytest.approx(_wrapped_total_variation(colour), rel=1e-5)
    with torch.no_grad():
        background.opacity.fill_(0.7)
        background.colour.fill_(-0.3)
    assert float(background.opacity_total_variation().detach()) == 0.0
    assert float(background.colour_total_variation().detach()) == 0.0


@pytest.mark.parametrize("seed", [3, 4])
def test_the_field_does_not_fill_the_room_captures_box_in_its_first_steps(nerf_box, tmp_path, seed):
    """With the field and the shells at different untrained colours, the first steps' density
    gradient had one sign over the whole box and Adam moved every voxel by the full rate: on
    this small room capture, seeds 3 and 4 left the field opaque on 60 % and 40 % of the
    training pixels after 25 steps (the box covers 26 % of them). Both start at the images' mean
    colour now."""
    from nerfreach.nerf.config import FieldConfig, TrainerConfig
    from nerfreach.nerf.training.checkpoint import load_model
    from nerfreach.nerf.training.evaluation import render_views
    from nerfreach.nerf.training.loop import train_model

    torch.set_num_threads(1)
    config = TrainerConfig(
        iterations=25,
        rays_per_batch=1024,
        growth_iterations=(),
        occupancy_update_iterations=(),
        background_model="shells",  # the scene model's field holds the room by design
        background_shells=16,
        background_texture_height=32,
        eval_max_views=1,
        field=FieldConfig(num_voxels_initial=32**3, num_voxels_final=32**3),
    )
    dataset = nerf_box.room_dataset(views=16, size=32)
    train_model(dataset, tmp_path / "m", config=config, progress=False, seed=seed)
    model = load_model(tmp_path / "m")
    views = list(dataset.train_indices[:4])
    opacity = render_views(model.field, dataset, views, model.config, "cpu", model.background)
    assert float((opacity["opacity"] > 0.5).mean()) < 0.3  # 0.09 and 0.13 measured
