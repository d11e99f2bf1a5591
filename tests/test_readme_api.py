"""The README's code runs: its Python block as written, and its scenario YAML loads."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from nerfreach.geometry import Polytope, save_polytope_json
from nerfreach.scenarios import load_scenario, resolve_scenario

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(language: str) -> list[str]:
    """The README's fenced blocks of ``language``, each dedented to its fence's indent."""
    blocks = []
    pattern = rf"^( *)```{language}\n(.*?)^\1```"
    for indent, body in re.findall(pattern, README.read_text(), re.MULTILINE | re.DOTALL):
        blocks.append("\n".join(line[len(indent) :] for line in body.splitlines()))
    return blocks


def test_the_readme_python_block_runs():
    (code,) = _blocks("python")
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    # The MPC drove the robot away from its start toward the goal, and the diagram moved too.
    assert np.linalg.norm(namespace["state"][:3] - [0.5, 0.5, 0.5]) > 0.5
    simulator = namespace["simulator"]
    assert simulator.get_context().get_time() == 2.0
    plant = namespace["navigation"].plant
    position = plant.GetMyContextFromRoot(simulator.get_context()).get_continuous_state_vector()
    assert np.linalg.norm(position.CopyToVector()[:3]) > 0.5


def test_the_readme_scenario_names_a_hull_beside_it(tmp_path):
    (text,) = _blocks("yaml")
    mug = Polytope.box([-0.04, -0.04, 0.0], [0.04, 0.04, 0.1])
    (tmp_path / "mug").mkdir()
    save_polytope_json(tmp_path / "mug" / "hull.json", mug, margin=0.0)
    path = tmp_path / "my_room.yaml"
    path.write_text(text)
    scenario = load_scenario(path)
    (hull,) = [spec for spec in scenario.obstacles if spec.kind == "hull"]
    assert Path(hull.path) == tmp_path / "mug" / "hull.json"
    placed = resolve_scenario(scenario).obstacles[0]
    np.testing.assert_allclose(
        np.sort(placed.vertices, axis=0), np.sort(mug.vertices + hull.position, axis=0)
    )
