"""Agents in scenario files and in the navigation diagram."""

from __future__ import annotations

import dataclasses

import pytest

from nerfreach.errors import NerfreachError
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path
from nerfreach.scenarios.agent_spec import AgentSpec, AgentStartSpec, ConfinementSpec


def crossing():
    return load_scenario(scenario_path("crossing"))


def with_agent(**changes):
    scenario = crossing()
    agent = dataclasses.replace(scenario.agents[0], **changes)
    return dataclasses.replace(scenario, agents=[agent])


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"max_acceleration": 0.0}, r"agents\[0\]\.max_acceleration: expected > 0"),
        ({"max_acceleration": -1.0}, r"agents\[0\]\.max_acceleration: expected > 0"),
        ({"controller": "dance"}, r"agents\[0\]\.controller: expected one of"),
        (
            {"start": AgentStartSpec(position=[1.0, 0.0, 0.0])},
            r"agents\[0\]\.start\.position: .*outside its confinement region",
        ),
        (
            {
                "start": AgentStartSpec(position=[0.7, 0.0, 0.0]),
                "confinement": ConfinementSpec(),
            },
            r"agents\[0\]\.start\.position: the agent overlaps the robot",
        ),
        (
            {"start": AgentStartSpec(position=[3.0, 2.9, 0.0], velocity=[0.0, 1.0, 0.0])},
            r"agents\[0\]\.start\.velocity: the agent cannot stop inside",
        ),
    ],
)
def test_bad_agents_are_refused_in_one_line_naming_the_field(changes, message):
    with pytest.raises(NerfreachError, match=message) as caught:
        resolve_scenario(with_agent(**changes))
    assert "\n" not in str(caught.value) and "crossing.yaml" in str(caught.value)


def test_unknown_agent_key_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("agents:\n  - {speed: 2}\n")
    with pytest.raises(NerfreachError, match=r"agents\[0\]\.speed: unknown key"):
        load_scenario(path)


def test_the_crossing_scene_resolves_its_agent():
    resolved = resolve_scenario(crossing())
    (agent,) = resolved.agents
    assert agent.policy.controller == "patrol" and agent.model.confined
    assert isinstance(resolved.scenario.agents[0], AgentSpec)


def test_the_diagram_moves_the_agent_and_draws_its_reachable_sets():
    from nerfreach.diagrams.navigation import make_meshcat
    from nerfreach.runs import run_navigation

    meshcat = make_meshcat()
    result = run_navigation(
        resolve_scenario(crossing()), duration_s=1.5, meshcat=meshcat, record=True
    )
    metrics = result.metrics.to_dict()
    assert metrics["agent_count"] == 1 and metrics["agent_collisions"] == 0
    assert metrics["agent_bound_violations"] == 0
    assert metrics["agent_guarantee"].startswith("no collision with an agent")
    assert meshcat.HasPath("/nerfreach_agents/0/body")
    assert meshcat.HasPath("/nerfreach_agents/reach/10/0/19")


def test_the_guarantee_names_the_unconfined_agents():
    from nerfreach.runs import agent_guarantee

    resolved = resolve_scenario(crossing())
    confined = resolved.agents[0].model
    loose = dataclasses.replace(confined, name="agents[1]", confinement=None)
    assert agent_guarantee([confined]).startswith("no collision with an agent")
    text = agent_guarantee([confined, loose])
    assert text.startswith("passive safety only") and "agents[1]" in text


def test_the_constant_velocity_variant_swaps_the_predictor():
    from nerfreach.agents import AgentRows
    from nerfreach.campaigns.variants import PROBLEM_FACTORIES

    resolved = resolve_scenario(crossing())
    settings = resolved.mpc_settings()
    rows = AgentRows(
        [a.model for a in resolved.agents], resolved.body, resolved.goal.center(), settings.horizon,
        settings.time_step, settings.nominal_acceleration, settings.max_speed,
    )  # fmt: skip
    problem = PROBLEM_FACTORIES["constant_velocity"](
        settings, resolved.arena, resolved.body, resolved.goal, [], None,
        extra_separations=[rows],
    )  # fmt: skip
    (extra,) = problem.separation.extras
    assert extra.rows.predictor == "constant_velocity" and rows.predictor == "reachable"
