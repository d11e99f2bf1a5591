"""The command line: help texts, and one-line errors instead of tracebacks."""

import json
import subprocess
import sys

import pytest

from nerfreach.cli import build_parser, main

SUBCOMMANDS = ["capture", "train", "extract", "hull", "simulate", "demo"]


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


def _run_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "nerfreach.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


@pytest.mark.parametrize(
    "args",
    [
        ["capture", "missing.obj", "--out", "ds"],
        ["train", "missing_dataset", "--out", "model"],
        ["extract", "missing_model", "--out", "object"],
        ["hull", "missing.ply", "--out", "object"],
        ["simulate", "missing.yaml", "--out", "run"],
    ],
)
@pytest.mark.slow
def test_missing_input_gives_one_line_error_naming_it(args, tmp_path):
    result = _run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "missing" in lines[0]


@pytest.mark.slow
def test_simulate_accepts_a_packaged_scenario_name(tmp_path):
    result = _run_cli("simulate", "s2", "--out", "run", "--seed", "1", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["goal_reached"] and metrics["collisions"] == 0


def test_simulate_help_names_every_packaged_scenario(capsys):
    from nerfreach.scenarios import PACKAGED_SCENARIOS

    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in PACKAGED_SCENARIOS:
        assert name in text, name
