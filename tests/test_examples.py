"""Every example under examples/ runs in its quick mode: its ``main(argv)`` in this process
(as ``python examples/NAME.py ARGS`` calls it), and one example as a real script."""

from __future__ import annotations

import ast
import importlib.util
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


def _load(name: str):
    """The example's module, loaded from its file (examples/ is not a package)."""
    spec = importlib.util.spec_from_file_location(f"example_{Path(name).stem}", EXAMPLES / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", sorted(QUICK_ARGUMENTS))
def test_example_runs_in_quick_mode(name, tmp_path, capsys):
    assert _load(name).main(QUICK_ARGUMENTS[name](tmp_path)) == 0
    for file_name in EXPECTED_FILES[name]:
        path = tmp_path / file_name
        assert path.is_file() and path.stat().st_size > 1000, file_name
    assert "wrote" in capsys.readouterr().out


def test_example_help_uses_its_docstring(capsys):
    with pytest.raises(SystemExit) as exit_info:
        _load("navigate.py").main(["--help"])
    assert exit_info.value.code == 0
    assert "pillar row" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(QUICK_ARGUMENTS))
def test_example_script_exits_with_the_status_of_main(name):
    """Each example ends in ``if __name__ == "__main__": raise SystemExit(main())``."""
    tree = ast.parse((EXAMPLES / name).read_text())
    last = tree.body[-1]
    assert isinstance(last, ast.If) and ast.unparse(last.test) == "__name__ == '__main__'"
    assert [ast.unparse(statement) for statement in last.body] == ["raise SystemExit(main())"]


def test_an_example_runs_as_a_script(tmp_path):
    """The one example started as a user starts it, ``python examples/reachable_sets.py``,
    from another working directory (the lightest example; every one has the same
    ``__main__`` block, checked above)."""
    completed = subprocess.run(
        [sys.executable, str(EXAMPLES / "reachable_sets.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert completed.returncode == 0, completed.stderr[-2000:]
    first_line = _load("reachable_sets.py").__doc__.strip().splitlines()[0]
    assert " ".join(first_line.split()) in " ".join(completed.stdout.split())
