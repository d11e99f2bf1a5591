"""The pure cores never import the Drake systems framework or the layers above them.

DESIGN §2: ``cli/examples → diagrams → systems → {planning, reach, geometry, nerf}``. This
walks the syntax tree of every module of the cores (module-level and function-local imports
alike) and fails on an import of ``pydrake.systems``, ``nerfreach.systems``,
``nerfreach.diagrams``, ``nerfreach.runs``, ``nerfreach.campaigns``, ``nerfreach.demo`` or
``nerfreach.cli``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "nerfreach"
CORES = ("geometry", "reach", "nerf", "planning", "arm", "agents")
FORBIDDEN = (
    "pydrake.systems",
    "nerfreach.systems",
    "nerfreach.diagrams",
    "nerfreach.runs",
    "nerfreach.campaigns",
    "nerfreach.demo",
    "nerfreach.cli",
)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` for every import statement in the file at ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
                base = ".".join(parts[: len(parts) - node.level])
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module or ""
            found.append((node.lineno, module))
            found += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
    return found


def forbidden_imports(path: Path) -> list[str]:
    """The imports in ``path`` that run against DESIGN's arrows, as ``file:line module``."""
    return [
        f"{path.relative_to(PACKAGE.parent)}:{line} {module}"
        for line, module in imported_modules(path)
        if any(module == bad or module.startswith(bad + ".") for bad in FORBIDDEN)
    ]


@pytest.mark.parametrize("core", CORES)
def test_core_does_not_import_systems_or_wiring(core):
    files = sorted((PACKAGE / core).rglob("*.py"))
    assert files, f"no modules found under nerfreach/{core}"
    problems = [problem for path in files for problem in forbidden_imports(path)]
    assert not problems, "imports against DESIGN §2's arrows:\n" + "\n".join(problems)


def test_checker_sees_module_and_function_local_imports(tmp_path, monkeypatch):
    """The checker itself: it finds both kinds of import, absolute and relative."""
    fake_package = tmp_path / "nerfreach"
    (fake_package / "nerf").mkdir(parents=True)
    module = fake_package / "nerf" / "bad.py"
    module.write_text(
        "import numpy\n"
        "from pydrake.systems.framework import LeafSystem\n"
        "def f():\n"
        "    from ..diagrams import capture\n"
        "    import nerfreach.systems.plant\n"
    )
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake_package)
    found = forbidden_imports(module)
    assert [item.split()[-1] for item in found] == [
        "pydrake.systems.framework",
        "pydrake.systems.framework.LeafSystem",
        "nerfreach.diagrams",
        "nerfreach.diagrams.capture",
        "nerfreach.systems.plant",
    ]
