"""examples/reachable_sets.py runs in quick mode and writes a non-trivial PNG."""

import importlib.util
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "reachable_sets.py"


def load_example():
    spec = importlib.util.spec_from_file_location("reachable_sets_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_quick_mode_writes_png(tmp_path, capsys):
    out = tmp_path / "figures" / "reachable_sets.png"
    assert load_example().main(["--quick", "--samples", "20", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    from PIL import Image

    with Image.open(out) as image:
        pixels = np.asarray(image.convert("RGB"), dtype=np.float64)
    assert pixels.shape[0] > 200 and pixels.shape[1] > 600
    assert pixels.std() > 10.0  # not a blank canvas
    assert not list(out.parent.glob(".*.tmp")) and not list(out.parent.glob(".reachable_sets*"))


def test_example_sets_contain_their_samples():
    """The plotted outlines contain every Monte-Carlo end point of the example."""
    from nerfreach.reach import Box, LinearSystem
    from nerfreach.reach import figures as module

    system = LinearSystem.double_integrator(3)
    initial_set = Box.from_center([0.0, 0.0, 0.0, 1.0, 0.5, 0.0], [0.05] * 6)
    input_set = Box.symmetric([1.0, 1.0, 1.0])
    ends = module.monte_carlo_states(system, initial_set, input_set, 60, np.random.default_rng(1))
    for t in module.TIMES:
        for i, j, *_ in module.PANELS:
            polygon = module.projection_polygon(system, initial_set, input_set, t, (i, j), 64)
            edges = np.roll(polygon, -1, axis=0) - polygon
            points = ends[t][:, [i, j]]
            cross = edges[:, 0][None] * (points[:, None, 1] - polygon[None, :, 1]) - edges[:, 1][
                None
            ] * (points[:, None, 0] - polygon[None, :, 0])
            assert np.all(cross >= -1e-9)  # counter-clockwise polygon: left of every edge


def test_draw_reachable_sets_rejects_bad_samples(tmp_path):
    import pytest

    from nerfreach.errors import NerfreachError
    from nerfreach.reach.figures import draw_reachable_sets

    with pytest.raises(NerfreachError, match="^samples"):
        draw_reachable_sets(tmp_path / "x.png", samples=0)
