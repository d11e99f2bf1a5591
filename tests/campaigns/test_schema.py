"""Campaign files: the runs they list, and one-line errors that name the field."""

import time

import pytest

from nerfreach.campaigns import campaign_path, evaluate, load_campaign
from nerfreach.campaigns.engine import _check_address
from nerfreach.errors import NerfreachError

BASE = """
name: t
scenarios: [s2]
seeds: [0, 1]
modes: [facets]
variants: [default, no_tube]
actuation_error_scales: [1.0, 0.5]
duration_s: 3
"""


def _write(tmp_path, text, name="campaign.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_runs_are_the_product_of_the_lists(tmp_path):
    scene = tmp_path / "scenes" / "mine.yaml"
    scene.parent.mkdir()
    scene.write_text("name: mine\nduration_s: 5\n")
    path = _write(tmp_path, BASE.replace("[s2]", "[s2, scenes/mine.yaml]"))
    campaign, runs = load_campaign(path)
    assert campaign.name == "t"
    assert len(runs) == 2 * 2 * 1 * 2 * 1 * 2
    assert len({run.run_id for run in runs}) == len(runs)
    assert {run.scenario for run in runs} == {"s2", "mine"}
    assert {run.scenario_file for run in runs if run.scenario == "mine"} == {str(scene)}
    assert {run.duration_s for run in runs} == {3.0}
    assert {(run.variant, run.actuation_error_scale) for run in runs} == {
        ("default", 1.0),
        ("default", 0.5),
        ("no_tube", 1.0),
        ("no_tube", 0.5),
    }
    first = runs[0].keys()
    assert set(first) == {
        "run_id",
        "scenario",
        "seed",
        "mode",
        "actuation_error_scale",
        "estimation_error_scale",
        "errors",
        "error_scale",
        "variant",
        "agent_controller",
    }
    assert first["agent_controller"] == ""  # the scenario's own agent controllers


def test_agent_controllers_multiply_the_runs_and_name_them(tmp_path):
    path = _write(tmp_path, BASE + "agent_controllers: [random, adversarial]\n")
    _, runs = load_campaign(path)
    assert {run.agent_controller for run in runs} == {"random", "adversarial"}
    assert all(run.run_id.endswith(f"-agents_{run.agent_controller}") for run in runs)
    bad = _write(tmp_path, BASE + "agent_controllers: [dance]\n")
    with pytest.raises(NerfreachError, match=r"agent_controllers\[0\]: expected one of"):
        load_campaign(bad)


def test_groups_add_their_own_products_and_a_run_listed_twice_runs_once(tmp_path):
    text = BASE + (
        "groups:\n"
        "  - {scenarios: [wall], seeds: [5], variants: [gcs_open_loop]}\n"
        "  - {scenarios: [s2], seeds: [0], variants: [default]}\n"
    )
    _, runs = load_campaign(_write(tmp_path, text))
    assert len(runs) == 8 + 1  # s2 seed 0 default (scale 1) is already in the top level
    assert runs[8].scenario == "wall" and runs[8].variant == "gcs_open_loop"
    assert runs[8].seed == 5 and runs[8].duration_s is None  # groups inherit nothing
    bad = BASE + "groups:\n  - {scenarios: [s2], seeds: []}\n"
    with pytest.raises(NerfreachError, match=r"groups\[0\]\.seeds: expected at least one"):
        load_campaign(_write(tmp_path, bad))
    typo = BASE + "groups:\n  - {scenarios: [s2], sedes: [1]}\n"
    with pytest.raises(NerfreachError, match=r"groups\[0\]\.sedes: unknown key"):
        load_campaign(_write(tmp_path, typo))


def test_error_models_and_scales_multiply_the_runs(tmp_path):
    text = (
        BASE.replace("[1.0, 0.5]", "[1.0]")
        + "errors: [random, adversarial]\nerror_scales: [1, 4]\n"
    )
    _, runs = load_campaign(_write(tmp_path, text))
    assert len(runs) == 2 * 2 * 2 * 2  # seeds × errors × error scales × variants
    assert len({run.run_id for run in runs}) == len(runs)
    assert {(run.errors, run.error_scale) for run in runs} == {
        ("random", 1.0),
        ("random", 4.0),
        ("adversarial", 1.0),
        ("adversarial", 4.0),
    }
    # Random errors at 1x keep the run ids of campaigns from before the error model.
    plain = [run for run in runs if run.errors == "random" and run.error_scale == 1.0]
    assert plain[0].run_id == "s2-seed0-facets-w1-e1-default"
    # A single name or number counts as a list of one; the planner's boxes stay as they were.
    single = BASE + "errors: adversarial\nerror_scales: 2\n"
    _, runs = load_campaign(_write(tmp_path, single))
    assert {(run.errors, run.error_scale) for run in runs} == {("adversarial", 2.0)}
    from nerfreach.campaigns.schema import scaled_scenario
    from nerfreach.scenarios import load_scenario

    scenario = load_scenario(runs[0].scenario_file)
    scaled = scaled_scenario(scenario, runs[0])
    assert (scaled.dynamics.errors, scaled.dynamics.error_scale) == ("adversarial", 2.0)
    assert scaled.dynamics.actuation_error == scenario.dynamics.actuation_error


def test_packaged_campaigns_load():
    for name in ("quick", "paper"):
        campaign, runs = load_campaign(campaign_path(name))
        assert runs and campaign.name == name
    _, paper = load_campaign("paper")
    seeds = {run.seed for run in paper if run.scenario == "s1"}
    assert seeds == set(range(100))
    assert {"default", "no_tube", "cvxpy", "gcs_open_loop"} <= {run.variant for run in paper}
    hard = {"forest", "window", "slalom", "bugtrap", "maze", "clutter100", "clutter1000"}
    assert hard | {"noroute"} <= {run.scenario for run in paper}
    assert {run.mode for run in paper if run.scenario == "maze"} == {"facets", "corridor"}
    open_loop = [run for run in paper if run.scenario == "maze" and run.variant == "gcs_open_loop"]
    assert {run.mode for run in open_loop} == {"facets"} and len(open_loop) == 10


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("[s2]", "[nowhere]", "scenarios[0]"),
        ("[s2]", "[missing/file.yaml]", "scenarios[0]"),
        ("seeds: [0, 1]", "seeds: []", "seeds"),
        ("seeds: [0, 1]", "seeds: [0, -1]", "seeds[1]"),
        ("modes: [facets]", "modes: [sideways]", "modes[0]"),
        ("variants: [default, no_tube]", "variants: [default, magic]", "variants[1]"),
        ("[1.0, 0.5]", "[1.0, -0.5]", "actuation_error_scales[1]"),
        ("[1.0, 0.5]", "[1.0, 100.0]", "actuation_error_scales"),
        ("[1.0, 0.5]", "[1.0, 8.0]", "actuation_error_scales"),  # the hold could saturate
        ("duration_s: 3", "duration_s: -3", "duration_s"),
        ("name: t", "nmae: t", "nmae"),
        ("duration_s: 3", "duration_s: 3\nerrors: foo", "errors"),
        ("duration_s: 3", "duration_s: 3\nerrors: [random, foo]", "errors[1]"),
        ("duration_s: 3", "duration_s: 3\nerrors: []", "errors"),
        ("duration_s: 3", "duration_s: 3\nerror_scales: 0", "error_scales"),
        ("duration_s: 3", "duration_s: 3\nerror_scales: [1, -2]", "error_scales[1]"),
        ("duration_s: 3", "duration_s: 3\nerror_scales: [1, 0]", "error_scales[1]"),
    ],
)
def test_bad_input_is_a_one_line_error_naming_the_field(tmp_path, old, new, field):
    assert old in BASE
    path = _write(tmp_path, BASE.replace(old, new))
    with pytest.raises(NerfreachError) as caught:
        load_campaign(path)
    message = str(caught.value)
    assert "\n" not in message
    assert f"{field}:" in message and str(path) in message, message
    if field.startswith("errors") and "[]" not in new:
        assert "random, adversarial" in message, message  # the accepted values


