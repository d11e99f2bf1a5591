"""Every example under examples/ runs in its quick mode, as a user would start it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

QUICK_ARGUMENTS = {
    "reachable_sets.py": lambda out: ["--quick", "--samples", "20", "--out", str(out / "r.png")],
    "navigate.py": lambda out: ["--quick", "--out", str(out)],
}
"""The quick-mode command line of each example (a new example must be added here)."""

EXPECTED_FILES = {
    "reachable_sets.py": ["r.png"],
    "navigate.py": ["recording.html"],
}


def test_every_example_has_a_quick_mode_entry():
    assert sorted(path.name for path in EXAMPLES.glob("*.py")) == sorted(QUICK_ARGUMENTS)


@pytest.mark.parametrize("name", sorted(QUICK_ARGUMENTS))
def test_example_runs_in_quick_mode(name, tmp_path):
    completed = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *QUICK_ARGUMENTS[name](tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert completed.returncode == 0, completed.stderr[-2000:]
    for file_name in EXPECTED_FILES[name]:
        path = tmp_path / file_name
        assert path.is_file() and path.stat().st_size > 1000, file_name
    assert "wrote" in completed.stdout


def test_example_help_uses_its_docstring():
    completed = subprocess.run(
        [sys.executable, str(EXAMPLES / "navigate.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert completed.returncode == 0
    assert "pillar row" in completed.stdout
