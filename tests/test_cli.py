"""The command line: help texts, and one-line errors instead of tracebacks."""

import argparse
import importlib.resources
import inspect
import json
import subprocess
import sys

import pytest

from nerfreach.cli import build_parser, main

SUBCOMMANDS = ["capture", "poses", "train", "extract", "hull", "simulate", "evaluate", "demo"]


def test_top_level_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in text


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help(name, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([name, "--help"])
    assert exit_info.value.code == 0
    assert "--out" in capsys.readouterr().out


def test_no_command_prints_help(capsys):
    assert main([]) == 0
    assert "usage" in capsys.readouterr().out


def test_bad_option_value_is_rejected_by_the_parser():
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(["capture", "mesh.obj", "--out", "x", "--views", "-3"])
    assert exit_info.value.code == 2


MISSING_INPUTS = [
    ["capture", "missing.obj", "--out", "ds"],
    ["train", "missing_dataset", "--out", "model"],
    ["extract", "missing_model", "--out", "object"],
    ["hull", "missing.ply", "--out", "object"],
    ["simulate", "missing.yaml", "--out", "run"],
    ["evaluate", "missing.yaml", "--out", "results"],
    ["poses", "missing_photos", "--out", "posed"],
]


@pytest.mark.parametrize("args", MISSING_INPUTS, ids=lambda args: args[0])
def test_missing_input_gives_one_line_error_naming_it(args, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"nerfreach {args[0]}: error:") and "missing" in lines[0]
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_the_console_entry_point_exits_with_status_2_and_one_line(tmp_path):
    """The one test through a real ``python -m nerfreach.cli`` process: exit status and the
    whole stderr of the process (native libraries included) are one line. ``poses`` is the
    subcommand that imports least before it checks its input."""
    result = subprocess.run(
        [sys.executable, "-m", "nerfreach.cli", "poses", "missing_photos", "--out", "posed"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert lines[0].startswith("nerfreach poses: error:") and "missing_photos" in lines[0]
    assert not (tmp_path / "posed").exists()


@pytest.mark.slow
def test_simulate_accepts_a_packaged_scenario_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "s2", "--out", "run", "--seed", "1"]) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["goal_reached"] and metrics["collisions"] == 0


def test_simulate_help_names_every_packaged_scenario(capsys):
    from nerfreach.scenarios import PACKAGED_SCENARIOS

    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in PACKAGED_SCENARIOS:
        assert name in text, name


def subparsers() -> dict:
    parser = build_parser()
    (action,) = [item for item in parser._actions if isinstance(item, argparse._SubParsersAction)]
    return dict(action.choices)


def test_every_option_has_help_text():
    missing = [
        f"{name} {'/'.join(action.option_strings) or action.dest}"
        for name, sub in subparsers().items()
        for action in sub._actions
        if not isinstance(action, argparse._HelpAction) and not action.help
    ]
    assert not missing, missing


def test_the_packaged_names_are_the_packaged_files():
    from nerfreach.campaigns.schema import PACKAGED_CAMPAIGNS
    from nerfreach.scenarios import PACKAGED_SCENARIOS

    for package, names in (
        ("nerfreach.scenarios", PACKAGED_SCENARIOS),
        ("nerfreach.campaigns", PACKAGED_CAMPAIGNS),
    ):
        files = [item.name for item in importlib.resources.files(package).iterdir()]
        assert sorted(names) == sorted(name[:-5] for name in files if name.endswith(".yaml"))
    assert "s1" in PACKAGED_SCENARIOS and "quick" in PACKAGED_CAMPAIGNS


def test_evaluate_help_names_every_packaged_campaign(capsys):
    from nerfreach.campaigns.schema import PACKAGED_CAMPAIGNS

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in PACKAGED_CAMPAIGNS:
        assert name in text, name


def defaults_of(sub) -> dict:
    return {action.dest: action.default for action in sub._actions}


def test_defaults_and_choices_are_the_package_s_own():
    from nerfreach.demo import run_demo
    from nerfreach.diagrams.capture import capture_dataset
    from nerfreach.nerf.data.dataset import DEFAULT_MAX_IMAGE_SIDE
    from nerfreach.nerf.data.poses import COLMAP_CAMERA_MODELS, estimate_poses
    from nerfreach.nerf.training.loop import train_model

    subs = subparsers()
    capture = inspect.signature(capture_dataset).parameters
    for name in ("views", "width", "height", "seed", "camera_model"):
        assert defaults_of(subs["capture"])[name] == capture[name].default, name
    poses = inspect.signature(estimate_poses).parameters
    for name in ("camera_model", "max_image_size", "max_error", "seed"):
        assert defaults_of(subs["poses"])[name] == poses[name].default, name
    choices = {action.dest: action.choices for action in subs["poses"]._actions}
    assert list(choices["camera_model"]) == list(COLMAP_CAMERA_MODELS)
    train = inspect.signature(train_model).parameters
    for name in ("preset", "device", "seed"):
        assert defaults_of(subs["train"])[name] == train[name].default, name
    assert defaults_of(subs["train"])["max_image_side"] == DEFAULT_MAX_IMAGE_SIDE
    assert str(defaults_of(subs["demo"])["out"]) == str(
        inspect.signature(run_demo).parameters["out"].default
    )