def test_unknown_packaged_campaign_is_an_error():
    with pytest.raises(NerfreachError, match="packaged campaign"):
        load_campaign("no_such_campaign")


def test_unreachable_address_is_a_prompt_one_line_error(tmp_path):
    began = time.monotonic()
    with pytest.raises(NerfreachError) as caught:
        evaluate(_write(tmp_path, BASE), tmp_path / "out", address="127.0.0.1:9", progress=False)
    assert time.monotonic() - began < 30.0  # a refusal, not a hang
    message = str(caught.value)
    assert "--address 127.0.0.1:9" in message and "\n" not in message
    with pytest.raises(NerfreachError, match="expected auto, HOST:PORT"):
        _check_address("ray://")
    with pytest.raises(NerfreachError, match="--workers"):
        evaluate(_write(tmp_path, BASE), tmp_path / "out", workers=0, progress=False)


def test_cli_evaluate_reports_a_bad_campaign_in_one_line(tmp_path, capsys):
    from nerfreach.cli import main

    path = _write(tmp_path, BASE.replace("variants: [default, no_tube]", "variants: [nope]"))
    assert main(["evaluate", str(path), "--out", str(tmp_path / "out")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "variants[0]" in lines[0], lines
    assert lines[0].startswith("nerfreach evaluate: error:")
    assert not (tmp_path / "out").exists()
