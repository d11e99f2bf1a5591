"""A git commit's ``nerfreach`` and ``benchmarks`` exported beside this tree, for the
benchmarks' ``--compare GIT_REF`` runs (each tree then runs in its own process)."""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def exported_tree(ref: str) -> Iterator[tuple[str, Path]]:
    """Yields (short commit, folder) with ``ref``'s ``nerfreach`` and ``benchmarks``
    (``git archive``); the folder is removed afterwards."""
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", ref],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="nerfreach_ref_") as work:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", commit, "nerfreach", "benchmarks"],
            capture_output=True,
            check=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", work], input=archive, check=True)
        yield commit, Path(work)
